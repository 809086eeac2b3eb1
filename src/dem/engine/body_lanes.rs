//! The body pass with runs of four like bodies integrated in lanes: each body's force and
//! torque are summed as in the scalar pass (`kernels::body_forces`), then four
//! axisymmetric bodies of the same axis and sphere count (rods) are advanced together —
//! leapfrog, the closed-form turn (`kernels::turn`, `Rot::Axi`) and their spheres'
//! placement — in `[f64; 4]` lanes, compiled with AVX where the CPU has it, else at the
//! x86-64 baseline (SSE2), like the pair lanes (`lanes.rs`).
//!
//! Same bits as the scalar pass on any x86-64: every lane does the scalar code's IEEE
//! operations in its order — nalgebra's included, written out here: a 3-vector dot
//! `(a₀b₀ + a₁b₁) + a₂b₂`, `norm_squared` `0 + dot`, a 4-vector's `0 + ((q₀² + q₂²) +
//! (q₁² + q₃²))`, `Matrix3 × Vector3` row by row `(m₀x₀ + m₁x₁) + m₂x₂` (its gemm's
//! multiplications by 1 are exact), `sum` `((0 + x₀) + x₁) + x₂`, the quaternion product
//! and `to_rotation_matrix` term by term — with no multiply–add fused, and the spin's zero
//! components computed as zeros, not left out. The quaternion exponential's halving loop
//! is the one branch: a run where any body turns by more than a quarter radian over the
//! step goes through the scalar code, before anything is written. Other bodies (spheres,
//! general clumps, a run broken by one) go through the scalar code one at a time.
//! `tests/dem_threads.rs` holds the scalar kernel's bits against these.

use super::kernels::{
    body_forces, body_one, gather, leap, note, place, roll_c, sphere_walls, wall_mass, BodyChunk,
    BodyCtx, BodyReport, ChunkSpheres, Rot,
};
use super::lanes::{cross, dot, Kernel, F4, V3, W};
use super::Body;
use crate::dem::geometry::{Vec3, WallContact};
use nalgebra::{Quaternion, UnitQuaternion, Vector4};

pub(super) fn body_kernel_lanes(kernel: Kernel, ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    match kernel {
        // SAFETY: `Kernel::Avx` is only chosen where the CPU reports AVX (`Kernel::best`,
        // `Simulation::set_kernel`).
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        Kernel::Avx => unsafe { bodies_avx(ctx, c) },
        _ => bodies(ctx, c),
    }
}

/// `bodies` compiled with AVX.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[allow(unsafe_code)]
unsafe fn bodies_avx(ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    bodies(ctx, c)
}

/// The axis of a run of four axisymmetric bodies with the same axis and sphere count.
/// (Runs of one-sphere bodies stay scalar: their update is a few operations, and in
/// lanes it cost more in gathers than it saved, 1.39 s of CPU against 1.35 s for the
/// 2 000-sphere pour.)
#[inline(always)]
fn run_axis(q: &[Body; W]) -> Option<usize> {
    let Rot::Axi { axis, .. } = q[0].rot else {
        return None;
    };
    let like = |b: &Body| matches!(b.rot, Rot::Axi { axis: a, .. } if a == axis);
    q.iter()
        .all(|b| like(b) && b.count == q[0].count)
        .then_some(axis)
}

#[inline(always)]
fn bodies(ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    let mut rep = BodyReport::default();
    let mut wc: Vec<WallContact> = Vec::new();
    let (bodies, mut cs, b0) = c.split();
    let n = bodies.len();
    let mut k = 0;
    while k < n {
        let bidx = b0 + k;
        if matches!(bodies[k].rot, Rot::Point) {
            // The run's end is found by `points` as it goes: a scan ahead for it read
            // every body twice, which cost 12 % of a 10 000-sphere pour once the bodies
            // no longer fit the cache.
            k += points(ctx, &mut cs, &mut bodies[k..], bidx, &mut wc, &mut rep);
            continue;
        }
        if let Some(quad) = bodies[k..].first_chunk_mut::<W>() {
            if let Some(axis) = run_axis(quad) {
                let mut ft = [(Vec3::zeros(), Vec3::zeros()); W];
                for (l, body) in quad.iter_mut().enumerate() {
                    ft[l] = body_forces(ctx, &mut cs, body, &mut wc);
                }
                let done = match axis {
                    0 => axi_quad::<0>(ctx, &mut cs, quad, &ft, bidx, &mut rep),
                    1 => axi_quad::<1>(ctx, &mut cs, quad, &ft, bidx, &mut rep),
                    _ => axi_quad::<2>(ctx, &mut cs, quad, &ft, bidx, &mut rep),
                };
                if !done {
                    for (l, body) in quad.iter_mut().enumerate() {
                        body_one(ctx, &mut cs, body, bidx + l, ft[l], &mut rep);
                    }
                }
                k += W;
                continue;
            }
        }
        let body = &mut bodies[k];
        let ft = body_forces(ctx, &mut cs, body, &mut wc);
        body_one(ctx, &mut cs, body, bidx, ft, &mut rep);
        k += 1;
    }
    rep
}

