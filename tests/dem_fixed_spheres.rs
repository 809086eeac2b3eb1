//! Fixed spheres (rough walls): a wall of glued spheres touches a particle like another
//! particle would (Hertz with R* = r R / (r + R)) but never moves. Each test states its
//! reference and tolerance.

use calib::dem::geometry::{layer, Face, FixedSpheres, Plane, Surface};
use calib::dem::{
    ContactModel, Interaction, Material, PlacedParticle, RunControl, RunOptions, Scene, Shape,
    Simulation, Template, Timestep, WallSpec,
};
use nalgebra::UnitQuaternion;
use std::f64::consts::PI;
use std::sync::Arc;

const R: f64 = 1e-3;
const RHO: f64 = 2500.0;
/// Soft, so that the overlap (a few µm) is large against the settled residue.
const G_MOD: f64 = 1e5;
const NU: f64 = 0.3;
const G: f64 = 9.81;

fn scene(surface: Arc<dyn Surface>, friction: f64, at: [f64; 3], v: [f64; 3]) -> Scene {
    Scene {
        gravity: [0.0, 0.0, -G],
        materials: vec![Material {
            name: "m".into(),
            density: RHO,
            poisson: NU,
            shear_modulus: G_MOD,
        }],
        interactions: vec![Interaction {
            a: 0,
            b: 0,
            restitution: 0.3,
            static_friction: friction,
            rolling_friction: 0.0,
            surface_energy: 0.0,
        }],
        contact: ContactModel::default(),
        templates: vec![Template {
            name: "p".into(),
            material: 0,
            shape: Shape::Sphere { radius: R },
        }],
        walls: vec![WallSpec::fixed("rough", surface, 0)],
        factories: vec![],
        particles: vec![PlacedParticle {
            template: 0,
            position: at,
            orientation: UnitQuaternion::identity(),
            velocity: v,
            angular_velocity: [0.0; 3],
        }],
        run: RunControl {
            timestep: Timestep::RayleighFraction(0.1),
            ..RunControl::default()
        },
    }
}

fn run(scene: &Scene, t: f64) -> [f64; 3] {
    let opts = RunOptions {
        threads: 1,
        seed: 1,
        snapshot_every: None,
    };
    let mut sim = Simulation::new(scene, &opts).expect("scene");
    let steps = (t / sim.time_step()).ceil() as u64;
    sim.run_steps(steps).expect("run");
    sim.bodies()[0].position.into()
}

/// A sphere (r = 1 mm) resting, without friction, in the pocket of three fixed spheres of
/// the same radius whose centres lie on a circle of radius a = 1.2 mm. Reference: static
/// balance, 3 Fn cos θ = m g with cos θ = h / d, d = 2r − δ, h² + a² = d², and Hertz,
/// Fn = 4/3 E* √R* δ^{3/2} with R* = r/2 (E* = E / (2 (1 − ν²))). The overlap δ read from
/// the settled height must match within 10⁻⁶ relative (δ = 4.661 µm; seen: 3 × 10⁻¹⁴);
/// with R* = r, as against a flat wall, δ would be 21 % smaller.
#[test]
fn sphere_rests_in_a_pocket_of_fixed_spheres_at_the_hertz_overlap() {
    let a = 1.2e-3;
    let spheres: Vec<[f64; 4]> = (0..3)
        .map(|k| {
            let phi = 2.0 * PI * k as f64 / 3.0;
            [a * phi.cos(), a * phi.sin(), 0.0, R]
        })
        .collect();
    let wall = Arc::new(FixedSpheres::new(spheres, None).expect("wall"));
    let d0 = 2.0 * R;
    let h0 = (d0 * d0 - a * a).sqrt();
    let sc = scene(wall, 0.0, [0.0, 0.0, h0 + 0.05e-3], [0.0; 3]);
    let p = run(&sc, 1.0);

    let e = 2.0 * G_MOD * (1.0 + NU);
    let e_star = e / (2.0 * (1.0 - NU * NU));
    let m = RHO * 4.0 / 3.0 * PI * R.powi(3);
    let r_star = R / 2.0;
    // Fixed point: δ → d → cos θ → Fn → δ.
    let mut delta = 0.0;
    for _ in 0..100 {
        let d = d0 - delta;
        let cos = (d * d - a * a).sqrt() / d;
        let fn_ = m * G / (3.0 * cos);
        delta = (fn_ / (4.0 / 3.0 * e_star * r_star.sqrt())).powf(2.0 / 3.0);
    }
    let d_sim = (p[2] * p[2] + a * a).sqrt();
    let delta_sim = d0 - d_sim;
    assert!(
        (delta_sim - delta).abs() < 1e-6 * delta,
        "overlap {delta_sim:e} m, Hertz with R* = r/2 gives {delta:e} m"
    );
    assert!(p[0].abs() < 1e-9 && p[1].abs() < 1e-9, "drifted to {p:?}");
}

/// A sphere rolling at 5 cm/s across a flat floor, and across the same floor under a layer
/// of fixed spheres (r = 1 mm, coverage 0.5). Reference: without rolling resistance a
/// rolling sphere on a flat floor keeps its speed, 5/7 of 5 cm/s once it rolls (21.4 mm in
/// 0.6 s; asserted > 18 mm); on the layer (where a sphere of the same size can drop
/// between the fixed ones to the floor) it is caught within 6 mm, three diameters (seen:
/// 0.8 mm).
#[test]
fn a_rough_layer_stops_a_sphere_that_rolls_on_a_flat_floor() {
    let flat: Arc<dyn Surface> = Arc::new(Plane);
    let face = Face::Disc {
        radius: 0.03,
        z: 0.0,
    };
    let spheres = layer(face, R, 0.5, 7).expect("layer");
    let rough: Arc<dyn Surface> =
        Arc::new(FixedSpheres::new(spheres.clone(), Some(flat.clone())).expect("wall"));
    let v = [0.05, 0.0, 0.0];
    let on_flat = run(&scene(flat, 0.5, [0.0, 0.0, R], v), 0.6);
    assert!(
        on_flat[0] > 0.018,
        "on the flat floor it rolled to {on_flat:?}"
    );
    // Start above the layer (the highest sphere top near the origin, plus a radius).
    let top = spheres
        .iter()
        .filter(|s| s[0].hypot(s[1]) < 3.0 * R)
        .map(|s| s[2] + s[3])
        .fold(0.0, f64::max);
    let on_rough = run(&scene(rough, 0.5, [0.0, 0.0, top + R], v), 0.6);
    let travelled = on_rough[0].hypot(on_rough[1]);
    assert!(
        travelled < 0.006 && on_rough[2] > 0.0,
        "on the rough layer it ended at {on_rough:?}"
    );
}
