//! Contact-law and rigid-body checks against analytic solutions. Each test states its
//! reference and tolerance.

use calib::dem::contact::{evaluate, History, Kin, PairLaw};
use calib::dem::geometry::{Motion, Plane, Vec3};
use calib::dem::{
    ContactModel, Interaction, Material, PlacedParticle, Rolling, RunControl, RunOptions, Scene,
    Shape, SimError, Simulation, Template, Timestep, WallSpec,
};
use nalgebra::UnitQuaternion;
use std::f64::consts::PI;
use std::sync::Arc;

const R: f64 = 1e-3;
const RHO: f64 = 2500.0;
const G_MOD: f64 = 1e6;
const NU: f64 = 0.3;
/// Time step for the restitution test: 10 % of Rayleigh (≥ 20 steps per contact); the
/// contact's discrete start and end cost up to ~2.5 % at 20 %.
const FRAC: f64 = 0.1;

fn interaction(e: f64, mu: f64, mu_r: f64, gamma: f64) -> Interaction {
    Interaction {
        a: 0,
        b: 0,
        restitution: e,
        static_friction: mu,
        rolling_friction: mu_r,
        surface_energy: gamma,
    }
}

fn material() -> Material {
    Material {
        name: "m".into(),
        density: RHO,
        poisson: NU,
        shear_modulus: G_MOD,
    }
}

fn plane(motion: Option<Motion>) -> WallSpec {
    WallSpec {
        motion,
        ..WallSpec::fixed("floor", Arc::new(Plane), 0)
    }
}

/// One material, one interaction, the given shape as template 0, placed particles.
fn scene(
    it: Interaction,
    contact: ContactModel,
    shape: Shape,
    walls: Vec<WallSpec>,
    gravity: [f64; 3],
) -> Scene {
    Scene {
        gravity,
        materials: vec![material()],
        interactions: vec![it],
        contact,
        templates: vec![Template {
            name: "p".into(),
            material: 0,
            shape,
        }],
        walls,
        factories: vec![],
        particles: vec![],
        run: RunControl {
            timestep: Timestep::RayleighFraction(0.1),
            ..RunControl::default()
        },
    }
}

fn place(position: [f64; 3], velocity: [f64; 3], angular_velocity: [f64; 3]) -> PlacedParticle {
    PlacedParticle {
        template: 0,
        position,
        orientation: UnitQuaternion::identity(),
        velocity,
        angular_velocity,
    }
}

fn law(e: f64, mu: f64, mu_r: f64, gamma: f64) -> PairLaw {
    PairLaw::new(
        &material(),
        &material(),
        &interaction(e, mu, mu_r, gamma),
        gamma > 0.0,
    )
}

fn e_star() -> f64 {
    let e = material().young();
    1.0 / (2.0 * (1.0 - NU * NU) / e)
}

fn kin(delta: f64, vn: f64) -> Kin {
    Kin {
        n: [0.0, 0.0, 1.0],
        delta,
        vrel: [0.0, 0.0, vn],
        wrel: [0.0; 3],
        r_eff: R / 2.0,
        m_eff: 1e-6,
        roll_c: 1e12,
    }
}

/// Hertz: Fn = 4/3 E* √R* δ^{3/2} (static, no damping for zero velocity), to 1e-12.
#[test]
fn hertz_force_vs_overlap() {
    let l = law(0.5, 0.5, 0.0, 0.0);
    for &d in &[1e-7, 1e-6, 1e-5, 5e-5] {
        let mut h = History::default();
        let (f, _) = evaluate(&l, Rolling::None, &kin(d, 0.0), &mut h, 1e-6);
        let want = 4.0 / 3.0 * e_star() * (R / 2.0f64).sqrt() * d.powf(1.5);
        assert!(
            ((-f[2]) / want - 1.0).abs() < 1e-12,
            "δ = {d}: {} vs {want}",
            -f[2]
        );
    }
}

/// Restitution, sphere–plane and sphere–sphere (no gravity): the rebound/incoming normal
/// speed ratio equals e within 2 % for e = 0.2, 0.5, 0.9 at 0.05, 0.5 and 3 m/s.
#[test]
fn restitution_recovered() {
    for &e in &[0.2, 0.5, 0.9] {
        for &v in &[0.05, 0.5, 3.0] {
            // Sphere–plane.
            let mut s = scene(
                interaction(e, 0.5, 0.0, 0.0),
                ContactModel::default(),
                Shape::Sphere { radius: R },
                vec![plane(None)],
                [0.0; 3],
            );
            s.run.timestep = Timestep::RayleighFraction(FRAC);
            s.particles = vec![place([0.0, 0.0, R * 1.001], [0.0, 0.0, -v], [0.0; 3])];
            let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
            run_until_apart(&mut sim, |b| {
                b[0].position.z > R * 1.01 && b[0].velocity.z > 0.0
            });
            let got = sim.bodies()[0].velocity.z / v;
            assert!((got / e - 1.0).abs() < 0.02, "plane e={e} v={v}: {got}");
            // Sphere–sphere, head on.
            let mut s = scene(
                interaction(e, 0.5, 0.0, 0.0),
                ContactModel::default(),
                Shape::Sphere { radius: R },
                vec![],
                [0.0; 3],
            );
            s.run.timestep = Timestep::RayleighFraction(FRAC);
            s.particles = vec![
                place([-R * 1.001, 0.0, 0.0], [0.5 * v, 0.0, 0.0], [0.0; 3]),
                place([R * 1.001, 0.0, 0.0], [-0.5 * v, 0.0, 0.0], [0.0; 3]),
            ];
            let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
            run_until_apart(&mut sim, |b| b[1].position.x - b[0].position.x > 2.02 * R);
            let b = sim.bodies();
            let got = (b[1].velocity.x - b[0].velocity.x) / v;
            assert!((got / e - 1.0).abs() < 0.02, "pair e={e} v={v}: {got}");
        }
    }
}