/// The run of one-sphere bodies (`Rot::Point`) that starts `bodies`, up to the first other
/// body: `body_forces` and `body_one` for such a body, the same operations in the same
/// order, in a small loop of its own (out of line: in the large body function its values
/// lived on the stack), the walls out of line too. Returns the run's length.
#[inline(never)]
fn points(
    ctx: &BodyCtx,
    cs: &mut ChunkSpheres,
    bodies: &mut [Body],
    b0: usize,
    wc: &mut Vec<WallContact>,
    rep: &mut BodyReport,
) -> usize {
    let dt = ctx.p.dt;
    let mut moved = 0;
    let mut run = bodies.len();
    for (kb, body) in bodies.iter_mut().enumerate() {
        if !matches!(body.rot, Rot::Point) {
            run = kb;
            break;
        }
        // body_forces
        let mut f = ctx.p.gravity * body.mass;
        let mut t = Vec3::zeros();
        let s = body.first as usize;
        let ls = s - cs.s0;
        let (mut fs, mut ts, n) = gather(ctx, s, &mut cs.acc[ls]);
        let mask = ctx.wall_mask[s];
        if mask != 0 && !ctx.walls.is_empty() {
            let m_eff = wall_mass(body);
            let pvw = (&cs.pos_r[ls], &cs.vel[ls], &cs.omega[ls]);
            let mc = (m_eff, cs.roll_c[ls]);
            sphere_walls(ctx, body, s, pvw, mask, mc, wc, &mut fs, &mut ts);
        }
        cs.roll_c[ls] = roll_c(body, n);
        f += Vec3::from(fs);
        t += Vec3::from(ts);
        // body_one, one sphere at the centre
        let (sp2, ok, vp) = leap(body, f, t, dt);
        body.w = body.l * body.inv_inertia.x;
        let wp = (body.l + t * (0.5 * dt)) * body.inv_inertia.x;
        moved |= place(ctx, cs, s, body.x.into(), vp.into(), wp.into());
        note(rep, b0 + kb, ok, sp2);
    }
    rep.moved |= moved;
    run
}

#[inline(always)]
fn lanes(q: &[Body; W], f: impl Fn(&Body) -> f64) -> F4 {
    F4(std::array::from_fn(|l| f(&q[l])))
}

#[inline(always)]
fn lanes3(q: &[Body; W], f: impl Fn(&Body) -> Vec3) -> V3 {
    let v: [Vec3; W] = std::array::from_fn(|l| f(&q[l]));
    std::array::from_fn(|d| F4(std::array::from_fn(|l| v[l][d])))
}

/// `[a₀ + b₀ s, a₁ + b₁ s, a₂ + b₂ s]` (nalgebra's `a + b * s`, `a += b * s`).
#[inline(always)]
fn add_scaled(a: &V3, b: &V3, s: F4) -> V3 {
    [a[0] + b[0] * s, a[1] + b[1] * s, a[2] + b[2] * s]
}

/// `UnitQuaternion::to_rotation_matrix` of coordinates `[i, j, k, w]`, by rows.
#[inline(always)]
fn rotation(q: &[F4; 4]) -> [V3; 3] {
    let [i, j, k, w] = *q;
    let two = F4::splat(2.0);
    let ww = w * w;
    let ii = i * i;
    let jj = j * j;
    let kk = k * k;
    let ij = i * j * two;
    let wk = w * k * two;
    let wj = w * j * two;
    let ik = i * k * two;
    let jk = j * k * two;
    let wi = w * i * two;
    [
        [ww + ii - jj - kk, ij - wk, wj + ik],
        [wk + ij, ww - ii + jj - kk, jk - wi],
        [ik - wj, wi + jk, ww - ii - jj + kk],
    ]
}

/// Column `u` of a matrix given by rows.
#[inline(always)]
fn column<const U: usize>(m: &[V3; 3]) -> V3 {
    [m[0][U], m[1][U], m[2][U]]
}

