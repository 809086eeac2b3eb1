//! The kernels of a step: pair forces (pass 1) and the body pass (sum, walls, integrate).

use super::*;
use crate::dem::contact::{evaluate, Kin};
use crate::dem::engine::lanes::Kernel;
use nalgebra::{Matrix3, Quaternion};

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PairOut {
    pub f: [f64; 3],
    pub ti: [f64; 3],
    pub tj: [f64; 3],
}

pub(super) struct PairCtx<'a> {
    pub(super) p: StepParams,
    pub(super) laws: &'a [PairLaw],
    pub(super) i: &'a [u32],
    pub(super) j: &'a [u32],
    pub(super) pos_r: &'a [[f64; 4]],
    pub(super) vel: &'a [[f64; 3]],
    pub(super) omega: &'a [[f64; 3]],
    /// Per-pair constants: R*, m*.
    pub(super) consts: &'a [[f64; 2]],
    /// Each sphere's rolling compliance (`Spheres::roll_c`).
    pub(super) roll_c: &'a [f64],
    /// Whether any two listed pairs share a body pair (else `gcount` is not maintained).
    pub(super) grouped: bool,
    /// One thread runs the pass's tasks in turn: the group counts need no locked add.
    pub(super) exclusive: bool,
    pub(super) group: &'a [u32],
    pub(super) group_count: &'a [u32],
    pub(super) group_next: &'a [AtomicU32],
    pub(super) overlap_limit: f64,
    pub(super) material: &'a [u16],
    /// The near list (`Near`), which the vector lanes test instead of every listed pair
    /// (empty, and unused, with the scalar kernel).
    pub(super) near: Near<'a>,
}

/// The listed pairs that may touch until some sphere has moved half the near skin since
/// the near list was made (`Simulation::build_near`): their indices (increasing) and
/// spheres. Every other listed pair is apart until then, and was found apart (its
/// history cleared) when the list was made: testing only these gives the same contacts,
/// in the same order, as testing every listed pair.
#[derive(Clone, Copy)]
pub(super) struct Near<'a> {
    pub(super) k: &'a [u32],
    pub(super) i: &'a [u32],
    pub(super) j: &'a [u32],
}

#[inline(always)]
pub(super) fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Pair forces for pairs `start..start+out.len()`; returns the largest overlap fraction
/// and its pair index.
pub(super) enum PairTask<'a> {
    Intra {
        k0: usize,
        s0: usize,
        acc: &'a mut [Sums],
        h: &'a mut [History],
        a: &'a mut [u8],
    },
    Cross {
        k0: usize,
        out: &'a mut [PairOut],
        h: &'a mut [History],
        a: &'a mut [u8],
    },
}

/// Where a pair's force goes: the per-pair array (parallel path) or straight into the
/// spheres' sums (one-thread path, in pair order).
/// A sphere's sums of one step: force, torque, and the count of its contacts.
pub(super) type Sums = [f64; 7];

pub(super) trait Sink {
    fn put(&mut self, k: usize, i: usize, j: usize, o: PairOut);
}

pub(super) struct Store<'a> {
    pub(super) out: &'a mut [PairOut],
}

impl Sink for Store<'_> {
    #[inline(always)]
    fn put(&mut self, k: usize, _i: usize, _j: usize, o: PairOut) {
        self.out[k] = o;
    }
}

pub(super) struct Scatter<'a> {
    pub(super) acc: &'a mut [Sums],
    pub(super) s0: usize,
}

impl Sink for Scatter<'_> {
    #[inline(always)]
    fn put(&mut self, _k: usize, i: usize, j: usize, o: PairOut) {
        let a = &mut self.acc[i - self.s0];
        for d in 0..3 {
            a[d] += o.f[d];
            a[d + 3] += o.ti[d];
        }
        a[6] += 1.0;
        let b = &mut self.acc[j - self.s0];
        for d in 0..3 {
            b[d] -= o.f[d];
            b[d + 3] += o.tj[d];
        }
        b[6] += 1.0;
    }
}

/// One task's listed pairs `start .. start + hist.len()`: their history and activity, and
/// where their forces go.
pub(super) struct Job<'a, S> {
    pub(super) start: usize,
    pub(super) sink: S,
    pub(super) hist: &'a mut [History],
    pub(super) act: &'a mut [u8],
}

impl<'a, S> Job<'a, S> {
    pub(super) fn parts(self) -> (usize, S, &'a mut [History], &'a mut [u8]) {
        (self.start, self.sink, self.hist, self.act)
    }
}

