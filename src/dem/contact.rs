//! The contact law of one sphere pair or sphere–wall contact: Hertz–Mindlin (no-slip) with
//! viscous damping from the restitution coefficient, Coulomb static friction, rolling
//! resistance (constant torque or EPSD) and optional JKR cohesion.
//!
//! Conventions (as EDEM's manual and LIGGGHTS' `gran model hertz tangential history`):
//! * 1/E* = (1−ν₁²)/E₁ + (1−ν₂²)/E₂, 1/G* = (2−ν₁)/G₁ + (2−ν₂)/G₂, 1/R* = 1/R₁ + 1/R₂,
//!   1/m* = 1/m₁ + 1/m₂ (a wall has R = m = ∞).
//! * β = ln e / √(ln²e + π²); Sn = 2 E* √(R* δ); St = 8 G* √(R* δ).
//! * Normal: Fn = 4/3 E* √R* δ^{3/2} − 2√(5/6) β √(Sn m*) vn, not clamped at zero (the
//!   small attraction at the end of a damped impact is what makes the restitution exact).
//! * Tangential: spring on the accumulated tangential displacement ξ (kept in the tangent
//!   plane by rotation), Ft = −St ξ − 2√(5/6) β √(St m*) vt while sticking; when
//!   |St ξ| > μs Fn the spring is cut back to the Coulomb limit and damping is dropped.
//! * Rolling, constant torque (CDT / EDEM A): Tr = −μr R* Fn,el along the tangential part
//!   ωt of ω = ωᵢ − ωⱼ while the pair rolls (LIGGGHTS `rolling_model_cdt.h`, which takes
//!   the direction from the full ω), and a stiff spring-dashpot below that limit that holds
//!   a pair at rest (`constant_torque`). EPSD (LIGGGHTS epsd2 / EDEM C): incremental spring
//!   kr = 2.25 kn μr² R*², kn = 4/3 E* √(R* δ), Tr limited to μr R* Fn,el.
//! * JKR (study eqs. 3–10, Johnson–Kendall–Roberts with γ the work of adhesion): contact
//!   radius a from δ = a²/R* − √(2πγa/E*); F = 4E*a³/(3R*) − √(8πγE*a³); the tension peaks
//!   at −1.5πγR* (eq. 10) and the contact, once formed at δ = 0, persists on separation
//!   down to the critical overlap δc = δ(ac), ac³ = πγR*²/(8E*), where dδ/da = 0 (the
//!   displacement-controlled instability). Friction and rolling use the repulsive part
//!   4E*a³/(3R*). The study's printed eqs. 3–4 carry 4πγ (i.e. w = 2γ), which would make
//!   the pull-off −3πγR* and contradict its eq. 10; we keep eq. 10 and read γ as w.

use super::scene::{Interaction, Material, Rolling};

/// Per material-pair constants, precomputed once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairLaw {
    pub e_star: f64,
    pub g_star: f64,
    /// −2√(5/6) β ≥ 0: damping factor multiplying √(S m*).
    pub damp: f64,
    pub mu: f64,
    pub mu_r: f64,
    /// JKR work of adhesion, J/m² (0: no cohesion).
    pub gamma: f64,
    /// √(4 G*/E*) = √(St/Sn), to derive the tangential damping from the normal one.
    pub t_over_n: f64,
}

impl PairLaw {
    /// The JKR law of two materials at a restitution and a surface energy, frictionless:
    /// all that [`jkr_slip_damping`] reads (the estimates of W0511 and `calib plan`).
    pub fn cohesive(
        m1: &Material,
        m2: &Material,
        restitution: f64,
        surface_energy: f64,
    ) -> PairLaw {
        let it = Interaction {
            a: 0,
            b: 0,
            restitution,
            static_friction: 0.0,
            rolling_friction: 0.0,
            surface_energy,
        };
        PairLaw::new(m1, m2, &it, true)
    }

    pub fn new(m1: &Material, m2: &Material, it: &Interaction, jkr: bool) -> PairLaw {
        let e1 = m1.young();
        let e2 = m2.young();
        let e_star =
            1.0 / ((1.0 - m1.poisson * m1.poisson) / e1 + (1.0 - m2.poisson * m2.poisson) / e2);
        let g_star =
            1.0 / ((2.0 - m1.poisson) / m1.shear_modulus + (2.0 - m2.poisson) / m2.shear_modulus);
        PairLaw {
            e_star,
            g_star,
            damp: -2.0 * (5.0f64 / 6.0).sqrt() * beta(it.restitution),
            mu: it.static_friction,
            mu_r: it.rolling_friction,
            gamma: if jkr { it.surface_energy } else { 0.0 },
            t_over_n: (4.0 * g_star / e_star).sqrt(),
        }
    }