/// nalgebra's quaternion product of coordinates `[i, j, k, w]`.
#[inline(always)]
fn qmul(a: &[F4; 4], b: &[F4; 4]) -> [F4; 4] {
    [
        a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
        a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
        a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
        a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
    ]
}

/// `kernels::quat_exp` of `v` where no lane needs a halving (|v|/2 ≤ 1/8), as
/// coordinates `[i, j, k, w]`; `None` where some lane does.
#[inline(always)]
fn exp_small(v: &V3) -> Option<[F4; 4]> {
    let half = F4::splat(0.5);
    let h = [v[0] * half, v[1] * half, v[2] * half];
    let h2 = F4::splat(0.0) + dot(&h, &h);
    if h2.gt(F4::splat(1.0 / 64.0)).iter().any(|&b| b) {
        return None;
    }
    let one = F4::splat(1.0);
    let k = F4::splat;
    let c = one - h2 / k(2.0) * (one - h2 / k(12.0) * (one - h2 / k(30.0) * (one - h2 / k(56.0))));
    let s = one - h2 / k(6.0) * (one - h2 / k(20.0) * (one - h2 / k(42.0) * (one - h2 / k(72.0))));
    Some([s * h[0], s * h[1], s * h[2], c])
}

/// The leapfrog of four bodies under `ft`, their forces and torques: new v, x, L, the
/// velocity at the force time, the torque lanes, |v|² and the sum whose finiteness is
/// checked — the scalar `body_one`'s operations.
#[inline(always)]
fn leapfrog(ctx: &BodyCtx, quad: &[Body; W], ft: &[(Vec3, Vec3); W]) -> [V3; 6] {
    let dt = F4::splat(ctx.p.dt);
    let f: V3 = std::array::from_fn(|c| F4(std::array::from_fn(|l| ft[l].0[c])));
    let t: V3 = std::array::from_fn(|c| F4(std::array::from_fn(|l| ft[l].1[c])));
    let v = add_scaled(&lanes3(quad, |b| b.v), &f, lanes(quad, |b| b.dt_m));
    let x = add_scaled(&lanes3(quad, |b| b.x), &v, dt);
    let l = add_scaled(&lanes3(quad, |b| b.l), &t, dt);
    let vp = add_scaled(&v, &f, lanes(quad, |b| b.half_dt_m));
    let zero = F4::splat(0.0);
    let sp2 = zero + dot(&v, &v);
    let sum = |u: &V3| ((zero + u[0]) + u[1]) + u[2];
    let total = sum(&x) + sum(&v) + sum(&l);
    [v, x, l, vp, t, [sp2, total, zero]]
}

/// Writes the bodies' new v, x, L and ω.
#[inline(always)]
fn store(quad: &mut [Body; W], v: &V3, x: &V3, l: &V3, w: &V3) {
    let at = |u: &V3, ln: usize| Vec3::new(u[0].0[ln], u[1].0[ln], u[2].0[ln]);
    for (ln, b) in quad.iter_mut().enumerate() {
        b.v = at(v, ln);
        b.x = at(x, ln);
        b.l = at(l, ln);
        b.w = at(w, ln);
    }
}

/// Writes sphere lanes `s`: centres `x`, velocities `v`, spins `w`; notes in `rep`
/// whether any moved more than half its skin since the rebuild (the scalar `place`).
#[inline(always)]
fn place4(
    ctx: &BodyCtx,
    cs: &mut super::kernels::ChunkSpheres,
    s: &[usize; W],
    (x, v, w): (&V3, &V3, &V3),
    rep: &mut BodyReport,
) {
    let xb: V3 = std::array::from_fn(|c| F4(std::array::from_fn(|ln| ctx.at_build[s[ln]][c])));
    let e = [x[0] - xb[0], x[1] - xb[1], x[2] - xb[2]];
    let d2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
    let hs = F4::splat(0.5) * F4(std::array::from_fn(|ln| ctx.skin[s[ln]]));
    let moved = d2.gt(hs * hs);
    let xn: V3 = std::array::from_fn(|c| F4(std::array::from_fn(|ln| ctx.at_near[s[ln]][c])));
    let e = [x[0] - xn[0], x[1] - xn[1], x[2] - xn[2]];
    let dn2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
    let moved_near = dn2.gt(F4::splat(ctx.near_half2));
    for ln in 0..W {
        let ls = s[ln] - cs.s0;
        let radius = cs.pos_r[ls][3];
        cs.pos_r[ls] = [x[0].0[ln], x[1].0[ln], x[2].0[ln], radius];
        cs.vel[ls] = [v[0].0[ln], v[1].0[ln], v[2].0[ln]];
        cs.omega[ls] = [w[0].0[ln], w[1].0[ln], w[2].0[ln]];
        rep.moved |= u8::from(moved[ln]) | u8::from(moved_near[ln]) << 1;
    }
}