/// Runs a task's pairs through `kernel`; returns the largest overlap fraction above the
/// limit and its pair index (the first such pair).
fn run_pairs<S: Sink>(kernel: Kernel, ctx: &PairCtx, job: Job<S>) -> (f64, usize) {
    match kernel {
        Kernel::Scalar => pair_kernel(ctx, job),
        v => super::lanes::pair_kernel_lanes(v, ctx, job),
    }
}

impl PairTask<'_> {
    /// Runs the task's pairs through `kernel` (see `run_pairs`).
    pub(super) fn run(self, kernel: Kernel, ctx: &PairCtx) -> (f64, usize) {
        match self {
            PairTask::Intra { k0, s0, acc, h, a } => {
                let job = Job {
                    start: k0,
                    sink: Scatter { acc, s0 },
                    hist: h,
                    act: a,
                };
                run_pairs(kernel, ctx, job)
            }
            PairTask::Cross { k0, out, h, a } => {
                let job = Job {
                    start: k0,
                    sink: Store { out },
                    hist: h,
                    act: a,
                };
                run_pairs(kernel, ctx, job)
            }
        }
    }
}

/// Listed pair `kk`: its spheres, their centres and radii `[x, y, z, r]`, d = b − a, |d|²
/// and the radii's sum.
pub(super) struct Geom {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) a: [f64; 4],
    pub(super) b: [f64; 4],
    pub(super) d: [f64; 3],
    pub(super) d2: f64,
    pub(super) rs: f64,
}

impl Geom {
    #[inline(always)]
    pub(super) fn of(ctx: &PairCtx, kk: usize) -> Geom {
        let i = ctx.i[kk] as usize;
        let j = ctx.j[kk] as usize;
        let a = ctx.pos_r[i];
        let b = ctx.pos_r[j];
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        Geom {
            i,
            j,
            a,
            b,
            d,
            d2,
            rs: a[3] + b[3],
        }
    }
    /// The contact test: too far apart (beyond the JKR gap) or coincident.
    #[inline(always)]
    pub(super) fn apart(&self, gap: f64) -> bool {
        (self.d2 >= (self.rs + gap) * (self.rs + gap)) | (self.d2 == 0.0)
    }
}

/// The scalar pair kernel (the reference; see `lanes.rs` for the vector one, which gives
/// the same bits).
fn pair_kernel<S: Sink>(ctx: &PairCtx, job: Job<S>) -> (f64, usize) {
    let (start, mut sink, hist, act) = job.parts();
    let mut worst = (0.0f64, usize::MAX);
    for (k, (h, ac)) in hist.iter_mut().zip(act.iter_mut()).enumerate() {
        let kk = start + k;
        if Geom::of(ctx, kk).apart(ctx.p.gap) {
            // Only a pair active last step can hold history (see `rebuild`): one byte read
            // instead of the whole history for the many listed pairs not in contact.
            if *ac != 0 {
                *h = History::default();
                *ac = 0;
            }
            continue;
        }
        pair_one(ctx, k, kk, &mut sink, h, ac, &mut worst);
    }
    worst
}

/// The contact of listed pair `kk` (`k` within the task) that passed the distance test:
/// its law, history, activity, group count and output.
#[inline(always)]
pub(super) fn pair_one<S: Sink>(
    ctx: &PairCtx,
    k: usize,
    kk: usize,
    sink: &mut S,
    h: &mut History,
    ac: &mut u8,
    worst: &mut (f64, usize),
) {
    let Geom {
        i,
        j,
        a,
        b,
        d,
        d2,
        rs,
    } = Geom::of(ctx, kk);
    let dist = d2.sqrt();
    let inv = 1.0 / dist;
    let n = [d[0] * inv, d[1] * inv, d[2] * inv];
    let delta = rs - dist;
    if delta > ctx.overlap_limit * a[3].min(b[3]) && worst.1 == usize::MAX {
        *worst = (delta / a[3].min(b[3]), kk);
    }
    let li = a[3] - 0.5 * delta;
    let lj = b[3] - 0.5 * delta;
    let wi = ctx.omega[i];
    let wj = ctx.omega[j];
    let wsum = [
        li * wi[0] + lj * wj[0],
        li * wi[1] + lj * wj[1],
        li * wi[2] + lj * wj[2],
    ];
    let wxn = cross(&wsum, &n);
    let vi = ctx.vel[i];
    let vj = ctx.vel[j];
    let vrel = [
        vi[0] - vj[0] + wxn[0],
        vi[1] - vj[1] + wxn[1],
        vi[2] - vj[2] + wxn[2],
    ];
    let kin = Kin {
        n,
        delta,
        vrel,
        wrel: [wi[0] - wj[0], wi[1] - wj[1], wi[2] - wj[2]],
        r_eff: ctx.consts[kk][0],
        m_eff: ctx.m_eff(kk),
        roll_c: ctx.roll_c[i] + ctx.roll_c[j],
    };
    let law = &ctx.laws[ctx.material[i] as usize * ctx.p.nmat + ctx.material[j] as usize];
    let (f, tr) = evaluate(law, ctx.p.rolling, &kin, h, ctx.p.dt);
    if !(delta > 0.0 || h.bonded) {
        *ac = 0;
        return;
    }
    *ac = 1;
    ctx.count_group(kk);
    let nxf = cross(&n, &f);
    let o = PairOut {
        f,
        ti: [
            li * nxf[0] + tr[0],
            li * nxf[1] + tr[1],
            li * nxf[2] + tr[2],
        ],
        tj: [
            lj * nxf[0] - tr[0],
            lj * nxf[1] - tr[1],
            lj * nxf[2] - tr[2],
        ],
    };
    sink.put(k, i, j, o);
}