fn run_until_apart(sim: &mut Simulation, done: impl Fn(&[calib::dem::BodyState]) -> bool) {
    for _ in 0..100_000 {
        sim.run_steps(20).unwrap();
        if done(&sim.bodies()) {
            return;
        }
    }
    panic!("contact never ended");
}

/// e = 1: an oblique frictionless collision keeps the kinetic energy to 1e-4 (relative)
/// and the linear momentum to 1e-12.
#[test]
fn energy_conserved_for_elastic_contact() {
    let mut s = scene(
        interaction(1.0, 0.0, 0.0, 0.0),
        ContactModel::default(),
        Shape::Sphere { radius: R },
        vec![],
        [0.0; 3],
    );
    s.particles = vec![
        place([-1.2 * R, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0; 3]),
        place([1.2 * R, 0.7 * R, 0.0], [-0.2, 0.0, 0.0], [0.0; 3]),
    ];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    let k0 = sim.kinetic_energy();
    let p0: Vec3 = sim.bodies().iter().map(|b| b.velocity * b.mass).sum();
    run_until_apart(&mut sim, |b| {
        (b[1].position - b[0].position).norm() > 2.2 * R && b[0].velocity.y.abs() > 0.0
    });
    let k1 = sim.kinetic_energy();
    let p1: Vec3 = sim.bodies().iter().map(|b| b.velocity * b.mass).sum();
    assert!((k1 / k0 - 1.0).abs() < 1e-4, "{k1} vs {k0}");
    assert!((p1 - p0).norm() < 1e-12 * p0.norm().max(1e-9));
    assert!(
        sim.bodies()[0].velocity.y.abs() > 1e-3,
        "the collision was oblique"
    );
}

/// JKR: the minimum of the force–overlap curve is the pull-off force −1.5πγR* (eq. 10)
/// within 1 %; the bond persists in tension after separation (δ < 0) down to δc and
/// breaks below it; an unbonded pair feels nothing at δ < 0.
#[test]
fn jkr_pull_off_and_persistence() {
    let gamma = 0.3;
    let l = law(0.5, 0.5, 0.0, gamma);
    let rs = R / 2.0;
    let dc = l.jkr_critical_overlap(rs);
    assert!(dc < 0.0);
    let mut h = History::default();
    let mut fmin = f64::INFINITY;
    let steps = 20000;
    let d0 = 2e-6;
    for k in 0..=steps {
        let d = d0 + (dc * 0.999999 - d0) * k as f64 / steps as f64;
        let (f, _) = evaluate(&l, Rolling::None, &kin(d, 0.0), &mut h, 1e-9);
        fmin = fmin.min(-f[2]);
        assert!(h.bonded, "bond lost at δ = {d} > δc = {dc}");
    }
    let want = -1.5 * PI * gamma * rs;
    assert!((fmin / want - 1.0).abs() < 0.01, "{fmin} vs {want}");
    // Just inside the critical gap: still attractive; beyond: broken.
    let (f, _) = evaluate(&l, Rolling::None, &kin(0.5 * dc, 0.0), &mut h, 1e-9);
    assert!(-f[2] < 0.0);
    let (f, _) = evaluate(&l, Rolling::None, &kin(1.01 * dc, 0.0), &mut h, 1e-9);
    assert_eq!(f, [0.0; 3]);
    assert!(!h.bonded);
    let (f, _) = evaluate(&l, Rolling::None, &kin(0.5 * dc, 0.0), &mut h, 1e-9);
    assert_eq!(f, [0.0; 3], "no attraction before first touch");
    // γ → 0 recovers Hertz.
    let l0 = law(0.5, 0.5, 0.0, 1e-12);
    let mut h = History::default();
    let (f, _) = evaluate(&l0, Rolling::None, &kin(1e-5, 0.0), &mut h, 1e-9);
    let hertz = 4.0 / 3.0 * e_star() * rs.sqrt() * 1e-5f64.powf(1.5);
    assert!((-f[2] / hertz - 1.0).abs() < 1e-3);
}

