//! The vector pair kernel: the touching pairs of each run of near pairs (the listed pairs
//! that can touch before the near list is made again, `kernels::Near`) are gathered
//! (without a branch) into a list, then their contact law is evaluated four at a time in
//! struct-of-arrays lanes.
//!
//! Same bits as the scalar kernel (`kernels::pair_kernel` + `contact::evaluate`), on any
//! x86-64 and any thread count: every lane does the scalar law's IEEE operations in the
//! same order (+, −, ×, ÷ and √ are correctly rounded in SSE2 and AVX alike, and no
//! multiply–add is fused: Rust never contracts, and FMA is not enabled), and each branch of
//! the scalar law becomes a selection between both of its outcomes, computed in full. Pairs
//! the lanes do not cover — JKR laws, a pair at zero or negative overlap, the last few of a
//! run — go through the scalar `pair_one`. The forces reach the sink in pair order, as in
//! the scalar kernel. The lane code is plain Rust on `[f64; 4]`, compiled twice: with AVX
//! enabled (f64×4, chosen at run time when the CPU has it) and at the x86-64 baseline
//! (SSE2, f64×2 halves); `tests/dem_threads.rs` compares it with the scalar kernel.

use super::kernels::{pair_one, Job, Near, PairCtx, PairOut, Sink};
use crate::dem::contact::{History, HOLD_DAMPER, HOLD_SPRING};
use crate::dem::scene::Rolling;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Which pair kernel a simulation runs (execution only: they give the same bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// One pair at a time (the reference; the only one off x86-64).
    Scalar,
    /// Lanes compiled at the x86-64 baseline (SSE2).
    Sse2,
    /// Lanes compiled with AVX (f64×4), where the CPU has it.
    Avx,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx") {
                return Kernel::Avx;
            }
            Kernel::Sse2
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Kernel::Scalar
        }
    }
}

/// Listed pairs per run of the contact test.
const RUN: usize = 256;
pub(super) const W: usize = 4;

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct F4(pub(super) [f64; W]);

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                let mut r = [0.0; W];
                for l in 0..W {
                    r[l] = self.0[l] $op o.0[l];
                }
                F4(r)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        F4(self.0.map(|x| -x))
    }
}

impl F4 {
    #[inline(always)]
    pub(super) fn splat(x: f64) -> F4 {
        F4([x; W])
    }
    #[inline(always)]
    fn sqrt(self) -> F4 {
        F4(self.0.map(f64::sqrt))
    }
    /// Lanes where self > o.
    #[inline(always)]
    pub(super) fn gt(self, o: F4) -> [bool; W] {
        std::array::from_fn(|l| self.0[l] > o.0[l])
    }
    /// `max(self, 0)` for lanes that are never −0 or NaN where it matters (the scalar law's
    /// `x.max(0.0)`: equal for every other x).
    #[inline(always)]
    fn pos(self) -> F4 {
        F4(self.0.map(|x| if x > 0.0 { x } else { 0.0 }))
    }
}

/// Four records (one per lane) as lanes of their components.
#[inline(always)]
fn transpose<const N: usize>(r: [[f64; N]; W]) -> [F4; N] {
    std::array::from_fn(|c| F4(std::array::from_fn(|l| r[l][c])))
}

/// `m ? a : b` per lane.
#[inline(always)]
fn sel(m: [bool; W], a: F4, b: F4) -> F4 {
    let mut r = [0.0; W];
    for l in 0..W {
        r[l] = if m[l] { a.0[l] } else { b.0[l] };
    }
    F4(r)
}

pub(super) type V3 = [F4; 3];