    /// JKR critical overlap δc (≤ 0) for effective radius `r`; 0 without cohesion.
    pub fn jkr_critical_overlap(&self, r: f64) -> f64 {
        if self.gamma <= 0.0 {
            return 0.0;
        }
        let g = self.gamma;
        let ac = (std::f64::consts::PI * g * r * r / (8.0 * self.e_star)).cbrt();
        ac * ac / r - (2.0 * std::f64::consts::PI * g * ac / self.e_star).sqrt()
    }
}

/// The fraction of a JKR pair's sliding velocity its tangential dashpot takes in one
/// step `dt` at rest (F = 0, contact radius a₀ = (9π γ R*² / 2E*)^⅓, whatever the load):
/// c_t dt W, c_t = damp √(2E* a₀ m*) √(St/Sn) and W the pair's sliding compliance (a
/// sphere's 3.5/M, each side), for two spheres of (radius, mass) `a` and `b`. The dashpot
/// is explicit: where this exceeds about `JKR_SLIP_DAMPING_LIMIT` the grains chatter,
/// gain energy and go unstable (docs/engine.md, "JKR and the time step"). 0 without
/// cohesion.
pub fn jkr_slip_damping(law: &PairLaw, (ra, ma): (f64, f64), (rb, mb): (f64, f64), dt: f64) -> f64 {
    if law.gamma <= 0.0 {
        return 0.0;
    }
    let (r_eff, m_eff, w) = (
        ra * rb / (ra + rb),
        ma * mb / (ma + mb),
        3.5 / ma + 3.5 / mb,
    );
    let a0 = (9.0 * std::f64::consts::PI * law.gamma * r_eff * r_eff / (2.0 * law.e_star)).cbrt();
    law.damp * (2.0 * law.e_star * a0 * m_eff).sqrt() * law.t_over_n * dt * w
}

/// Where [`jkr_slip_damping`] stops being safe: measured on a cup of cohesive grains
/// (G 1 MPa, 1.25 mm, γ 0.8 J/m², e 0.15 and 0.5): they settle at 0.23 and chatter at
/// 0.38 and above (docs/engine.md).
pub const JKR_SLIP_DAMPING_LIMIT: f64 = 0.25;

/// β = ln e / √(ln² e + π²) (≤ 0; 0 for e = 1).
pub fn beta(e: f64) -> f64 {
    if e >= 1.0 {
        return 0.0;
    }
    let l = e.ln();
    l / (l * l + std::f64::consts::PI * std::f64::consts::PI).sqrt()
}

/// JKR contact radius for overlap `delta` (may be negative down to δc): the largest root
/// of δ = a²/R − c√a, c = √(2πγ/E*), by Newton's method from above (monotone: the function
/// of s = √a is convex). Also returns nothing special: `delta` must be ≥ δc.
pub fn jkr_contact_radius(delta: f64, r: f64, gamma: f64, e_star: f64) -> f64 {
    let c = (2.0 * std::f64::consts::PI * gamma / e_star).sqrt();
    // f(s) = s⁴/R − c s − δ, s = √a. Start right of the largest root.
    let mut s = (r * delta.abs()).sqrt().sqrt() + (c * r).cbrt();
    for _ in 0..60 {
        let s3 = s * s * s;
        let f = s3 * s / r - c * s - delta;
        let fp = 4.0 * s3 / r - c;
        if fp <= 0.0 {
            break;
        }
        let ds = f / fp;
        s -= ds;
        if ds.abs() <= 1e-14 * s {
            break;
        }
    }
    s * s
}

/// JKR normal force (positive repulsive) for contact radius `a`.
#[inline]
pub fn jkr_force(a: f64, r: f64, gamma: f64, e_star: f64) -> (f64, f64) {
    let a3 = a * a * a;
    let rep = 4.0 * e_star * a3 / (3.0 * r);
    (
        rep - (8.0 * std::f64::consts::PI * gamma * e_star * a3).sqrt(),
        rep,
    )
}

/// History of one contact: tangential displacement, rolling spring torque, JKR bond.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct History {
    pub xi: [f64; 3],
    pub roll: [f64; 3],
    pub bonded: bool,
}