/// A sphere resting on a plate sinks to the Hertz equilibrium overlap
/// δ = (3mg / (4E*√R))^{2/3} (plate of the same material) within 1 %.
#[test]
fn resting_overlap_is_hertz_equilibrium() {
    let mut s = scene(
        interaction(0.3, 0.5, 0.0, 0.0),
        ContactModel::default(),
        Shape::Sphere { radius: R },
        vec![plane(None)],
        [0.0, 0.0, -9.81],
    );
    s.particles = vec![place([0.0, 0.0, R], [0.0; 3], [0.0; 3])];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    sim.run_steps(20000).unwrap();
    let m = sim.bodies()[0].mass;
    let e_w = 1.0 / (2.0 * (1.0 - NU * NU) / material().young());
    let want = (3.0 * m * 9.81 / (4.0 * e_w * R.sqrt())).powf(2.0 / 3.0);
    let got = R - sim.bodies()[0].position.z;
    assert!((got / want - 1.0).abs() < 0.01, "{got} vs {want}");
}

/// Constant-torque rolling friction: a sphere rolling on a plate decelerates at
/// a = (5/7) μr g (torque μr R Fn about the centre, no slip), within 3 %.
#[test]
fn rolling_sphere_decelerates_as_predicted() {
    let mu_r = 0.05;
    let cm = ContactModel {
        rolling: Rolling::ConstantTorque,
        jkr: false,
    };
    let mut s = scene(
        interaction(0.3, 0.5, mu_r, 0.0),
        cm,
        Shape::Sphere { radius: R },
        vec![plane(None)],
        [0.0, 0.0, -9.81],
    );
    let v0 = 0.2;
    // Rolling in +x: ω = v/R about −y... ω × (−R ẑ) = v x̂ requires ω = (0, v/R, 0).
    s.particles = vec![place(
        [0.0, 0.0, R * (1.0 - 1e-4)],
        [v0, 0.0, 0.0],
        [0.0, v0 / R, 0.0],
    )];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    let dt = sim.time_step();
    let n1 = (0.05 / dt) as u64;
    sim.run_steps(n1).unwrap();
    let (t1, v1) = (sim.time(), sim.bodies()[0].velocity.x);
    sim.run_steps(n1 * 2).unwrap();
    let (t2, v2) = (sim.time(), sim.bodies()[0].velocity.x);
    let a = (v1 - v2) / (t2 - t1);
    let want = 5.0 / 7.0 * mu_r * 9.81;
    assert!((a / want - 1.0).abs() < 0.03, "{a} vs {want}");
}

/// A sphere resting on a plane under gravity tilted by `th` (an incline), with rolling
/// friction `mu_r` of the model `rolling`.
fn sphere_on_incline(rolling: Rolling, mu_r: f64, th: f64) -> Simulation {
    let cm = ContactModel {
        rolling,
        jkr: false,
    };
    let g = [9.81 * th.sin(), 0.0, -9.81 * th.cos()];
    let mut s = scene(
        interaction(0.3, 0.9, mu_r, 0.0),
        cm,
        Shape::Sphere { radius: R },
        vec![plane(None)],
        g,
    );
    s.particles = vec![place([0.0, 0.0, R * (1.0 - 1e-4)], [0.0; 3], [0.0; 3])];
    Simulation::new(&s, &RunOptions::default()).unwrap()
}

/// EPSD rolling resistance holds a sphere on a slope while tan θ < μr (the spring torque
/// limit μr R Fn balances m g sin θ R), and lets it roll when tan θ > μr. Tilted gravity.
#[test]
fn epsd_holds_below_and_rolls_above_limit() {
    let mu_r = 0.2;
    for (tan, holds) in [(0.8 * mu_r, true), (1.25 * mu_r, false)] {
        let th = f64::atan(tan);
        let mut sim = sphere_on_incline(Rolling::Epsd, mu_r, th);
        let n = (0.05 / sim.time_step()) as u64;
        sim.run_steps(n).unwrap();
        let x1 = sim.bodies()[0].position.x;
        sim.run_steps(2 * n).unwrap();
        let moved = sim.bodies()[0].position.x - x1;
        if holds {
            assert!(moved.abs() < 1e-6, "tan θ = {tan}: crept {moved} m");
        } else {
            assert!(moved > 1e-4, "tan θ = {tan}: only {moved} m");
        }
    }
}

/// Three spheres in a flat triangle (cannot roll) on a plate: static below tan θ = μs and
/// sliding above it, tested at θc ± 1° (tilted gravity); above, the sliding acceleration is
/// g (sin θ − μ cos θ) within 5 %.
#[test]
fn clump_starts_to_slide_at_friction_angle() {
    let mu = 0.5;
    let thc = f64::atan(mu);
    let tri = Shape::Clump {
        spheres: (0..3)
            .map(|k| {
                let a = 2.0 * PI * k as f64 / 3.0;
                ([1.5 * R * a.cos(), 1.5 * R * a.sin(), 0.0], R)
            })
            .collect(),
    };
    for (dth, slides) in [(-1.0f64, false), (1.0, true)] {
        let th = thc + dth.to_radians();
        let g = [9.81 * th.sin(), 0.0, -9.81 * th.cos()];
        let mut s = scene(
            interaction(0.3, mu, 0.0, 0.0),
            ContactModel::default(),
            tri.clone(),
            vec![plane(None)],
            g,
        );
        s.particles = vec![place([0.0, 0.0, R * (1.0 - 1e-5)], [0.0; 3], [0.0; 3])];
        let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
        let n = (0.05 / sim.time_step()) as u64;
        sim.run_steps(n).unwrap();
        let (t1, x1, v1) = (
            sim.time(),
            sim.bodies()[0].position.x,
            sim.bodies()[0].velocity.x,
        );
        sim.run_steps(2 * n).unwrap();
        let (t2, x2, v2) = (
            sim.time(),
            sim.bodies()[0].position.x,
            sim.bodies()[0].velocity.x,
        );
        if slides {
            let a = (v2 - v1) / (t2 - t1);
            let want = 9.81 * (th.sin() - mu * th.cos());
            assert!((a / want - 1.0).abs() < 0.05, "a = {a} vs {want}");
        } else {
            assert!((x2 - x1).abs() < 1e-7, "crept {} m at θc − 1°", x2 - x1);
        }
    }
}

