//! End criteria (`src/dem/end.rs`): a run stops when the region it measures is still while
//! particles elsewhere still move; it is flagged unsettled when it reaches its maximum
//! time; a sink removes what falls below it, and the run still settles, the same on any
//! thread count.

use calib::dem::end::{End, Ended, SettleIn, Sink};
use calib::dem::geometry::Cylinder;
use calib::dem::response::Region;
use calib::dem::{
    simulate_until, Clock, ContactModel, Interaction, Material, PlacedParticle, RunControl,
    RunOptions, Scene, Shape, SimResult, Template, Timestep, WallSpec,
};
use nalgebra::UnitQuaternion;
use std::sync::Arc;

const R: f64 = 1e-3;

fn placed(x: [f64; 3], v: [f64; 3]) -> PlacedParticle {
    PlacedParticle {
        template: 0,
        position: x,
        orientation: UnitQuaternion::identity(),
        velocity: v,
        angular_velocity: [0.0; 3],
    }
}

fn scene(gravity: [f64; 3], particles: Vec<PlacedParticle>, walls: Vec<WallSpec>) -> Scene {
    Scene {
        gravity,
        materials: vec![Material {
            name: "grain".into(),
            density: 2500.0,
            poisson: 0.3,
            shear_modulus: 1e6,
        }],
        interactions: vec![Interaction {
            a: 0,
            b: 0,
            restitution: 0.3,
            static_friction: 0.5,
            rolling_friction: 0.1,
            surface_energy: 0.0,
        }],
        contact: ContactModel::default(),
        templates: vec![Template {
            name: "ball".into(),
            material: 0,
            shape: Shape::Sphere { radius: R },
        }],
        walls,
        factories: vec![],
        particles,
        run: RunControl {
            timestep: Timestep::RayleighFraction(0.2),
            end_time: 1.0,
            settle: None,
            ..RunControl::default()
        },
    }
}

fn run(scene: &Scene, end: &mut End, threads: usize) -> SimResult {
    let opts = RunOptions {
        threads,
        seed: 1,
        snapshot_every: None,
    };
    simulate_until(scene, &opts, &Clock::default(), &mut |sim| end.check(sim)).expect("runs")
}

/// Settled at 5 mm/s RMS, over `regions` (every body when empty), for 50 ms.
fn settle(regions: Vec<Region>) -> SettleIn {
    SettleIn {
        threshold: 0.5 * 0.005 * 0.005,
        window: 0.05,
        regions,
    }
}

/// Five grains at rest near the origin (no gravity, none touching) and one far off
/// drifting at 1 m/s for ever.
fn still_here_moving_there() -> Scene {
    let mut ps: Vec<PlacedParticle> = (0..5)
        .map(|k| placed([3.0 * R * k as f64, 0.0, 0.0], [0.0; 3]))
        .collect();
    ps.push(placed([0.1, 0.0, 0.0], [1.0, 0.0, 0.0]));
    scene([0.0; 3], ps, vec![])
}

#[test]
fn a_run_stops_when_its_region_is_still_while_others_move() {
    let s = still_here_moving_there();
    let here = Region::Box {
        min: [-0.01, -0.01, -0.01],
        max: [0.02, 0.01, 0.01],
    };
    let mut end = End::new(Some(settle(vec![here])), None, None);
    let r = run(&s, &mut end, 1);
    assert_eq!(end.ended(), Ended::Settled);
    // The window is 50 ms from the first check (1 ms); checks every millisecond.
    let t = r.stats.simulated_s;
    assert!((0.049..0.053).contains(&t), "ended at {t} s");
    let drifter = r
        .snapshot
        .bodies
        .iter()
        .map(|b| b.velocity[0])
        .fold(0.0, f64::max);
    assert!(
        (drifter - 1.0).abs() < 1e-12,
        "the grain outside still moves: {drifter} m/s"
    );
}

#[test]
fn a_run_that_reaches_its_maximum_unsettled_is_flagged() {
    let s = still_here_moving_there();
    // Over every body: the drifting grain keeps the RMS speed at 1/√6 m/s.
    let mut end = End::new(Some(settle(Vec::new())), None, None);
    let r = run(&s, &mut end, 1);
    assert_eq!(end.ended(), Ended::Unsettled);
    assert!(
        (r.stats.simulated_s - 1.0).abs() <= r.stats.time_step,
        "ran to its maximum (within a step): {} s",
        r.stats.simulated_s
    );
}

/// Twenty grains dropped into a cup (they touch and come to rest in it), six dropped
/// beside it into the void.
fn cup_and_void() -> Scene {
    let cup = Cylinder::new(8.0 * R, 10.0 * R, true, false).expect("cup");
    let mut ps = Vec::new();
    for k in 0..20 {
        let (i, j, l) = (k % 3, (k / 3) % 3, k / 9);
        ps.push(placed(
            [
                (i as f64 - 1.0) * 2.3 * R,
                (j as f64 - 1.0) * 2.3 * R,
                1.2 * R + 2.3 * R * l as f64,
            ],
            [0.0; 3],
        ));
    }
    for k in 0..6 {
        ps.push(placed([0.03 + 3.0 * R * k as f64, 0.0, 5.0 * R], [0.0; 3]));
    }
    let mut s = scene(
        [0.0, 0.0, -9.81],
        ps,
        vec![WallSpec::fixed("cup", Arc::new(cup), 0)],
    );
    s.run.end_time = 2.0;
    s
}

#[test]
fn a_sink_removes_what_falls_and_the_run_still_settles() {
    let s = cup_and_void();
    let sink = Some(Sink::Below(-0.02));
    let mut end = End::new(Some(settle(Vec::new())), None, sink);
    let a = run(&s, &mut end, 1);
    assert_eq!(
        end.removed, 6,
        "the six grains beside the cup fell into the sink"
    );
    assert_eq!(a.snapshot.bodies.len(), 20, "the cup keeps its twenty");
    assert_eq!(end.ended(), Ended::Settled);
    assert!(
        a.stats.simulated_s < 1.5,
        "settled at {} s",
        a.stats.simulated_s
    );
    assert!(a
        .snapshot
        .spheres
        .iter()
        .all(|p| p.centre[2] > 0.0 && p.centre[2] < 0.012));
    // Without the sink the falling grains never settle.
    let mut no_sink = End::new(Some(settle(Vec::new())), None, None);
    let b = run(&s, &mut no_sink, 1);
    assert_eq!(no_sink.ended(), Ended::Unsettled);
    assert_eq!(b.snapshot.bodies.len(), 26);
    // Removing bodies keeps a run the same on any thread count.
    let mut two = End::new(Some(settle(Vec::new())), None, sink);
    let c = run(&s, &mut two, 2);
    assert_eq!(a.snapshot, c.snapshot, "1 and 2 threads agree bit for bit");
    assert_eq!(a.stats.steps, c.stats.steps);
}

#[test]
fn a_sink_region_removes_what_enters_it() {
    let s = still_here_moving_there();
    // The drifting grain reaches x = 0.3 m after 0.2 s.
    let sink = Sink::Region(Region::Box {
        min: [0.3, -1.0, -1.0],
        max: [1.0, 1.0, 1.0],
    });
    let mut end = End::new(Some(settle(Vec::new())), None, Some(sink));
    let r = run(&s, &mut end, 1);
    assert_eq!(end.removed, 1);
    assert_eq!(end.ended(), Ended::Settled);
    let t = r.stats.simulated_s;
    assert!(
        (0.2..0.26).contains(&t),
        "settled 50 ms after the removal: {t} s"
    );
}