/// Kinematics of one contact, seen from sphere i.
#[derive(Clone, Copy, Debug)]
pub struct Kin {
    /// Unit normal from i towards j (towards the wall).
    pub n: [f64; 3],
    /// Overlap, m (negative: gap).
    pub delta: f64,
    /// Velocity of i's contact point minus j's, m/s.
    pub vrel: [f64; 3],
    /// ωᵢ − ωⱼ, rad/s.
    pub wrel: [f64; 3],
    pub r_eff: f64,
    pub m_eff: f64,
    /// Rolling compliance of the pair, cᵢ + cⱼ (a wall's is 0): each body's contacts of
    /// the last step over its smallest principal moment, 1/(kg m²).
    pub roll_c: f64,
}

#[inline(always)]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Keeps a history vector in the tangent plane by projection (as LIGGGHTS' and LAMMPS'
/// `rotate shear displacements`; the magnitude loss is second order in the rotation).
#[inline(always)]
fn to_plane(h: &mut [f64; 3], n: &[f64; 3]) {
    let hn = dot(h, n);
    h[0] -= hn * n[0];
    h[1] -= hn * n[1];
    h[2] -= hn * n[2];
}

/// Stiffness and damping of the constant-torque law's holding spring, as fractions of the
/// pair's 1/(C dt²) and 1/(C dt) (`constant_torque`).
pub const HOLD_SPRING: f64 = 0.1;
pub const HOLD_DAMPER: f64 = 0.3;

/// The constant-torque rolling law (CDT / EDEM A) with a held state: returns the torque on
/// i and updates the spring torque `m` (the contact's `History::roll`).
///
/// CDT's torque, μr R* F against the relative rolling ωt, is set-valued where ωt is zero,
/// and LIGGGHTS' explicit `cdt` resolves that by flipping the torque every step: a pair
/// whose μr R* F dt C exceeds its spin overshoots, and for a cohesive 1.25 mm parcel that
/// flip is thousands of rad/s a step (the unstable runs of the sugarcane spec,
/// docs/sugarcane.md). Here a pair below the limit is held by a spring-dashpot, as static
/// friction is by the tangential spring: m accumulates −kr ωt dt and the torque is
/// m − c ωt, cut back to μr R* F (direction kept, damping dropped, m set to the torque)
/// when it exceeds it, which in steady rolling is CDT's torque. The spring is a
/// regularisation, not a material property: kr = 0.1/(C dt²) and c = 0.3/(C dt), with
/// C = Nᵢ/Iᵢ + Nⱼ/Iⱼ the pair's rolling compliance (`Kin::roll_c`: N a body's contacts of
/// the last step, I its smallest principal moment, so that a body's contacts together
/// stay within one bound). With the law seeing ω extrapolated half a step
/// (`body_forces`), the held mode's error shrinks by 0.84 a step, and stays stable for a
/// compliance up to 2.9 times C. The rotation the spring allows at the limit,
/// μr R* F C dt² / 0.1, is far below a step's rolling, so a held pair is rigid and a
/// pair rolling faster than about 10 μr R* F C dt is CDT unchanged.
#[inline(always)]
pub fn constant_torque(
    wrel: &[f64; 3],
    n: &[f64; 3],
    limit: f64,
    roll_c: f64,
    dt: f64,
    m: &mut [f64; 3],
) -> [f64; 3] {
    let wn = dot(wrel, n);
    let wt = [
        wrel[0] - wn * n[0],
        wrel[1] - wn * n[1],
        wrel[2] - wn * n[2],
    ];
    to_plane(m, n);
    let step = 1.0 / (roll_c * dt);
    let (ks, cs) = (HOLD_SPRING * step, HOLD_DAMPER * step);
    m[0] -= ks * wt[0];
    m[1] -= ks * wt[1];
    m[2] -= ks * wt[2];
    let t = [m[0] - cs * wt[0], m[1] - cs * wt[1], m[2] - cs * wt[2]];
    let t2 = dot(&t, &t);
    if t2 > limit * limit {
        let s = limit / t2.sqrt();
        *m = [t[0] * s, t[1] * s, t[2] * s];
        *m
    } else {
        t
    }
}