/// A clump on a conveyor (plate translating in its own plane at 0.1 m/s) is dragged up to
/// the belt speed by friction: wall velocity at the contact point is used. Within 1 %.
#[test]
fn moving_wall_drags_particle() {
    let tri = Shape::Clump {
        spheres: vec![
            ([0.0, 0.0, 0.0], R),
            ([2.2 * R, 0.0, 0.0], R),
            ([1.1 * R, 2.0 * R, 0.0], R),
        ],
    };
    let belt = Motion {
        velocity: Vec3::new(0.1, 0.0, 0.0),
        angular_velocity: Vec3::zeros(),
        pivot: Vec3::zeros(),
        start: 0.0,
        end: 10.0,
    };
    let mut s = scene(
        interaction(0.3, 0.5, 0.0, 0.0),
        ContactModel::default(),
        tri,
        vec![plane(Some(belt))],
        [0.0, 0.0, -9.81],
    );
    s.particles = vec![place([0.0, 0.0, R], [0.0; 3], [0.0; 3])];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    sim.run_steps((0.2 / sim.time_step()) as u64).unwrap();
    let v = sim.bodies()[0].velocity.x;
    assert!((v / 0.1 - 1.0).abs() < 0.01, "{v}");
}

/// Torque-free asymmetric clump (three distinct principal moments) spinning about a
/// non-principal axis: angular momentum conserved to 1e-12 and kinetic energy to 1e-4
/// (relative) over 20 000 steps, while ω itself precesses.
#[test]
fn torque_free_asymmetric_body_conserves_l_and_energy() {
    let shape = Shape::Clump {
        spheres: vec![
            ([3.0 * R, 0.0, 0.0], R),
            ([-3.0 * R, 0.0, 0.0], R),
            ([0.0, 1.8 * R, 0.0], 0.7 * R),
            ([0.0, -1.8 * R, 0.0], 0.7 * R),
            ([0.0, 0.0, 1.2 * R], 0.4 * R),
        ],
    };
    let mut sim = spinning(shape, [3.0, 20.0, 7.0]);
    let b0 = sim.bodies()[0];
    let i = b0.inertia;
    assert!(
        (i.x - i.y).abs() > 0.05 * i.max()
            && (i.y - i.z).abs() > 0.05 * i.max()
            && (i.x - i.z).abs() > 0.05 * i.max()
    );
    let (b1, k0, k1) = spin_20000_steps(&mut sim, &b0);
    assert!((k1 / k0 - 1.0).abs() < 1e-4, "{k1} vs {k0}");
    assert!(
        (b1.angular_velocity - b0.angular_velocity).norm() > 0.1 * b0.angular_velocity.norm(),
        "ω should precess"
    );
}

/// A bad scene is an error, not a panic; a blow-up stops with the step and the bodies.
#[test]
fn errors_are_reported() {
    let mut s = scene(
        interaction(0.5, 0.5, 0.0, 0.0),
        ContactModel::default(),
        Shape::Sphere { radius: R },
        vec![],
        [0.0; 3],
    );
    s.interactions.clear();
    assert!(matches!(
        Simulation::new(&s, &RunOptions::default()),
        Err(SimError::InvalidScene(_))
    ));
    let mut s = scene(
        interaction(0.5, 0.5, 0.0, 0.0),
        ContactModel::default(),
        Shape::Sphere { radius: -1.0 },
        vec![],
        [0.0; 3],
    );
    assert!(Simulation::new(&s, &RunOptions::default()).is_err());
    s.templates[0].shape = Shape::Sphere { radius: R };
    // Created deeply overlapping.
    s.particles = vec![
        place([0.0; 3], [0.0; 3], [0.0; 3]),
        place([0.8 * R, 0.0, 0.0], [0.0; 3], [0.0; 3]),
    ];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    match sim.run_steps(100) {
        Err(SimError::Unstable { bodies, step, .. }) => {
            assert_eq!(bodies, vec![0, 1]);
            assert!(step < 100);
        }
        other => panic!("expected instability, got {other:?}"),
    }
    assert!(sim
        .bodies()
        .iter()
        .all(|b| b.position.iter().all(|x| x.is_finite())));
}

// ------------------------------------------------------------------ clump mass properties

use calib::dem::shape::clump_props;

fn sphere_mass(r: f64) -> f64 {
    RHO * 4.0 / 3.0 * PI * r.powi(3)
}