impl PairCtx<'_> {
    /// The pair's effective mass for damping: m* / N, N its body pair's contacts last step.
    #[inline(always)]
    pub(super) fn m_eff(&self, kk: usize) -> f64 {
        if self.grouped {
            self.consts[kk][1] / self.group_count[self.group[kk] as usize].max(1) as f64
        } else {
            self.consts[kk][1]
        }
    }
    /// Counts an active pair in its body pair's contacts of this step.
    #[inline(always)]
    pub(super) fn count_group(&self, kk: usize) {
        if self.grouped {
            let g = &self.group_next[self.group[kk] as usize];
            if self.exclusive {
                // The same count, by a plain load and store (nothing runs beside it).
                g.store(g.load(Ordering::Relaxed) + 1, Ordering::Relaxed);
            } else {
                g.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

pub(super) struct BodyCtx<'a> {
    pub(super) p: StepParams,
    pub(super) laws: &'a [PairLaw],
    pub(super) cross_start: &'a [u32],
    pub(super) jstart: &'a [u32],
    pub(super) jlist: &'a [u32],
    pub(super) out: &'a [PairOut],
    pub(super) cross0: usize,
    pub(super) active: &'a [u8],
    pub(super) material: &'a [u16],
    pub(super) offset: &'a [[f64; 3]],
    pub(super) at_build: &'a [[f64; 3]],
    pub(super) skin: &'a [f64],
    /// Centres when the near list was made, and (half the near skin)².
    pub(super) at_near: &'a [[f64; 3]],
    pub(super) near_half2: f64,
    pub(super) wall_mask: &'a [u64],
    pub(super) walls: &'a [WallSpec],
    pub(super) wall_now: &'a [WallNow],
    /// Scalar: the reference body pass; a vector kernel: like bodies in lanes.
    pub(super) kernel: Kernel,
}

pub(super) struct BodyChunk<'a> {
    pub(super) bodies: &'a mut [Body],
    pub(super) pos_r: &'a mut [[f64; 4]],
    pub(super) vel: &'a mut [[f64; 3]],
    pub(super) omega: &'a mut [[f64; 3]],
    /// Intra-block contact sums scattered by the pair pass (read and cleared here).
    pub(super) acc: &'a mut [Sums],
    /// The chunk's spheres' rolling compliances, written for the next step.
    pub(super) roll_c: &'a mut [f64],
    pub(super) s0: usize,
    pub(super) b0: usize,
}

#[derive(Clone, Debug, Default)]
pub(super) struct BodyReport {
    /// `MOVED` where a sphere moved more than half its skin since the rebuild (rebuild),
    /// `MOVED_NEAR` more than half the near skin since the near list was made.
    pub(super) moved: u8,
    /// First (lowest index) body with a non-finite state, and what.
    pub(super) bad: Option<(usize, String)>,
    pub(super) speed2: f64,
    pub(super) fast: usize,
}

/// Sphere `s`'s contact sums: the intra-block ones `a` (taken) and the cross-block pairs'
/// forces, torques and count from the per-pair array.
#[inline(always)]
pub(super) fn gather(ctx: &BodyCtx, s: usize, a: &mut Sums) -> ([f64; 3], [f64; 3], f64) {
    let a = std::mem::take(a);
    let (mut fs, mut ts, mut n) = ([a[0], a[1], a[2]], [a[3], a[4], a[5]], a[6]);
    for &k in &ctx.jlist[ctx.jstart[s] as usize..ctx.jstart[s + 1] as usize] {
        if ctx.active[k as usize] == 0 {
            continue;
        }
        n += 1.0;
        let o = &ctx.out[k as usize - ctx.cross0];
        for d in 0..3 {
            fs[d] -= o.f[d];
            ts[d] += o.tj[d];
        }
    }
    for k in ctx.cross_start[s] as usize..ctx.cross_start[s + 1] as usize {
        if ctx.active[k] == 0 {
            continue;
        }
        n += 1.0;
        let o = &ctx.out[k - ctx.cross0];
        for d in 0..3 {
            fs[d] += o.f[d];
            ts[d] += o.ti[d];
        }
    }
    (fs, ts, n)
}

/// Writes `body`'s rolling compliance for the next step, N / I_min (N its `n` sphere
/// contacts and its wall contacts, at least one), on each of its spheres.
#[inline(always)]
pub(super) fn set_roll_c(cs: &mut ChunkSpheres, body: &Body, n: f64) {
    let c = roll_c(body, n);
    let l0 = body.first as usize - cs.s0;
    cs.roll_c[l0..l0 + body.count as usize].fill(c);
}

/// `body`'s rolling compliance N / I_min from its `n` sphere contacts (`set_roll_c`).
#[inline(always)]
pub(super) fn roll_c(body: &Body, n: f64) -> f64 {
    let n = (n + body.walls.len() as f64).max(1.0);
    // The smallest moment by comparisons (the moments are finite and positive: the same
    // value as `f64::min`, without its NaN handling).
    let i = &body.inertia;
    let lo = if i.y < i.x { i.y } else { i.x };
    n / if i.z < lo { i.z } else { lo }
}

/// The body pass over a chunk: the scalar reference (`Kernel::Scalar`), or with runs of
/// four like bodies integrated in lanes (`body_lanes.rs`; the same bits).
pub(super) fn body_kernel(ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    match ctx.kernel {
        Kernel::Scalar => body_scalar(ctx, c),
        v => super::body_lanes::body_kernel_lanes(v, ctx, c),
    }
}

/// The sphere state of a chunk that the body pass reads and writes (all but the bodies).
pub(super) struct ChunkSpheres<'a> {
    pub(super) pos_r: &'a mut [[f64; 4]],
    pub(super) vel: &'a mut [[f64; 3]],
    pub(super) omega: &'a mut [[f64; 3]],
    pub(super) acc: &'a mut [Sums],
    pub(super) roll_c: &'a mut [f64],
    pub(super) s0: usize,
}