/// Evaluates the contact; returns (force on i, rolling torque on i). The tangential
/// torque is the caller's (lever × tangential part of the force). A contact that is not
/// (or no longer) active returns zeros and clears `hist`.
#[inline(always)]
pub fn evaluate(
    law: &PairLaw,
    rolling: Rolling,
    k: &Kin,
    hist: &mut History,
    dt: f64,
) -> ([f64; 3], [f64; 3]) {
    let n = &k.n;
    let delta = k.delta;
    // Normal elastic part and contact radius.
    let (f_el, f_rep, a) = if law.gamma > 0.0 {
        if delta >= 0.0 {
            hist.bonded = true;
        } else if !hist.bonded || delta <= law.jkr_critical_overlap(k.r_eff) {
            *hist = History::default();
            return ([0.0; 3], [0.0; 3]);
        }
        let a = jkr_contact_radius(delta, k.r_eff, law.gamma, law.e_star);
        let (f, rep) = jkr_force(a, k.r_eff, law.gamma, law.e_star);
        (f, rep, a)
    } else {
        if delta <= 0.0 {
            *hist = History::default();
            return ([0.0; 3], [0.0; 3]);
        }
        let a = (k.r_eff * delta).sqrt();
        let f = 4.0 / 3.0 * law.e_star * a * delta;
        (f, f, a)
    };
    let vn = dot(&k.vrel, n);
    let sn = 2.0 * law.e_star * a;
    let gn = law.damp * (sn * k.m_eff).sqrt();
    let fn_tot = f_el + gn * vn;
    // Tangential.
    let vt = [
        k.vrel[0] - vn * n[0],
        k.vrel[1] - vn * n[1],
        k.vrel[2] - vn * n[2],
    ];
    to_plane(&mut hist.xi, n);
    let xi = &mut hist.xi;
    xi[0] += vt[0] * dt;
    xi[1] += vt[1] * dt;
    xi[2] += vt[2] * dt;
    let st = 8.0 * law.g_star * a;
    let mut ft = [-st * xi[0], -st * xi[1], -st * xi[2]];
    let fc = law.mu
        * if law.gamma > 0.0 {
            f_rep
        } else {
            fn_tot.max(0.0)
        };
    let fs2 = dot(&ft, &ft);
    if fs2 > fc * fc {
        let s = fc / fs2.sqrt();
        xi[0] *= s;
        xi[1] *= s;
        xi[2] *= s;
        ft = [ft[0] * s, ft[1] * s, ft[2] * s];
    } else {
        // √(St m*) = √(Sn m*) √(4G*/E*).
        let gt = gn * law.t_over_n;
        ft[0] -= gt * vt[0];
        ft[1] -= gt * vt[1];
        ft[2] -= gt * vt[2];
    }
    let f = [
        ft[0] - fn_tot * n[0],
        ft[1] - fn_tot * n[1],
        ft[2] - fn_tot * n[2],
    ];
    // Rolling.
    let tr = match rolling {
        Rolling::None => [0.0; 3],
        Rolling::ConstantTorque => {
            if law.mu_r > 0.0 {
                let limit = law.mu_r * k.r_eff * f_rep.max(0.0);
                constant_torque(&k.wrel, n, limit, k.roll_c, dt, &mut hist.roll)
            } else {
                [0.0; 3]
            }
        }
        Rolling::Epsd => {
            let wn = dot(&k.wrel, n);
            let wt = [
                k.wrel[0] - wn * n[0],
                k.wrel[1] - wn * n[1],
                k.wrel[2] - wn * n[2],
            ];
            to_plane(&mut hist.roll, n);
            let kn = 4.0 / 3.0 * law.e_star * a;
            let kr = 2.25 * kn * law.mu_r * law.mu_r * k.r_eff * k.r_eff;
            let m = &mut hist.roll;
            m[0] -= kr * wt[0] * dt;
            m[1] -= kr * wt[1] * dt;
            m[2] -= kr * wt[2] * dt;
            let lim = law.mu_r * k.r_eff * f_rep.max(0.0);
            let m2 = dot(m, m);
            if m2 > lim * lim {
                let s = lim / m2.sqrt();
                m[0] *= s;
                m[1] *= s;
                m[2] *= s;
            }
            *m
        }
    };
    (f, tr)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn beta_limits() {
        assert_eq!(beta(1.0), 0.0);
        assert!(beta(0.5) < 0.0);
    }
    #[test]
    fn jkr_root_satisfies_equation() {
        let (r, g, e) = (1e-3, 0.5, 1e7);
        for &d in &[1e-5, 1e-7, 0.0, -1e-8] {
            let a = jkr_contact_radius(d, r, g, e);
            let back = a * a / r - (2.0 * std::f64::consts::PI * g * a / e).sqrt();
            assert!((back - d).abs() < 1e-15 + 1e-9 * d.abs(), "{d} {back}");
        }
    }
}