/// Two touching spheres (no overlap): mass 2m, I_axis = 2·(2/5)m r², I_perp =
/// 2·((2/5)m r² + m r²) (parallel axes), centre of mass midway. Within 1 %.
#[test]
fn inertia_two_touching_spheres() {
    let p = clump_props(&[([0.0, 0.0, 0.0], R), ([2.0 * R, 0.0, 0.0], R)], RHO);
    let m = sphere_mass(R);
    assert!((p.mass / (2.0 * m) - 1.0).abs() < 0.01);
    assert!((p.com.x - R).abs() < 0.01 * R && p.com.y.abs() < 1e-9 && p.com.z.abs() < 1e-9);
    let mut i: Vec<f64> = p.inertia.iter().copied().collect();
    i.sort_by(f64::total_cmp);
    let ia = 2.0 * 0.4 * m * R * R;
    let ip = 2.0 * (0.4 * m * R * R + m * R * R);
    assert!((i[0] / ia - 1.0).abs() < 0.01, "{} vs {ia}", i[0]);
    assert!((i[1] / ip - 1.0).abs() < 0.01 && (i[2] / ip - 1.0).abs() < 0.01);
}

/// Overlapping spheres count the shared lens once: V = 2V₁ − π(4r + d)(2r − d)²/12.
/// Three-sphere cylinder (only neighbours overlap): V = 3V₁ − 2·lens. Within 1 %.
#[test]
fn union_volume_of_overlapping_spheres() {
    let lens = |d: f64| PI * (4.0 * R + d) * (2.0 * R - d).powi(2) / 12.0;
    let v1 = 4.0 / 3.0 * PI * R.powi(3);
    let p = clump_props(&[([0.0; 3], R), ([R, 0.0, 0.0], R)], RHO);
    assert!((p.volume / (2.0 * v1 - lens(R)) - 1.0).abs() < 0.01);
    if let Shape::Clump { spheres } = Shape::cylinder(5.5 * R, 2.0 * R, 3) {
        let p = clump_props(&spheres, RHO);
        let want = 3.0 * v1 - 2.0 * lens(1.75 * R);
        assert!(
            (p.volume / want - 1.0).abs() < 0.01,
            "{} vs {want}",
            p.volume
        );
        assert!((p.mass - RHO * p.volume).abs() < 1e-15);
    } else {
        panic!("cylinder is a clump");
    }
}

/// L-shaped, non-overlapping clump: the principal moments equal the eigenvalues of the
/// parallel-axis tensor Σ [(2/5) m r² 1 + m (|d|² 1 − d dᵀ)] about the centre of mass
/// (1 %), and the principal frame is right-handed and maps body offsets back to the input.
#[test]
fn inertia_tensor_of_l_shaped_clump() {
    let spheres = [
        ([0.0, 0.0, 0.0], R),
        ([2.5 * R, 0.0, 0.0], R),
        ([0.0, 3.0 * R, 0.0], 0.8 * R),
        ([0.0, 0.0, 2.2 * R], 0.6 * R),
    ];
    let p = clump_props(&spheres, RHO);
    let mut m_tot = 0.0;
    let mut c = Vec3::zeros();
    for (o, r) in &spheres {
        m_tot += sphere_mass(*r);
        c += Vec3::from(*o) * sphere_mass(*r);
    }
    c /= m_tot;
    let mut t = nalgebra::Matrix3::zeros();
    for (o, r) in &spheres {
        let m = sphere_mass(*r);
        let d = Vec3::from(*o) - c;
        t += nalgebra::Matrix3::identity() * (0.4 * m * r * r + m * d.norm_squared())
            - d * d.transpose() * m;
    }
    let mut want: Vec<f64> = t.symmetric_eigen().eigenvalues.iter().copied().collect();
    want.sort_by(f64::total_cmp);
    let mut got: Vec<f64> = p.inertia.iter().copied().collect();
    got.sort_by(f64::total_cmp);
    for k in 0..3 {
        assert!((got[k] / want[k] - 1.0).abs() < 0.01, "{got:?} vs {want:?}");
    }
    assert!((p.com - c).norm() < 0.01 * R);
    assert!(p.principal.to_rotation_matrix().matrix().determinant() > 0.0);
    for ((o, _), (ob, _)) in spheres.iter().zip(&p.spheres) {
        assert!((p.principal * ob + p.com - Vec3::from(*o)).norm() < 1e-9);
    }
}

/// A plate rising at 0.05 m/s (moving wall pose, not only its velocity) lifts a resting
/// sphere: after 0.1 s the sphere moves with the plate (1 %) and sits on it (height within
/// 2 % of R above the plate's new position).
#[test]
fn rising_plate_lifts_sphere() {
    let lift = Motion {
        velocity: Vec3::new(0.0, 0.0, 0.05),
        angular_velocity: Vec3::zeros(),
        pivot: Vec3::zeros(),
        start: 0.0,
        end: 1.0,
    };
    let mut s = scene(
        interaction(0.3, 0.5, 0.0, 0.0),
        ContactModel::default(),
        Shape::Sphere { radius: R },
        vec![plane(Some(lift))],
        [0.0, 0.0, -9.81],
    );
    s.particles = vec![place([0.0, 0.0, R], [0.0; 3], [0.0; 3])];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    sim.run_steps((0.1 / sim.time_step()).round() as u64)
        .unwrap();
    let b = sim.bodies()[0];
    assert!((b.velocity.z / 0.05 - 1.0).abs() < 0.01, "{}", b.velocity.z);
    let plate = 0.05 * sim.time();
    assert!(
        ((b.position.z - plate) / R - 1.0).abs() < 0.02,
        "{}",
        b.position.z - plate
    );
}

