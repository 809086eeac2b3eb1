//! Behavioural checks on small poured piles (a few hundred particles, ~1 s each), and
//! determinism across thread counts.
//!
//! The repose angle here is a private estimate, atan(H / Rb) with H the highest sphere top
//! and Rb the radius holding 90 % of the particles around their mean axis: enough to rank
//! piles. The official measure is the geometry engineer's `src/dem/response.rs`.

use calib::dem::geometry::Plane;
use calib::dem::{
    ContactModel, Factory, FactoryItem, Interaction, Material, Region, Rolling, RunControl,
    RunOptions, Scene, Settle, Shape, SimResult, Template, Timestep, WallSpec,
};
use std::sync::Arc;

const R: f64 = 1e-3;

struct Pile {
    mu: f64,
    mu_r: f64,
    gamma: f64,
    rolling: Rolling,
    clumps: bool,
    n: usize,
}

fn pile_scene(p: &Pile) -> Scene {
    let mat = Material {
        name: "grain".into(),
        density: 2500.0,
        poisson: 0.3,
        shear_modulus: 1e6,
    };
    let m = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let mut templates = vec![Template {
        name: "ball".into(),
        material: 0,
        shape: Shape::Sphere { radius: R },
    }];
    let mut items = vec![FactoryItem {
        template: 0,
        mass: p.n as f64 * m,
        rate: Some(p.n as f64 * m / 0.1),
        classes: Vec::new(),
    }];
    if p.clumps {
        templates.push(Template {
            name: "rod".into(),
            material: 0,
            shape: Shape::cylinder(4.0 * R, 1.6 * R, 3),
        });
        items.push(FactoryItem {
            template: 1,
            mass: 0.3 * p.n as f64 * m,
            rate: None,
            classes: Vec::new(),
        });
    }
    Scene {
        gravity: [0.0, 0.0, -9.81],
        materials: vec![mat],
        interactions: vec![Interaction {
            a: 0,
            b: 0,
            restitution: 0.3,
            static_friction: p.mu,
            rolling_friction: p.mu_r,
            surface_energy: p.gamma,
        }],
        contact: ContactModel {
            rolling: p.rolling,
            jkr: p.gamma > 0.0,
        },
        templates,
        walls: vec![WallSpec::fixed("plate", Arc::new(Plane), 0)],
        factories: vec![Factory {
            region: Region::Cylinder {
                centre: [0.0, 0.0],
                radius: 4.5 * R,
                z_min: 2.0 * R,
                z_max: 30.0 * R,
            },
            items,
            velocity: [0.0, 0.0, -0.2],
            random_orientation: true,
            start: 0.0,
            seed: 11,
            max_attempts: 200,
        }],
        particles: vec![],
        run: RunControl {
            timestep: Timestep::RayleighFraction(0.2),
            end_time: 1.0,
            settle: Some(Settle {
                threshold: 1e-6,
                window: 0.02,
            }),
            ..RunControl::default()
        },
    }
}

fn run(p: &Pile, threads: usize) -> SimResult {
    let opts = RunOptions {
        threads,
        seed: 5,
        snapshot_every: None,
    };
    let r = calib::dem::simulate(&pile_scene(p), &opts).unwrap();
    eprintln!(
        "settled {} at {:.3} s",
        r.stats.settled, r.stats.simulated_s
    );
    r
}

fn angle_deg(r: &SimResult) -> f64 {
    let s = &r.snapshot;
    let n = s.spheres.len() as f64;
    let cx = s.spheres.iter().map(|p| p.centre[0]).sum::<f64>() / n;
    let cy = s.spheres.iter().map(|p| p.centre[1]).sum::<f64>() / n;
    let h = s
        .spheres
        .iter()
        .map(|p| p.centre[2] + p.radius)
        .fold(0.0, f64::max);
    let mut rad: Vec<f64> = s
        .spheres
        .iter()
        .map(|p| ((p.centre[0] - cx).powi(2) + (p.centre[1] - cy).powi(2)).sqrt())
        .collect();
    rad.sort_by(f64::total_cmp);
    let rb = rad[(0.9 * n) as usize];
    (h / rb).atan().to_degrees()
}