impl<'a> BodyChunk<'a> {
    pub(super) fn split(self) -> (&'a mut [Body], ChunkSpheres<'a>, usize) {
        (
            self.bodies,
            ChunkSpheres {
                pos_r: self.pos_r,
                vel: self.vel,
                omega: self.omega,
                acc: self.acc,
                roll_c: self.roll_c,
                s0: self.s0,
            },
            self.b0,
        )
    }
}

/// Total force and torque on `body` (about its centre): gravity, its spheres' contact
/// sums (intra-block ones taken from `acc`, cross-block ones gathered), their wall
/// contacts, and the spheres' lever arms.
#[inline(always)]
pub(super) fn body_forces(
    ctx: &BodyCtx,
    cs: &mut ChunkSpheres,
    body: &mut Body,
    wc: &mut Vec<WallContact>,
) -> (Vec3, Vec3) {
    let point = matches!(body.rot, Rot::Point);
    let mut f = ctx.p.gravity * body.mass;
    let mut t = Vec3::zeros();
    // The body's wall contacts act in parallel on its mass (a clump lying on a floor,
    // or on a container cap that coincides with a table plane): each is damped with
    // m/N, N the wall contacts held from the last step (see `pair_pass`).
    let mut wall_m_eff = None;
    let mut n = 0.0;
    for s in body.first as usize..(body.first + body.count) as usize {
        let ls = s - cs.s0;
        // Intra-block pairs were summed in pair order by the pair pass; add the
        // cross-block pairs in pair order (those where s is j have i < s, so they come
        // first). The order depends on the blocks only, never on the threads.
        let (mut fs, mut ts, ns) = gather(ctx, s, &mut cs.acc[ls]);
        n += ns;
        let mask = ctx.wall_mask[s];
        if mask != 0 && !ctx.walls.is_empty() {
            // Only `wall_forces` changes `body.walls`: computed at its first call, this
            // is the count from the last step.
            let wall_m_eff = *wall_m_eff.get_or_insert_with(|| wall_mass(body));
            sphere_walls(
                ctx,
                body,
                s,
                (&cs.pos_r[ls], &cs.vel[ls], &cs.omega[ls]),
                mask,
                (wall_m_eff, cs.roll_c[ls]),
                wc,
                &mut fs,
                &mut ts,
            );
        }
        let fsv = Vec3::from(fs);
        f += fsv;
        t += Vec3::from(ts);
        if !point {
            let p = cs.pos_r[ls];
            let r = Vec3::new(p[0], p[1], p[2]) - body.x;
            t += r.cross(&fsv);
        }
    }
    set_roll_c(cs, body, n);
    (f, t)
}