/// One body of `shape` at rest, spinning at `w` rad/s, no gravity, no walls, dt = 2e-5 s.
fn spinning(shape: Shape, w: [f64; 3]) -> Simulation {
    let mut s = scene(
        interaction(0.5, 0.5, 0.0, 0.0),
        ContactModel::default(),
        shape,
        vec![],
        [0.0; 3],
    );
    s.run.timestep = Timestep::Absolute(2e-5);
    s.particles = vec![place([0.0; 3], [0.0; 3], w)];
    Simulation::new(&s, &RunOptions::default()).unwrap()
}

/// Runs 20 000 steps, checks that the angular momentum is kept to 1e-12, and returns the
/// final body and the kinetic energies before and after.
fn spin_20000_steps(
    sim: &mut Simulation,
    b0: &calib::dem::BodyState,
) -> (calib::dem::BodyState, f64, f64) {
    let k0 = sim.kinetic_energy();
    sim.run_steps(20000).unwrap();
    let b1 = sim.bodies()[0];
    assert!(
        (b1.angular_momentum - b0.angular_momentum).norm() < 1e-12 * b0.angular_momentum.norm()
    );
    (b1, k0, sim.kinetic_energy())
}

/// A five-sphere rod spinning torque-free about an oblique axis (the symmetric top): its
/// angular momentum is kept to 1e-12 and its kinetic energy to 1e-9 (the closed-form
/// turn keeps L·a, hence the energy, to rounding; the midpoint rule before it held 1e-4),
/// its spin about the axis is constant to 1e-9, and ω precesses about L.
#[test]
fn torque_free_rod_keeps_l_energy_and_axial_spin() {
    let mut sim = spinning(Shape::cylinder(5.5 * R, 2.0 * R, 5), [30.0, 20.0, 7.0]);
    // The first step sets ω from L with the two transverse moments' mean (the given ω
    // was converted to L with the mass grid's moments, 7e-5 apart): compare from there.
    sim.run_steps(1).unwrap();
    let b0 = sim.bodies()[0];
    let i = b0.inertia;
    let (lo, hi) = (i.min(), i.max());
    let mid = i.x + i.y + i.z - lo - hi;
    // Two equal moments to the mass grid's 1e-4 (the engine takes their mean).
    assert!(
        hi - mid < 1e-3 * hi && mid - lo > 0.3 * hi,
        "a rod's moments: {i:?}"
    );
    let axis = |b: &calib::dem::BodyState| {
        let k = (0..3).min_by(|&a, &c| i[a].total_cmp(&i[c])).unwrap();
        b.orientation * Vec3::from_fn(|r, _| if r == k { 1.0 } else { 0.0 })
    };
    let spin0 = b0.angular_velocity.dot(&axis(&b0));
    let (b1, k0, k1) = spin_20000_steps(&mut sim, &b0);
    assert!((k1 / k0 - 1.0).abs() < 1e-9, "{k1} vs {k0}");
    let spin1 = b1.angular_velocity.dot(&axis(&b1));
    assert!(
        (spin1 / spin0 - 1.0).abs() < 1e-9,
        "axial spin {spin1} vs {spin0}"
    );
    assert!(
        (b1.angular_velocity - b0.angular_velocity).norm() > 0.1 * b0.angular_velocity.norm(),
        "ω should precess"
    );
}

/// Constant-torque rolling friction at contact level (`contact::constant_torque`): a pair
/// rolling fast gets CDT's torque μr R* F against ωt; a pair turning slowly from rest gets
/// the holding spring-dashpot's −(kr dt + c) ωt = −0.4 ωt / (C dt), whose spring part
/// stays in the history. Exact to rounding (1e-12 relative).
#[test]
fn constant_torque_is_cdt_when_rolling_and_a_stiff_spring_when_held() {
    let l = law(0.5, 0.5, 0.3, 0.0);
    let inertia = 0.4 * RHO * 4.0 / 3.0 * PI * R.powi(5);
    let dt = 1e-5;
    let full = 0.3 * (R / 2.0) * 4.0 / 3.0 * e_star() * ((R / 2.0) * 1e-5f64).sqrt() * 1e-5;
    for w in [1e-6, 1e-2, 1.0, 1e2, 1e4] {
        let mut k = kin(1e-5, 0.0);
        k.wrel = [0.0, w, 0.3 * w];
        // The normal (torsion) part of ω gets no torque.
        k.n = [0.0, 0.0, 1.0];
        k.roll_c = 1.0 / inertia;
        let mut h = History::default();
        let (_, tr) = evaluate(&l, Rolling::ConstantTorque, &k, &mut h, dt);
        let held = 0.4 * inertia * w / dt;
        let want = full.min(held);
        assert!(tr[1] < 0.0 && tr[0] == 0.0 && tr[2] == 0.0, "{tr:?}");
        assert!(
            (-tr[1] / want - 1.0).abs() < 1e-12,
            "ω {w}: {} vs {want}",
            -tr[1]
        );
        // The history keeps the spring's part: all of the torque once it is cut.
        let spring = if held > full {
            full
        } else {
            0.1 * inertia * w / dt
        };
        assert!(
            (-h.roll[1] / spring - 1.0).abs() < 1e-12,
            "ω {w}: {:?}",
            h.roll
        );
    }
}