/// Four axisymmetric bodies of axis `U` under their forces and torques `ft`: the scalar
/// `body_one` (leapfrog, `turn`'s `Rot::Axi` branch, `inv_inertia_world`, the spheres'
/// placement) in lanes. Returns false, having written nothing, where a body turns too
/// far for `exp_small` (the caller then runs the scalar code).
#[inline(always)]
fn axi_quad<const U: usize>(
    ctx: &BodyCtx,
    cs: &mut super::kernels::ChunkSpheres,
    quad: &mut [Body; W],
    ft: &[(Vec3, Vec3); W],
    bidx: usize,
    rep: &mut BodyReport,
) -> bool {
    let dt = F4::splat(ctx.p.dt);
    let axi = |b: &Body, which: bool| match b.rot {
        Rot::Axi { inv_t, d, .. } => {
            if which {
                inv_t
            } else {
                d
            }
        }
        _ => f64::NAN,
    };
    let inv_t = lanes(quad, |b| axi(b, true));
    let d = lanes(quad, |b| axi(b, false));
    let [v, x, l, vp, t, [sp2, total, _]] = leapfrog(ctx, quad, ft);
    // turn: the axis before, the spin about it, the turn about L.
    let q0: [F4; 4] = std::array::from_fn(|c| lanes(quad, |b| b.q.coords[c]));
    let a0 = column::<U>(&rotation(&q0));
    let zero = F4::splat(0.0);
    let mut spin = [zero; 3];
    spin[U] = d * dot(&l, &a0) * dt;
    let it_dt = inv_t * dt;
    let Some(e1) = exp_small(&[l[0] * it_dt, l[1] * it_dt, l[2] * it_dt]) else {
        return false;
    };
    let Some(e2) = exp_small(&spin) else {
        return false;
    };
    let q = qmul(&qmul(&e1, &q0), &e2);
    // renormalize_fast: q (3 − |q|²) / 2.
    let sq = zero + ((q[0] * q[0] + q[2] * q[2]) + (q[1] * q[1] + q[3] * q[3]));
    let scale = F4::splat(0.5) * (F4::splat(3.0) - sq);
    let q = q.map(|c| c * scale);
    let m = rotation(&q);
    let a = column::<U>(&m);
    let dl = d * dot(&l, &a);
    let w = [
        l[0] * inv_t + a[0] * dl,
        l[1] * inv_t + a[1] * dl,
        l[2] * inv_t + a[2] * dl,
    ];
    // The spin at the force time: ω + I⁻¹ (T dt/2).
    let th = F4::splat(0.5 * ctx.p.dt);
    let tt = [t[0] * th, t[1] * th, t[2] * th];
    let dt2 = d * dot(&tt, &a);
    let wp = [
        w[0] + (tt[0] * inv_t + a[0] * dt2),
        w[1] + (tt[1] * inv_t + a[1] * dt2),
        w[2] + (tt[2] * inv_t + a[2] * dt2),
    ];
    store(quad, &v, &x, &l, &w);
    for (ln, b) in quad.iter_mut().enumerate() {
        b.q = UnitQuaternion::new_unchecked(Quaternion::from(Vector4::new(
            q[0].0[ln], q[1].0[ln], q[2].0[ln], q[3].0[ln],
        )));
    }
    // The spheres, the p-th of each body together: r = M o, x + r, v + ω × r, ω.
    for p in 0..quad[0].count as usize {
        let s: [usize; W] = std::array::from_fn(|ln| quad[ln].first as usize + p);
        let o: V3 = std::array::from_fn(|c| F4(std::array::from_fn(|ln| ctx.offset[s[ln]][c])));
        let r: V3 = std::array::from_fn(|i| m[i][0] * o[0] + m[i][1] * o[1] + m[i][2] * o[2]);
        let xs = [x[0] + r[0], x[1] + r[1], x[2] + r[2]];
        let wr = cross(&wp, &r);
        let vs = [vp[0] + wr[0], vp[1] + wr[1], vp[2] + wr[2]];
        place4(ctx, cs, &s, (&xs, &vs, &wp), rep);
    }
    for ln in 0..W {
        note(rep, bidx + ln, total.0[ln].is_finite(), sp2.0[ln]);
    }
    true
}