#[inline(always)]
pub(super) fn dot(a: &V3, b: &V3) -> F4 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub(super) fn cross(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `h − (h·n) n` (the scalar `to_plane`).
#[inline(always)]
fn to_plane(h: &V3, n: &V3) -> V3 {
    let hn = dot(h, n);
    [h[0] - hn * n[0], h[1] - hn * n[1], h[2] - hn * n[2]]
}

/// A rolling torque `v` cut back to length `limit` in the lanes where it is longer (the
/// scalar laws' `if |v|² > limit²` branch; its square root and division only when some
/// lane needs them), and which lanes were cut.
#[inline(always)]
fn cut_back(v: V3, limit: F4) -> (V3, [bool; W]) {
    let v2 = dot(&v, &v);
    let cut = v2.gt(limit * limit);
    if cut.iter().any(|&b| b) {
        let s = limit / v2.sqrt();
        (std::array::from_fn(|d| sel(cut, v[d] * s, v[d])), cut)
    } else {
        (v, cut)
    }
}

/// The vector kernel over a task's pairs; the same contract and bits as the scalar one.
pub(super) fn pair_kernel_lanes<S: Sink>(
    kernel: Kernel,
    ctx: &PairCtx,
    job: Job<S>,
) -> (f64, usize) {
    match kernel {
        // SAFETY: `Kernel::Avx` is only chosen where the CPU reports AVX (`Kernel::best`,
        // `Simulation::set_kernel`); the one unsafe call of the crate's engine.
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        Kernel::Avx => unsafe { run_avx(ctx, job) },
        _ => runs::<S, false>(ctx, job),
    }
}

/// `runs` compiled with AVX.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[allow(unsafe_code)]
unsafe fn run_avx<S: Sink>(ctx: &PairCtx, job: Job<S>) -> (f64, usize) {
    runs::<S, true>(ctx, job)
}

#[inline(always)]
fn runs<S: Sink, const AVX: bool>(ctx: &PairCtx, job: Job<S>) -> (f64, usize) {
    let (start, mut sink, hist, act) = job.parts();
    let sink = &mut sink;
    let mut worst = (0.0f64, usize::MAX);
    let mut touching = [0u32; RUN];
    let n = hist.len();
    // Only the near pairs of the task (`Near`): the touching ones among all listed pairs,
    // in order.
    let near = ctx.near;
    let x0 = near.k.partition_point(|&k| (k as usize) < start);
    let x1 = near.k.partition_point(|&k| (k as usize) < start + n);
    let mut x = x0;
    while x < x1 {
        let y = (x + RUN).min(x1);
        let part = Near {
            k: &near.k[x..y],
            i: &near.i[x..y],
            j: &near.j[x..y],
        };
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        let m = if AVX {
            // SAFETY: `AVX` is true only in `run_avx`, which runs where the CPU has AVX.
            unsafe { touching_avx(ctx, start, part, hist, act, &mut touching) }
        } else {
            touching_of(ctx, start, part, hist, act, &mut touching)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let m = touching_of(ctx, start, part, hist, act, &mut touching);
        contacts(ctx, start, &touching[..m], sink, hist, act, &mut worst);
        x = y;
    }
    worst
}

/// The touching pairs `touching` (task indices, increasing) through the lanes, four at a
/// time, the last few through the scalar law.
#[inline(always)]
fn contacts<S: Sink>(
    ctx: &PairCtx,
    start: usize,
    touching: &[u32],
    sink: &mut S,
    hist: &mut [History],
    act: &mut [u8],
    worst: &mut (f64, usize),
) {
    let mut quads = touching.chunks_exact(W);
    for q in &mut quads {
        let ks: [usize; W] = std::array::from_fn(|l| q[l] as usize);
        quad(ctx, start, &ks, sink, hist, act, worst);
    }
    for &k in quads.remainder() {
        let k = k as usize;
        pair_aside(ctx, k, start + k, sink, &mut hist[k], &mut act[k], worst);
    }
}

/// The contact test of the scalar kernel (`Geom::apart`) over a piece of a task's near
/// pairs `near` (at most `RUN` of them; `hist` and `act` are the task's): the touching
/// ones' task indices are written to `touching` in order, their count returned. The
/// outcome is kept as a list index instead of a branch (the branch mispredicts on a good
/// part of the pairs); a pair that was in contact and no longer is has its history
/// cleared (rare). Out of line: inside the lanes' function this loop kept its values on
/// the stack, and took 47 % of that function's samples in a 10 000-sphere pour.
#[inline(never)]
fn touching_of(
    ctx: &PairCtx,
    start: usize,
    near: Near,
    hist: &mut [History],
    act: &mut [u8],
    touching: &mut [u32; RUN],
) -> usize {
    let gap = ctx.p.gap;
    let pos = ctx.pos_r;
    let mut m = 0;
    for ((&kk, &i), &j) in near.k.iter().zip(near.i).zip(near.j) {
        let k = kk as usize - start;
        let apart = apart(&pos[i as usize], &pos[j as usize], gap);
        note_touching(touching, &mut m, k, apart, &mut act[k], &mut hist[k]);
    }
    m
}

/// `Geom::apart` of spheres `[x, y, z, r]` `pa`, `pb`: the same operations.
#[inline(always)]
fn apart(pa: &[f64; 4], pb: &[f64; 4], gap: f64) -> bool {
    let d = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let c = pa[3] + pb[3] + gap;
    (d2 >= c * c) | (d2 == 0.0)
}

/// Lists pair `k` in `touching` at `*m` and counts it if not `apart`; clears the history
/// of a pair that was in contact and no longer is.
#[inline(always)]
fn note_touching(
    touching: &mut [u32; RUN],
    m: &mut usize,
    k: usize,
    apart: bool,
    a: &mut u8,
    h: &mut History,
) {
    // *m ≤ k − r0 < RUN (a power of two): the mask drops the bounds check, not an index.
    touching[*m & (RUN - 1)] = k as u32;
    *m += usize::from(!apart);
    if (*a != 0) & apart {
        *h = History::default();
        *a = 0;
    }
}

/// For each 4-bit mask of kept lanes: the kept lanes' numbers, packed to the front.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
const PACK: [std::arch::x86_64::__m128i; 16] = {
    let mut t = [[0i32; 4]; 16];
    let mut b = 0;
    while b < 16 {
        let (mut l, mut m) = (0, 0);
        while l < 4 {
            if b >> l & 1 != 0 {
                t[b][m] = l;
                m += 1;
            }
            l += 1;
        }
        b += 1;
    }
    // SAFETY: an `__m128i` is four i32, any bits.
    unsafe { std::mem::transmute::<[[i32; 4]; 16], [std::arch::x86_64::__m128i; 16]>(t) }
};

/// Four pairs' `(d², (r_a + r_b + g)²)` as two `__m256d` (`g` in the fourth lane of `g`,
/// zeros in the others; see `touching_avx`), each sphere's `[x, y, z, r]` one load. A
/// macro, for the AVX functions (`pos`, `i4`, `j4` four sphere indices each): as a
/// function of its own it was called once per quad, its results returned through memory
/// (3–4 % of the pour's samples).
#[cfg(target_arch = "x86_64")]
macro_rules! sums4 {
    ($pos:expr, $i4:expr, $j4:expr, $g:expr) => {{
        let neg = _mm256_castsi256_pd(_mm256_set_epi64x(0, i64::MIN, i64::MIN, i64::MIN));
        let sq = |l: usize| {
            let (a, b) = (&$pos[$i4[l] as usize], &$pos[$j4[l] as usize]);
            // SAFETY: `a` and `b` are four f64 each; unaligned loads.
            let (va, vb) = unsafe { (_mm256_loadu_pd(a.as_ptr()), _mm256_loadu_pd(b.as_ptr())) };
            let e = _mm256_add_pd(_mm256_add_pd(vb, _mm256_xor_pd(va, neg)), $g);
            _mm256_mul_pd(e, e)
        };
        let (s0, s1, s2, s3) = (sq(0), sq(1), sq(2), sq(3));
        let t0 = _mm256_unpacklo_pd(s0, s1);
        let t1 = _mm256_unpackhi_pd(s0, s1);
        let t2 = _mm256_unpacklo_pd(s2, s3);
        let t3 = _mm256_unpackhi_pd(s2, s3);
        let x = _mm256_permute2f128_pd::<0x20>(t0, t2);
        let z = _mm256_permute2f128_pd::<0x31>(t0, t2);
        let y = _mm256_permute2f128_pd::<0x20>(t1, t3);
        let c = _mm256_permute2f128_pd::<0x31>(t1, t3);
        (_mm256_add_pd(_mm256_add_pd(x, y), z), c)
    }};
}

/// `touching_of` four pairs at a time in AVX registers, with the same bits (`sums4`): per
/// pair one load of each sphere's `[x, y, z, r]`, the difference `b + (−a)` in x, y, z
/// (IEEE `b − a` is `b + (−a)`) and the sum `b₃ + a₃` (= `a₃ + b₃`) in the fourth lane,
/// plus `[0, 0, 0, gap]`, squared (adding +0 to x, y, z changes at most the sign of a
/// zero, which the square drops); the four squares transposed, `d² = (x² + y²) + z²` as
/// in the scalar test, compared with `(r_a + r_b + gap)²`. Nothing is fused: only AVX is
/// enabled. The touching ones' task indices, from `near.k`, are packed by a lane
/// permutation and stored four at once.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[allow(unsafe_code)]
unsafe fn touching_avx(
    ctx: &PairCtx,
    start: usize,
    near: Near,
    hist: &mut [History],
    act: &mut [u8],
    touching: &mut [u32; RUN],
) -> usize {
    use std::arch::x86_64::*;
    let n = near.k.len();
    let pos = ctx.pos_r;
    let g = _mm256_set_pd(ctx.p.gap, 0.0, 0.0, 0.0);
    let zero = _mm256_setzero_pd();
    let base = _mm_set1_epi32(start as i32);
    let mut m = 0;
    let quads = near
        .k
        .chunks_exact(4)
        .zip(near.i.chunks_exact(4).zip(near.j.chunks_exact(4)));
    for (k4, (i4, j4)) in quads {
        let (d2, c) = sums4!(pos, i4, j4, g);
        let apart = _mm256_or_pd(
            _mm256_cmp_pd::<_CMP_GE_OQ>(d2, c),
            _mm256_cmp_pd::<_CMP_EQ_OQ>(d2, zero),
        );
        let bits = _mm256_movemask_pd(apart) as usize;
        let keep = !bits & 15;
        // SAFETY: `k4` holds four u32; an unaligned load.
        let kv = unsafe { _mm_loadu_si128(k4.as_ptr().cast()) };
        let local = _mm_sub_epi32(kv, base);
        let idx = _mm_castps_si128(_mm_permutevar_ps(_mm_castsi128_ps(local), PACK[keep]));
        // (`m ≤ 4 q ≤ RUN − 4` for the q-th quad: the slice is always in bounds.)
        let slot = &mut touching[m..m + 4];
        // SAFETY: `slot` holds four u32; an unaligned store.
        unsafe { _mm_storeu_si128(slot.as_mut_ptr().cast(), idx) };
        m += (0x4332_3221_3221_2110_u64 >> (4 * keep) & 15) as usize; // popcount of keep
                                                                      // A pair that was in contact and is now apart (rare): its history cleared.
        let ks: [usize; 4] = std::array::from_fn(|l| k4[l] as usize - start);
        let was = ks
            .iter()
            .enumerate()
            .fold(0, |w, (l, &k)| w | (usize::from(act[k] != 0) << l));
        if was & bits != 0 {
            for (l, &k) in ks.iter().enumerate() {
                if (was & bits) >> l & 1 != 0 {
                    hist[k] = History::default();
                    act[k] = 0;
                }
            }
        }
    }
    let done = n - n % 4;
    let gap = ctx.p.gap;
    for q in done..n {
        let k = near.k[q] as usize - start;
        let apart = apart(&pos[near.i[q] as usize], &pos[near.j[q] as usize], gap);
        note_touching(touching, &mut m, k, apart, &mut act[k], &mut hist[k]);
    }
    m
}

/// The near list of pairs `(i, j)` (`Simulation::build_near`): the pairs closer than
/// r_i + r_j + `reach` written to `out` (index, i, j; room for every pair and four more),
/// their count returned; the others' history cleared where they were active.
pub(super) fn near_list(
    kernel: Kernel,
    pos: &[[f64; 4]],
    (i, j): (&[u32], &[u32]),
    reach: f64,
    (hist, act): (&mut [History], &mut [u8]),
    out: (&mut [u32], &mut [u32], &mut [u32]),
) -> usize {
    let n = i.len();
    let mut m = 0;
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if kernel == Kernel::Avx {
        // SAFETY: `Kernel::Avx` is only chosen where the CPU reports AVX.
        #[allow(unsafe_code)]
        unsafe {
            (m, done) = near_avx(pos, (i, j), reach, out.0, out.1, out.2);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = kernel;
    let (ok, oi, oj) = out;
    for k in done..n {
        let (a, b) = (pos[i[k] as usize], pos[j[k] as usize]);
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let c = a[3] + b[3] + reach;
        let near = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < c * c;
        ok[m] = k as u32;
        oi[m] = i[k];
        oj[m] = j[k];
        m += usize::from(near);
    }
    // The pairs left out, in the gaps between the near ones: apart, so a pair active
    // last step has its history cleared, as the contact test does.
    let mut next = 0;
    for &k in ok[..m].iter().chain(std::iter::once(&(n as u32))) {
        for q in next..k as usize {
            if act[q] != 0 {
                hist[q] = History::default();
                act[q] = 0;
            }
        }
        next = k as usize + 1;
    }
    m
}

/// `near_list`'s test four pairs at a time: returns the near count and the pairs done
/// (all but the last `n % 4`).
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[allow(unsafe_code)]
unsafe fn near_avx(
    pos: &[[f64; 4]],
    (i, j): (&[u32], &[u32]),
    reach: f64,
    ok: &mut [u32],
    oi: &mut [u32],
    oj: &mut [u32],
) -> (usize, usize) {
    use std::arch::x86_64::*;
    let g = _mm256_set_pd(reach, 0.0, 0.0, 0.0);
    let mut m = 0;
    let quads = i.chunks_exact(4).zip(j.chunks_exact(4));
    let done = i.len() - i.len() % 4;
    for (q, (i4, j4)) in quads.enumerate() {
        let (d2, c) = sums4!(pos, i4, j4, g);
        let keep = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(d2, c)) as usize;
        let perm = PACK[keep];
        let pack = |v: __m128i| _mm_castps_si128(_mm_permutevar_ps(_mm_castsi128_ps(v), perm));
        let k = (4 * q) as i32;
        // SAFETY: `i4`, `j4` hold four u32 each; unaligned loads.
        let (vi, vj) = unsafe {
            (
                _mm_loadu_si128(i4.as_ptr().cast()),
                _mm_loadu_si128(j4.as_ptr().cast()),
            )
        };
        let vk = _mm_set_epi32(k + 3, k + 2, k + 1, k);
        // (`m ≤ 4 q`: each slot is within the room for every pair.)
        let (sk, si, sj) = (&mut ok[m..m + 4], &mut oi[m..m + 4], &mut oj[m..m + 4]);
        // SAFETY: each slot holds four u32; unaligned stores.
        unsafe {
            _mm_storeu_si128(sk.as_mut_ptr().cast(), pack(vk));
            _mm_storeu_si128(si.as_mut_ptr().cast(), pack(vi));
            _mm_storeu_si128(sj.as_mut_ptr().cast(), pack(vj));
        }
        m += (0x4332_3221_3221_2110_u64 >> (4 * keep) & 15) as usize; // popcount of keep
    }
    (m, done)
}

/// `pair_one` out of line, for the few pairs the lanes leave to the scalar law: kept out
/// of the lanes' loop, whose values then stay in registers (compiled at the x86-64
/// baseline even when called from the AVX lanes: the same bits either way).
#[inline(never)]
fn pair_aside<S: Sink>(
    ctx: &PairCtx,
    k: usize,
    kk: usize,
    sink: &mut S,
    h: &mut History,
    ac: &mut u8,
    worst: &mut (f64, usize),
) {
    pair_one(ctx, k, kk, sink, h, ac, worst);
}

/// Four touching pairs (task indices `ks`, increasing) through the lanes; a pair the lanes
/// do not cover goes through `pair_one`, in its place in the order.
#[inline(always)]
fn quad<S: Sink>(
    ctx: &PairCtx,
    start: usize,
    ks: &[usize; W],
    sink: &mut S,
    hist: &mut [History],
    act: &mut [u8],
    worst: &mut (f64, usize),
) {
    let z = F4::default();
    // Gathered straight into lanes (one register each: writing lanes one by one to memory
    // and reading them back as a vector stalls the store forwarding).
    let kk: [usize; W] = std::array::from_fn(|l| start + ks[l]);
    let ii: [usize; W] = std::array::from_fn(|l| ctx.i[kk[l]] as usize);
    let jj: [usize; W] = std::array::from_fn(|l| ctx.j[kk[l]] as usize);
    // The pair laws: one for all four lanes when they share it (always with one
    // material), else gathered.
    let li: [usize; W] = if ctx.p.nmat == 1 {
        [0; W]
    } else {
        std::array::from_fn(|l| {
            ctx.material[ii[l]] as usize * ctx.p.nmat + ctx.material[jj[l]] as usize
        })
    };
    let one_law = li.iter().all(|&x| x == li[0]);
    macro_rules! law {
        ($f:ident) => {
            if one_law {
                F4::splat(ctx.laws[li[0]].$f)
            } else {
                F4(std::array::from_fn(|l| ctx.laws[li[l]].$f))
            }
        };
    }
    let hs: [&History; W] = std::array::from_fn(|l| &hist[ks[l]]);
    macro_rules! lanes {
        ($e:expr) => {
            F4([$e(0), $e(1), $e(2), $e(3)])
        };
    }
    // The rolling torque's history is read and written by EPSD and constant torque (no
    // rolling friction leaves it as it is).
    let keeps_roll = !matches!(ctx.p.rolling, Rolling::None);
    // Each lane's record read whole (one load of a centre and radius), then transposed.
    let pa: [F4; 4] = transpose(ii.map(|i| ctx.pos_r[i]));
    let pb: [F4; 4] = transpose(jj.map(|j| ctx.pos_r[j]));
    let d = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
    let (ra, rb) = (pa[3], pb[3]);
    let wi: V3 = transpose(ii.map(|i| ctx.omega[i]));
    let wj: V3 = transpose(jj.map(|j| ctx.omega[j]));
    let vi: V3 = transpose(ii.map(|i| ctx.vel[i]));
    let vj: V3 = transpose(jj.map(|j| ctx.vel[j]));
    let xi: V3 = transpose(hs.map(|h| h.xi));
    let roll: V3 = if keeps_roll {
        transpose(hs.map(|h| h.roll))
    } else {
        [z; 3]
    };
    let r_eff = lanes!(|l: usize| ctx.consts[kk[l]][0]);
    let m_eff = lanes!(|l: usize| ctx.m_eff(kk[l]));
    let e_star = law!(e_star);
    let g_star = law!(g_star);
    let damp = law!(damp);
    let mu = law!(mu);
    let mu_r = law!(mu_r);
    let t_over_n = law!(t_over_n);
    let scalar = law!(gamma).gt(z);
    let dt = F4::splat(ctx.p.dt);
    // Kinematics (`pair_one`).
    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let rs = ra + rb;
    let dist = d2.sqrt();
    let inv = F4::splat(1.0) / dist;
    let n = [d[0] * inv, d[1] * inv, d[2] * inv];
    let delta = rs - dist;
    let half = F4::splat(0.5);
    let li = ra - half * delta;
    let lj = rb - half * delta;
    let wsum = [
        li * wi[0] + lj * wj[0],
        li * wi[1] + lj * wj[1],
        li * wi[2] + lj * wj[2],
    ];
    let wxn = cross(&wsum, &n);
    let vrel = [
        vi[0] - vj[0] + wxn[0],
        vi[1] - vj[1] + wxn[1],
        vi[2] - vj[2] + wxn[2],
    ];
    let wrel = [wi[0] - wj[0], wi[1] - wj[1], wi[2] - wj[2]];
    // The law (`contact::evaluate`, no cohesion, positive overlap).
    let a = (r_eff * delta).sqrt();
    let f_el = F4::splat(4.0 / 3.0) * e_star * a * delta;
    let vn = dot(&vrel, &n);
    let sn = F4::splat(2.0) * e_star * a;
    let gn = damp * (sn * m_eff).sqrt();
    let fn_tot = f_el + gn * vn;
    let vt = [
        vrel[0] - vn * n[0],
        vrel[1] - vn * n[1],
        vrel[2] - vn * n[2],
    ];
    let xp = to_plane(&xi, &n);
    let xi = [xp[0] + vt[0] * dt, xp[1] + vt[1] * dt, xp[2] + vt[2] * dt];
    let st = F4::splat(8.0) * g_star * a;
    let ft = [-st * xi[0], -st * xi[1], -st * xi[2]];
    let fc = mu * fn_tot.pos();
    let fs2 = dot(&ft, &ft);
    let slide = fs2.gt(fc * fc);
    let gt = gn * t_over_n;
    // The Coulomb cut's square root and division only where a lane slides (the other
    // lanes' outcome is the same either way).
    let (xi, ft) = if slide.iter().any(|&b| b) {
        let s = fc / fs2.sqrt();
        (
            [
                sel(slide, xi[0] * s, xi[0]),
                sel(slide, xi[1] * s, xi[1]),
                sel(slide, xi[2] * s, xi[2]),
            ],
            [
                sel(slide, ft[0] * s, ft[0] - gt * vt[0]),
                sel(slide, ft[1] * s, ft[1] - gt * vt[1]),
                sel(slide, ft[2] * s, ft[2] - gt * vt[2]),
            ],
        )
    } else {
        (
            xi,
            [ft[0] - gt * vt[0], ft[1] - gt * vt[1], ft[2] - gt * vt[2]],
        )
    };
    let f = [
        ft[0] - fn_tot * n[0],
        ft[1] - fn_tot * n[1],
        ft[2] - fn_tot * n[2],
    ];
    let f_rep = f_el.pos();
    let (tr, roll) = match ctx.p.rolling {
        Rolling::None => ([z; 3], roll),
        Rolling::ConstantTorque => {
            // `contact::constant_torque`, the same operations; lanes without rolling
            // friction keep zeros.
            let on = mu_r.gt(z);
            let wt = to_plane(&wrel, &n);
            let m = to_plane(&roll, &n);
            let c = lanes!(|l: usize| ctx.roll_c[ii[l]] + ctx.roll_c[jj[l]]);
            let step = F4::splat(1.0) / (c * dt);
            let (ks, cs) = (F4::splat(HOLD_SPRING) * step, F4::splat(HOLD_DAMPER) * step);
            let m = [m[0] - ks * wt[0], m[1] - ks * wt[1], m[2] - ks * wt[2]];
            let t = [m[0] - cs * wt[0], m[1] - cs * wt[1], m[2] - cs * wt[2]];
            let (t, cut) = cut_back(t, mu_r * r_eff * f_rep);
            let m: V3 = std::array::from_fn(|d| sel(cut, t[d], m[d]));
            (
                std::array::from_fn(|d| sel(on, t[d], z)),
                std::array::from_fn(|d| sel(on, m[d], roll[d])),
            )
        }
        Rolling::Epsd => {
            let wt = to_plane(&wrel, &n);
            let m = to_plane(&roll, &n);
            let kn = F4::splat(4.0 / 3.0) * e_star * a;
            let kr = F4::splat(2.25) * kn * mu_r * mu_r * r_eff * r_eff;
            let m = [
                m[0] - kr * wt[0] * dt,
                m[1] - kr * wt[1] * dt,
                m[2] - kr * wt[2] * dt,
            ];
            let (m, _) = cut_back(m, mu_r * r_eff * f_rep);
            (m, m)
        }
    };
    let nxf = cross(&n, &f);
    let ti = [
        li * nxf[0] + tr[0],
        li * nxf[1] + tr[1],
        li * nxf[2] + tr[2],
    ];
    let tj = [
        lj * nxf[0] - tr[0],
        lj * nxf[1] - tr[1],
        lj * nxf[2] - tr[2],
    ];
    let limit = F4::splat(ctx.overlap_limit);
    for l in 0..W {
        let k = ks[l];
        let kk = kk[l];
        // Not for the lanes: the scalar law's other branches (cohesion; no overlap, or a
        // NaN one, which the scalar law turns inactive).
        let covered = !scalar[l] && delta.0[l] > 0.0;
        if !covered {
            pair_aside(ctx, k, kk, sink, &mut hist[k], &mut act[k], worst);
            continue;
        }
        let rmin = ra.0[l].min(rb.0[l]);
        if delta.0[l] > limit.0[l] * rmin && worst.1 == usize::MAX {
            *worst = (delta.0[l] / rmin, kk);
        }
        let h = &mut hist[k];
        h.xi = [xi[0].0[l], xi[1].0[l], xi[2].0[l]];
        if keeps_roll {
            h.roll = [roll[0].0[l], roll[1].0[l], roll[2].0[l]];
        }
        act[k] = 1;
        ctx.count_group(kk);
        let o = PairOut {
            f: [f[0].0[l], f[1].0[l], f[2].0[l]],
            ti: [ti[0].0[l], ti[1].0[l], ti[2].0[l]],
            tj: [tj[0].0[l], tj[1].0[l], tj[2].0[l]],
        };
        sink.put(k, ii[l], jj[l], o);
    }
}