fn pile(mu: f64, mu_r: f64, gamma: f64) -> Pile {
    Pile {
        mu,
        mu_r,
        gamma,
        rolling: Rolling::ConstantTorque,
        clumps: false,
        n: 300,
    }
}

/// Steeper with more static friction (μs 0.1 → 0.7 at μr = 0.2): by at least 3°. Both
/// piles come to rest (translational KE below 1e-6 J/kg for 20 ms) well before 1 s.
#[test]
fn repose_rises_with_static_friction() {
    let (a, b) = (run(&pile(0.1, 0.2, 0.0), 2), run(&pile(0.7, 0.2, 0.0), 2));
    assert!(a.stats.settled && b.stats.settled && b.stats.simulated_s < 0.9);
    let lo = angle_deg(&a);
    let hi = angle_deg(&b);
    eprintln!("μs 0.1: {lo:.1}°, μs 0.7: {hi:.1}°");
    assert!(hi > lo + 3.0, "μs 0.1: {lo:.1}°, μs 0.7: {hi:.1}°");
}

/// Steeper with rolling friction (μr 0 → 0.3 at μs = 0.5): by at least 3°.
#[test]
fn repose_rises_with_rolling_friction() {
    let lo = angle_deg(&run(&pile(0.5, 0.0, 0.0), 2));
    let hi = angle_deg(&run(&pile(0.5, 0.3, 0.0), 2));
    eprintln!("μr 0: {lo:.1}°, μr 0.3: {hi:.1}°");
    assert!(hi > lo + 3.0, "μr 0: {lo:.1}°, μr 0.3: {hi:.1}°");
}

/// A JKR pile (γ = 0.1 J/m², pull-off ≈ 2.3 particle weights) stands steeper than the same
/// pile without cohesion: by at least 3°.
#[test]
fn jkr_pile_stands_steeper() {
    let dry = angle_deg(&run(&pile(0.5, 0.1, 0.0), 2));
    let wet = angle_deg(&run(&pile(0.5, 0.1, 0.1), 2));
    eprintln!("dry {dry:.1}°, JKR {wet:.1}°");
    assert!(wet > dry + 3.0, "dry {dry:.1}°, JKR {wet:.1}°");
}

/// Same scene and seed → bit-identical final state on 1 and 2 threads (spheres and
/// clumps, EPSD rolling, JKR, factory with a rate); the factory creates the requested mass
/// to within half a particle per template.
#[test]
fn deterministic_across_threads() {
    let p = Pile {
        mu: 0.5,
        mu_r: 0.2,
        gamma: 0.05,
        rolling: Rolling::Epsd,
        clumps: true,
        n: 500,
    };
    let mut scene = pile_scene(&p);
    scene.run.end_time = 0.25;
    scene.factories[0].region = Region::Cylinder {
        centre: [0.0, 0.0],
        radius: 6.0 * R,
        z_min: 20.0 * R,
        z_max: 60.0 * R,
    };
    scene.run.settle = None;
    // Small neighbour blocks: cross-block pairs and the gather are exercised too.
    scene.run.block_spheres = 200;
    let go = |t| {
        let opts = RunOptions {
            threads: t,
            seed: 9,
            snapshot_every: Some(0.1),
        };
        let mut sim = calib::dem::Simulation::new(&scene, &opts).unwrap();
        let r = sim.run().unwrap();
        (r, sim.pair_counts().2)
    };
    let (a, cross) = go(1);
    let (b, _) = go(2);
    assert!(
        cross > 0,
        "several neighbour blocks wanted: {} spheres",
        a.snapshot.spheres.len()
    );
    assert_eq!(a.snapshots.len(), 2);
    let bits = |r: &SimResult| -> Vec<u64> {
        r.snapshot
            .spheres
            .iter()
            .flat_map(|s| s.centre.map(f64::to_bits))
            .chain(
                r.snapshot
                    .bodies
                    .iter()
                    .flat_map(|b| b.velocity.map(f64::to_bits)),
            )
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.stats, b.stats);
    assert!(a.stats.unplaced_mass == 0.0);
    let m1 = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    assert!((a.stats.created_mass - 1.3 * 500.0 * m1).abs() < m1 * 2.0);
    assert!(a.snapshot.bodies.iter().any(|b| b.kind == 1));
}