/// The mass each of a body's wall contacts is damped with: m / N, N its wall contacts of
/// the last step (m / 1 = m exactly: no division for one contact or none).
#[inline(always)]
pub(super) fn wall_mass(body: &Body) -> f64 {
    match body.walls.len() {
        0 | 1 => body.mass,
        n => body.mass / n as f64,
    }
}

/// `wall_forces` out of line: only the spheres near a wall call it, and the body loops
/// keep their values in registers without it (it runs at the x86-64 baseline also when
/// called from the AVX body lanes: the same bits). The sphere's state comes by reference,
/// read from its arrays: a copy built on the stack by the caller and read back in wider
/// loads stalled the store forwarding (a quarter of this function's samples).
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub(super) fn sphere_walls(
    ctx: &BodyCtx,
    body: &mut Body,
    s: usize,
    (p, v, w): (&[f64; 4], &[f64; 3], &[f64; 3]),
    mask: u64,
    (m_eff, roll_c): (f64, f64),
    wc: &mut Vec<WallContact>,
    fs: &mut [f64; 3],
    ts: &mut [f64; 3],
) {
    wall_forces(
        ctx,
        body,
        s,
        (*p, *v, *w),
        mask,
        (m_eff, roll_c),
        wc,
        fs,
        ts,
    );
}

/// `BodyReport::moved`: the rebuild is due.
pub(super) const MOVED: u8 = 1;
/// `BodyReport::moved`: the near list is due.
pub(super) const MOVED_NEAR: u8 = 2;

/// Writes sphere `s`'s new centre, velocity and spin; returns `MOVED` if it moved more
/// than half its skin since the rebuild, `MOVED_NEAR` more than half the near skin since
/// the near list was made.
#[inline(always)]
pub(super) fn place(
    ctx: &BodyCtx,
    cs: &mut ChunkSpheres,
    s: usize,
    x: [f64; 3],
    v: [f64; 3],
    w: [f64; 3],
) -> u8 {
    let ls = s - cs.s0;
    let radius = cs.pos_r[ls][3];
    cs.pos_r[ls] = [x[0], x[1], x[2], radius];
    cs.vel[ls] = v;
    cs.omega[ls] = w;
    let xb = ctx.at_build[s];
    let d2 = (x[0] - xb[0]).powi(2) + (x[1] - xb[1]).powi(2) + (x[2] - xb[2]).powi(2);
    let half = 0.5 * ctx.skin[s];
    // d2 > half² exactly when d2 / half² > 1 in floating point (positive finite).
    let xn = ctx.at_near[s];
    let dn2 = (x[0] - xn[0]).powi(2) + (x[1] - xn[1]).powi(2) + (x[2] - xn[2]).powi(2);
    u8::from(d2 > half * half) | u8::from(dn2 > ctx.near_half2) << 1
}

/// Notes body `bidx`'s state in the report (bodies in index order: the first bad one and
/// the first fastest are kept).
#[inline(always)]
pub(super) fn note(rep: &mut BodyReport, bidx: usize, ok: bool, sp2: f64) {
    if !ok && rep.bad.is_none() {
        rep.bad = Some((
            bidx,
            "non-finite position, velocity or angular momentum".to_string(),
        ));
    }
    if sp2 > rep.speed2 {
        rep.speed2 = sp2;
        rep.fast = bidx;
    }
}