/// A cohesive sphere (JKR, 0.8 J/m², pull-off 1.5 π γ R) resting on a plate with a small
/// spin comes to rest under constant-torque rolling friction. Uncapped, the law flips the
/// spin every step by μr R* F dt / I (here at least 4.6 rad/s, F ≥ the pull-off force) and
/// the sphere chatters at about twice that for ever; the bound is 1e-6 of one flip after
/// 0.02 s (1 170 steps).
#[test]
fn a_cohesive_sphere_at_rest_does_not_chatter_under_constant_torque() {
    let mu_r = 0.3;
    let cm = ContactModel {
        rolling: Rolling::ConstantTorque,
        jkr: true,
    };
    let mut s = scene(
        interaction(0.3, 0.5, mu_r, 0.8),
        cm,
        Shape::Sphere { radius: R },
        vec![plane(None)],
        [0.0, 0.0, -9.81],
    );
    s.particles = vec![place(
        [0.0, 0.0, R * (1.0 - 1e-3)],
        [0.0; 3],
        [0.0, 5.0, 0.0],
    )];
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    let dt = sim.time_step();
    sim.run_steps((0.02 / dt) as u64).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        sim.run_steps(1).unwrap();
        worst = worst.max(sim.bodies()[0].angular_velocity.norm());
    }
    let m = RHO * 4.0 / 3.0 * PI * R.powi(3);
    let flip = mu_r * R * (1.5 * PI * 0.8 * R) * dt / (0.4 * m * R * R);
    assert!(
        worst < 1e-6 * flip,
        "|ω| up to {worst} rad/s; one uncapped flip {flip}"
    );
}

/// Nine cohesive spheres in a touching 3 × 3 square on a plate, each with a small spin,
/// come to rest under constant-torque rolling friction: each body's contacts share its
/// inertia (a centre sphere has five), so their dashpots together take half of its spin
/// per step. Capped per contact alone, five contacts would take 5/2 of it and chatter.
/// The bound is 1e-3 of one uncapped single-contact flip μr R* F dt / I after 0.03 s.
#[test]
fn a_cohesive_cluster_at_rest_does_not_chatter_under_constant_torque() {
    let mu_r = 0.3;
    let cm = ContactModel {
        rolling: Rolling::ConstantTorque,
        jkr: true,
    };
    let mut s = scene(
        interaction(0.3, 0.5, mu_r, 0.8),
        cm,
        Shape::Sphere { radius: R },
        vec![plane(None)],
        [0.0, 0.0, -9.81],
    );
    s.particles = (0..9)
        .map(|k| {
            let (a, b) = ((k % 3) as f64, (k / 3) as f64);
            let w = [0.5 * (k as f64 - 4.0), 3.0 - 0.7 * k as f64, 0.2 * k as f64];
            place([2.0 * R * a, 2.0 * R * b, R * (1.0 - 1e-3)], [0.0; 3], w)
        })
        .collect();
    let mut sim = Simulation::new(&s, &RunOptions::default()).unwrap();
    let dt = sim.time_step();
    sim.run_steps((0.03 / dt) as u64).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        sim.run_steps(1).unwrap();
        for b in sim.bodies() {
            worst = worst.max(b.angular_velocity.norm());
        }
    }
    let m = RHO * 4.0 / 3.0 * PI * R.powi(3);
    let flip = mu_r * 0.5 * R * (1.5 * PI * 0.8 * 0.5 * R) * dt / (0.4 * m * R * R);
    assert!(
        worst < 1e-3 * flip,
        "|ω| up to {worst} rad/s; one uncapped flip {flip}"
    );
}

/// Constant-torque rolling friction on an incline (tilted gravity). Above tan θ = μr the
/// sphere rolls down at a = 5/7 g (sin θ − μr cos θ) (torque μr R Fn about the contact, no
/// slip; within 3 %). Below it the holding spring keeps it in place: after 0.1 s it moves
/// slower than 1e-9 m/s (the dashpot alone would let it creep at 5 g sin θ dt, about
/// 4e-5 m/s here; LIGGGHTS' `cdt` holds it on average by flipping its torque).
#[test]
fn constant_torque_on_an_incline_rolls_above_and_holds_below_mu_r() {
    let mu_r = 0.2;
    for (tan, rolls) in [(0.8 * mu_r, false), (1.5 * mu_r, true)] {
        let th = f64::atan(tan);
        let mut sim = sphere_on_incline(Rolling::ConstantTorque, mu_r, th);
        let dt = sim.time_step();
        let n = (0.05 / dt) as u64;
        sim.run_steps(n).unwrap();
        let (t1, v1) = (sim.time(), sim.bodies()[0].velocity.x);
        sim.run_steps(n).unwrap();
        let (t2, v2) = (sim.time(), sim.bodies()[0].velocity.x);
        if rolls {
            let a = (v2 - v1) / (t2 - t1);
            let want = 5.0 / 7.0 * 9.81 * (th.sin() - mu_r * th.cos());
            assert!(
                (a / want - 1.0).abs() < 0.03,
                "tan θ = {tan}: {a} vs {want}"
            );
        } else {
            let creep = 5.0 * 9.81 * th.sin() * dt;
            assert!(
                v2.abs() < 1e-9 && v1.abs() < 1e-9,
                "tan θ = {tan}: v {v1} then {v2} (a dashpot's creep: {creep})"
            );
        }
    }
}