/// Neighbour search with a 4:1 size ratio (0.25 mm dust beside 1 mm spheres, cells of
/// 2.5 r_min): the Verlet list holds exactly the pairs a brute-force O(N²) scan finds within
/// rᵢ + rⱼ + skin, and no more.
#[test]
fn neighbour_list_is_exact_with_mixed_sizes() {
    let mut scene = pile_scene(&pile(0.5, 0.1, 0.0));
    scene.templates.push(Template {
        name: "dust".into(),
        material: 0,
        shape: Shape::Sphere { radius: 0.25 * R },
    });
    let m1 = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    scene.factories[0].items = vec![
        FactoryItem {
            template: 0,
            mass: 150.0 * m1,
            rate: None,
            classes: Vec::new(),
        },
        FactoryItem {
            template: 1,
            mass: 1500.0 * m1 / 64.0,
            rate: None,
            classes: Vec::new(),
        },
    ];
    scene.factories[0].region = Region::Box {
        min: [-8.0 * R, -8.0 * R, 0.0],
        max: [8.0 * R, 8.0 * R, 12.0 * R],
    };
    let mut sim = calib::dem::Simulation::new(&scene, &RunOptions::default()).unwrap();
    sim.run_steps(1).unwrap();
    let snap = sim.snapshot();
    assert!(snap.spheres.len() > 1000, "{}", snap.spheres.len());
    let skin = scene.run.skin_radii * 0.25 * R;
    let mut brute = 0;
    for (a, p) in snap.spheres.iter().enumerate() {
        for q in &snap.spheres[a + 1..] {
            let d2: f64 = (0..3).map(|k| (p.centre[k] - q.centre[k]).powi(2)).sum();
            let cut = p.radius + q.radius + skin;
            if d2 < cut * cut {
                brute += 1;
            }
        }
    }
    // Positions moved by one step since the build: compare with a tolerance of the pairs
    // whose distance sits within that motion of the cut (none in practice at this speed).
    let (listed, _, _) = sim.pair_counts();
    assert!(
        (listed as i64 - brute as i64).abs() <= 2,
        "listed {listed}, brute force {brute}"
    );
}

/// Coarse-graining by k = 2: radii doubled, surface energy doubled (pull-off × k²), mass
/// per factory unchanged, so ~k³ = 8 times fewer particles are created (± 15 %).
#[test]
fn coarse_graining_scales_parcels() {
    let mut fine = pile_scene(&pile(0.5, 0.1, 0.2));
    fine.factories[0].region = Region::Box {
        min: [-30.0 * R, -30.0 * R, 5.0 * R],
        max: [30.0 * R, 30.0 * R, 60.0 * R],
    };
    let coarse = fine.coarse_grained(2.0).unwrap();
    assert!(fine.coarse_grained(0.5).is_none());
    assert_eq!(coarse.templates[0].shape, Shape::Sphere { radius: 2.0 * R });
    assert_eq!(coarse.interactions[0].surface_energy, 0.4);
    let mut a = calib::dem::Simulation::new(&fine, &RunOptions::default()).unwrap();
    let mut b = calib::dem::Simulation::new(&coarse, &RunOptions::default()).unwrap();
    a.run_steps(1).unwrap();
    b.run_steps(1).unwrap();
    assert!(b.time_step() > 1.9 * a.time_step());
    // The factory's rate spreads insertion over 0.1 s.
    let (sa, sb) = (
        a.run_steps((0.12 / a.time_step()) as u64),
        b.run_steps((0.12 / b.time_step()) as u64),
    );
    sa.unwrap();
    sb.unwrap();
    let ratio = a.body_count() as f64 / b.body_count() as f64;
    assert!((ratio / 8.0 - 1.0).abs() < 0.15, "{ratio}");
    assert_eq!(a.stats().unplaced_mass, 0.0);
    assert!((a.stats().created_mass / b.stats().created_mass - 1.0).abs() < 0.02);
}