/// The leapfrog of a body's centre and angular momentum under force `f` and torque `t`:
/// its speed², whether its state is finite, and its velocity at the next force time.
#[inline(always)]
pub(super) fn leap(body: &mut Body, f: Vec3, t: Vec3, dt: f64) -> (f64, bool, Vec3) {
    body.v += f * body.dt_m;
    body.x += body.v * dt;
    body.l += t * dt;
    let sp2 = body.v.norm_squared();
    // NaN and ±∞ propagate through the sum: one test instead of nine.
    let ok = (body.x.sum() + body.v.sum() + body.l.sum()).is_finite();
    // Spheres follow. The contact law sees velocities extrapolated to the next force
    // time, v(t+dt) ≈ v(t+dt/2) + a dt/2, not the leapfrog half-step ones: this removes
    // the half-step lag of the damping (restitution error 4 % → < 1 % at e = 0.2).
    let vp = body.v + f * body.half_dt_m;
    (sp2, ok, vp)
}

/// Integrates one body (leapfrog) under force `f` and torque `t` and places its spheres.
#[inline(always)]
pub(super) fn body_one(
    ctx: &BodyCtx,
    cs: &mut ChunkSpheres,
    body: &mut Body,
    bidx: usize,
    (f, t): (Vec3, Vec3),
    rep: &mut BodyReport,
) {
    let dt = ctx.p.dt;
    let point = matches!(body.rot, Rot::Point);
    let (sp2, ok, vp) = leap(body, f, t, dt);
    if point {
        // One sphere at the centre: no rotation matrix (`turn` would return the
        // identity; reading it back from memory stalled the store forwarding).
        body.w = body.l * body.inv_inertia.x;
        let wp = (body.l + t * (0.5 * dt)) * body.inv_inertia.x;
        let s = body.first as usize;
        rep.moved |= place(ctx, cs, s, body.x.into(), vp.into(), wp.into());
    } else {
        let m = turn(body, dt);
        let wp = match body.rot {
            Rot::Point | Rot::Iso => (body.l + t * (0.5 * dt)) * body.inv_inertia.x,
            _ => body.w + inv_inertia_world(body, &m, &(t * (0.5 * dt))),
        };
        for s in body.first as usize..(body.first + body.count) as usize {
            let r = m * Vec3::from(ctx.offset[s]);
            let (x, v) = (body.x + r, vp + wp.cross(&r));
            rep.moved |= place(ctx, cs, s, x.into(), v.into(), wp.into());
        }
    }
    note(rep, bidx, ok, sp2);
}

/// The scalar body pass (the reference).
fn body_scalar(ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    let mut rep = BodyReport::default();
    let mut wc: Vec<WallContact> = Vec::new();
    let (bodies, mut cs, b0) = c.split();
    for (kb, body) in bodies.iter_mut().enumerate() {
        let ft = body_forces(ctx, &mut cs, body, &mut wc);
        body_one(ctx, &mut cs, body, b0 + kb, ft, &mut rep);
    }
    rep
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn wall_forces(
    ctx: &BodyCtx,
    body: &mut Body,
    s: usize,
    (p, v, w): ([f64; 4], [f64; 3], [f64; 3]),
    mask: u64,
    (m_eff, roll_c): (f64, f64),
    wc: &mut Vec<WallContact>,
    fs: &mut [f64; 3],
    ts: &mut [f64; 3],
) {
    let c = Vec3::new(p[0], p[1], p[2]);
    let r = p[3];
    let local_s = (s - body.first as usize) as u32;
    let had = !body.walls.is_empty();
    for h in body.walls.iter_mut().filter(|h| h.sphere == local_s) {
        h.touched = false;
    }
    for (k, (wall, now)) in ctx.walls.iter().zip(ctx.wall_now).enumerate() {
        if mask & (1 << k) == 0 {
            continue;
        }
        wc.clear();
        let local = if now.identity {
            c
        } else {
            now.m.tr_mul(&(c - now.trans))
        };
        wall.surface.contacts(&local, r, ctx.p.gap, wc);
        for contact in wc.iter() {
            // Wall → sphere.
            let nw = if now.identity {
                contact.normal
            } else {
                now.m * contact.normal
            };
            let n = -nw;
            let delta = contact.overlap;
            let lever = r - 0.5 * delta;
            let arm = n * lever;
            let wv = Vec3::from(w);
            let vc = Vec3::from(v) + wv.cross(&arm);
            let pw = c + arm;
            let vwall = if now.moving {
                now.vel + now.omega.cross(&(pw - now.pivot))
            } else {
                Vec3::zeros()
            };
            let law = &ctx.laws[ctx.material[s] as usize * ctx.p.nmat + now.material as usize];
            let key = (local_s, k as u32, contact.feature);
            let pos = body
                .walls
                .iter()
                .position(|h| (h.sphere, h.wall, h.feature) == key);
            let mut hist = pos.map(|i| body.walls[i].h).unwrap_or_default();
            let kin = Kin {
                n: n.into(),
                delta,
                vrel: (vc - vwall).into(),
                wrel: (wv - now.omega).into(),
                // A fixed sphere of the wall touches like a particle: R* = r R / (r + R).
                r_eff: wall
                    .surface
                    .feature_radius(contact.feature)
                    .map_or(r, |rw| r * rw / (r + rw)),
                m_eff,
                roll_c,
            };
            let (f, tr) = evaluate(law, ctx.p.rolling, &kin, &mut hist, ctx.p.dt);
            let fv = Vec3::from(f);
            let tq = arm.cross(&fv) + Vec3::from(tr);
            for d in 0..3 {
                fs[d] += f[d];
                ts[d] += tq[d];
            }
            let active = hist != History::default() || delta > 0.0;
            match pos {
                Some(i) => {
                    body.walls[i].h = hist;
                    body.walls[i].touched = active;
                }
                None if active => body.walls.push(WallHist {
                    sphere: key.0,
                    wall: key.1,
                    feature: key.2,
                    touched: true,
                    h: hist,
                }),
                None => {}
            }
        }
    }
    if had {
        body.walls.retain(|h| h.sphere != local_s || h.touched);
    }
}
/// How a body turns (from its principal moments, fixed at creation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Rot {
    /// A single sphere at the centre of mass: no orientation to track.
    Point,
    /// Three equal moments: ω = L / I.
    Iso,
    /// Two equal moments I_t about the axes other than `axis` (a rod, a symmetric clump):
    /// ω = L / I_t + d (L·a) a, a the symmetry axis in the world, d = 1/I_a − 1/I_t. With L
    /// held over a step the motion is exact: a spin d (L·a) about a, then a rotation
    /// L / I_t about L.
    Axi { axis: usize, inv_t: f64, d: f64 },
    /// Three different moments: implicit midpoint rule, one corrector.
    General,
}