/// A sticky soft grain (γ 0.8 J/m², μr 0.2, constant torque) above a plate at
/// restitution `e` and time step `ts`, not yet run.
fn sticky_grain(e: f64, ts: Timestep) -> Simulation {
    let cm = ContactModel {
        rolling: Rolling::ConstantTorque,
        jkr: true,
    };
    let mut s = scene(
        interaction(e, 0.5, 0.2, 0.8),
        cm,
        Shape::Sphere { radius: R },
        vec![plane(None)],
        [0.0, 0.0, -9.81],
    );
    s.run.timestep = ts;
    s.particles = vec![place([0.0, 0.0, 5.0 * R], [0.0; 3], [0.0; 3])];
    Simulation::new(&s, &RunOptions::default()).unwrap()
}

/// The JKR time-step note (`Simulation::jkr_chatter`, the cause of an unstable run): a
/// sticky soft grain (γ 0.8 J/m², G 1 MPa) with restitution 0.15 at 20 % of the Rayleigh
/// step has a tangential dashpot taking c_t dt W of its sliding velocity a step, computed
/// here from the formulas (R* = R/2, m* = m/2, W = 7/m, a₀ = (9π γ R*²/2E*)^⅓,
/// c_t = damp √(2E* a₀ m*) √(4G*/E*), LIGGGHTS' damp = 2√(5/6) |ln e|/√(ln² e + π²));
/// the note names the step that brings it to the 0.25 limit. With restitution 0.9 the
/// dashpot is light and there is no note.
#[test]
fn the_jkr_time_step_note_names_a_step_that_keeps_the_dashpot_explicit() {
    let sim = |e: f64| sticky_grain(e, Timestep::RayleighFraction(0.2));
    let (es, gs) = (e_star(), 1.0 / (2.0 * (2.0 - NU) / G_MOD));
    let m = RHO * 4.0 / 3.0 * PI * R.powi(3);
    let a0 = (9.0 * PI * 0.8 * (R / 2.0).powi(2) / (2.0 * es)).cbrt();
    let ln = 0.15f64.ln();
    let damp = 2.0 * (5.0f64 / 6.0).sqrt() * ln.abs() / (ln * ln + PI * PI).sqrt();
    let s = sim(0.15);
    let x =
        damp * (2.0 * es * a0 * m / 2.0).sqrt() * (4.0 * gs / es).sqrt() * s.time_step() * 7.0 / m;
    assert!(x > 0.25, "the reference case is past the limit: {x}");
    let pct = (100.0 * s.time_step() / s.rayleigh_time_step() * 0.25 / x).floor();
    let note = s.jkr_chatter().expect("a note at restitution 0.15");
    assert!(
        note.contains(&format!("takes {x:.2} of the sliding velocity")),
        "{note}"
    );
    assert!(
        note.contains(&format!("at most {pct:.0} % of the Rayleigh step")),
        "{note}"
    );
    assert!(sim(0.9).jkr_chatter().is_none());
}

/// `Timestep::Stable(0.2)`: 20 % of the Rayleigh step where the JKR dashpot allows it
/// (restitution 0.9: the same step as `RayleighFraction(0.2)`), else the step scaled so
/// the dashpot takes exactly 0.25 (`jkr_slip_damping` is proportional to the step): within
/// 1 % of the step the note's two-digit fraction gives; then no note.
#[test]
fn a_stable_time_step_is_lowered_only_where_the_jkr_dashpot_needs_it() {
    let sim = sticky_grain;
    let light = sim(0.9, Timestep::Stable(0.2));
    assert_eq!(
        light.time_step(),
        sim(0.9, Timestep::RayleighFraction(0.2)).time_step()
    );
    let sticky = sim(0.15, Timestep::RayleighFraction(0.2));
    let note = sticky.jkr_chatter().expect("a note at restitution 0.15");
    let x: f64 = note
        .split("takes ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|t| t.parse().ok())
        .expect("the fraction in the note");
    let stable = sim(0.15, Timestep::Stable(0.2));
    let want = sticky.time_step() * 0.25 / x;
    // The note rounds x to two digits: compare to that precision, then exactly by ratio.
    assert!(
        (stable.time_step() / want - 1.0).abs() < 0.01,
        "{} vs {want}",
        stable.time_step()
    );
    assert!(stable.time_step() < sticky.time_step());
    assert!(stable.jkr_chatter().is_none(), "{:?}", stable.jkr_chatter());
}