impl Rot {
    pub(super) fn of(inertia: &Vec3, single_centred: bool) -> Rot {
        let (lo, hi) = (inertia.min(), inertia.max());
        if single_centred {
            return Rot::Point;
        }
        if hi - lo <= 1e-12 * hi {
            return Rot::Iso;
        }
        // `clump_props` integrates on a grid: a rod's two transverse moments come out
        // different by ~1e-4 (7e-5 for the sugarcane rod), an artefact below the grid's
        // own error (~0.3 %). Moments within 1e-3 are taken as equal (their mean).
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * hi;
        let axis = if close(inertia.y, inertia.z) {
            Some(0)
        } else if close(inertia.x, inertia.z) {
            Some(1)
        } else if close(inertia.x, inertia.y) {
            Some(2)
        } else {
            None
        };
        match axis {
            Some(u) => {
                let (a, b) = ((u + 1) % 3, (u + 2) % 3);
                let it = 0.5 * (inertia[a] + inertia[b]);
                Rot::Axi {
                    axis: u,
                    inv_t: 1.0 / it,
                    d: 1.0 / inertia[u] - 1.0 / it,
                }
            }
            None => Rot::General,
        }
    }
}

/// exp of a rotation vector `v` (angle |v| about v/|v|) as a unit quaternion, by the
/// Taylor series of cos(θ/2) and sin(θ/2)/(θ/2) to the 8th order after halving the
/// angle until θ/2 ≤ 1/8, then squaring back: only +, −, ×, / (no libm, no fused
/// multiply–add), so the same bits on any x86-64. Truncation error below 3e-16 (the x^10 term).
#[inline]
pub(super) fn quat_exp(v: &Vec3) -> UnitQuaternion<f64> {
    let mut h = v * 0.5;
    let mut h2 = h.norm_squared();
    let mut k = 0;
    while h2 > 1.0 / 64.0 && k < 60 {
        h *= 0.5;
        h2 *= 0.25;
        k += 1;
    }
    let c = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)));
    let s = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)));
    let mut q = Quaternion::new(c, s * h.x, s * h.y, s * h.z);
    for _ in 0..k {
        q = q * q;
    }
    // |q| = 1 to rounding (the series is exact to 3e-16); the body renormalises.
    UnitQuaternion::new_unchecked(q)
}

/// Advances a body's orientation over `dt` with its angular momentum `l` held, sets its
/// angular velocity, and returns its rotation matrix (body → world) at the new pose.
#[inline]
pub(super) fn turn(body: &mut Body, dt: f64) -> Matrix3<f64> {
    match body.rot {
        Rot::Point => {
            body.w = body.l * body.inv_inertia.x;
            Matrix3::identity()
        }
        Rot::Iso => {
            body.w = body.l * body.inv_inertia.x;
            body.q = quat_exp(&(body.w * dt)) * body.q;
            body.q.renormalize_fast();
            *body.q.to_rotation_matrix().matrix()
        }
        Rot::Axi { axis, inv_t, d } => {
            let a = body
                .q
                .to_rotation_matrix()
                .matrix()
                .column(axis)
                .into_owned();
            let la = body.l.dot(&a);
            let mut spin = Vec3::zeros();
            spin[axis] = d * la * dt;
            body.q = quat_exp(&(body.l * (inv_t * dt))) * body.q * quat_exp(&spin);
            body.q.renormalize_fast();
            let m = *body.q.to_rotation_matrix().matrix();
            let a = m.column(axis).into_owned();
            body.w = body.l * inv_t + a * (d * body.l.dot(&a));
            m
        }
        Rot::General => {
            let inv = body.inv_inertia;
            let omega_at = |q: &UnitQuaternion<f64>, l: &Vec3| -> Vec3 {
                let m = q.to_rotation_matrix();
                m * (m.transpose() * l).component_mul(&inv)
            };
            let w0 = omega_at(&body.q, &body.l);
            let q_pred = quat_exp(&(w0 * dt)) * body.q;
            let wm = omega_at(&body.q.nlerp(&q_pred, 0.5), &body.l);
            body.q = quat_exp(&(wm * dt)) * body.q;
            body.q.renormalize_fast();
            let m = *body.q.to_rotation_matrix().matrix();
            body.w = m * (m.transpose() * body.l).component_mul(&inv);
            m
        }
    }
}

/// The world inverse inertia of a body at rotation `m`, applied to `x`.
#[inline]
pub(super) fn inv_inertia_world(body: &Body, m: &Matrix3<f64>, x: &Vec3) -> Vec3 {
    match body.rot {
        Rot::Point | Rot::Iso => x * body.inv_inertia.x,
        Rot::Axi { axis, inv_t, d } => {
            let a = m.column(axis).into_owned();
            x * inv_t + a * (d * x.dot(&a))
        }
        Rot::General => m * (m.transpose() * x).component_mul(&body.inv_inertia),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::scene::Shape;
    use crate::dem::shape::clump_props;

    /// The sugarcane rod (five spheres along x) has two equal moments (to the grid's 1e-4)
    /// and turns by the closed form; an L of three spheres has three different ones.
    #[test]
    fn rod_is_axisymmetric_and_l_shape_is_general() {
        let Shape::Clump { spheres } = Shape::cylinder(5.5e-3, 2e-3, 5) else {
            unreachable!("a cylinder is a clump")
        };
        let mp = clump_props(&spheres, 600.0);
        assert!(
            matches!(Rot::of(&mp.inertia, false), Rot::Axi { axis: 0, .. }),
            "{:?}",
            mp.inertia
        );
        let l = [
            ([0.0, 0.0, 0.0], 1.0),
            ([2.0, 0.0, 0.0], 1.0),
            ([0.0, 3.0, 0.0], 1.0),
        ];
        assert_eq!(Rot::of(&clump_props(&l, 1.0).inertia, false), Rot::General);
        assert_eq!(Rot::of(&Vec3::repeat(2.0), true), Rot::Point);
        assert_eq!(Rot::of(&Vec3::repeat(2.0), false), Rot::Iso);
    }

    /// The series exponential against nalgebra's axis–angle quaternion (libm sin/cos):
    /// the same rotation to 2e-15 per component, from 1e-9 rad to 3 rad (halvings used).
    #[test]
    fn quaternion_exponential_matches_axis_angle() {
        for v in [
            Vec3::new(1e-9, 0.0, -2e-9),
            Vec3::new(1e-3, -2e-3, 5e-4),
            Vec3::new(0.2, 0.1, -0.05),
            Vec3::new(0.3, 0.1, -0.2),
            Vec3::new(2.0, -1.0, 0.5),
            Vec3::new(0.0, 3.0, 0.0),
        ] {
            let a = quat_exp(&v).into_inner().coords;
            let b = UnitQuaternion::from_scaled_axis(v).into_inner().coords;
            assert!((a - b).amax() < 2e-15, "{v:?}: {a:?} vs {b:?}");
        }
        assert_eq!(quat_exp(&Vec3::zeros()), UnitQuaternion::identity());
    }
}
