//! A run continued from a checkpoint is the uninterrupted run, bit for bit: for the sphere
//! pour (constant-torque rolling's holding springs), rods on a bumpy mesh with JKR and
//! EPSD, and rods mixed with spheres fed at a rate into a rising, spinning tube (the
//! factories' generators mid-feed, a moving wall), checkpointed at several steps (before
//! and after neighbour rebuilds and spatial sorts), on one thread and continued on two and
//! the other way round; and right after a sink removed bodies, before the neighbour list
//! is rebuilt. Exact equality: there is no tolerance. A checkpoint of another scene, or cut
//! short, is refused.
use calib::cli::bench::{pour_scene, rods_scene};
use calib::dem::{RunOptions, Scene, SimError, Simulation, WallSpec};
use std::sync::Arc;

mod common;
use common::{bumpy_floor, mixed_feed_in_moving_tube};

fn opts(threads: usize) -> RunOptions {
    RunOptions {
        threads,
        seed: 3,
        snapshot_every: None,
    }
}

/// Bits of every sphere centre and radius, body velocity and spin, the kinetic energy,
/// the step count and the pair counts.
fn bits(sim: &Simulation) -> Vec<u64> {
    let snap = sim.snapshot();
    let mut b: Vec<u64> = Vec::new();
    for s in &snap.spheres {
        b.extend(s.centre.map(f64::to_bits));
        b.push(s.radius.to_bits());
    }
    for body in &snap.bodies {
        b.extend(body.velocity.map(f64::to_bits));
        b.extend(body.angular_velocity.map(f64::to_bits));
    }
    let (listed, contacts, cross) = sim.pair_counts();
    b.extend([
        sim.kinetic_energy().to_bits(),
        sim.steps(),
        sim.neighbour_rebuilds(),
        listed as u64,
        contacts as u64,
        cross as u64,
        snap.bodies.len() as u64,
    ]);
    b
}

/// Runs `total` steps in one go, then again with a checkpoint after each of `at`, each
/// continued in a new simulation (on the other thread count) to `total`.
fn continued_is_uninterrupted(name: &str, scene: &Scene, total: u64, at: &[u64]) {
    let mut whole = Simulation::new(scene, &opts(1)).unwrap();
    whole.run_steps(total).unwrap();
    let want = bits(&whole);
    for (&k, threads) in at.iter().zip([(1, 2), (2, 1)].into_iter().cycle()) {
        let mut first = Simulation::new(scene, &opts(threads.0)).unwrap();
        first.run_steps(k).unwrap();
        let bytes = first.checkpoint();
        drop(first);
        let mut rest = Simulation::from_checkpoint(scene, &opts(threads.1), &bytes).unwrap();
        assert_eq!(rest.steps(), k);
        rest.run_steps(total - k).unwrap();
        assert!(
            bits(&rest) == want,
            "{name}: checkpointed after {k} steps ({} → {} threads), the run differs",
            threads.0,
            threads.1
        );
    }
    eprintln!(
        "{name}: {} bodies, pairs {:?}",
        whole.body_count(),
        whole.pair_counts()
    );
}

#[test]
fn a_pour_continues_bit_for_bit() {
    let mut s = pour_scene(1500, 3.0, 1.0);
    s.run.block_spheres = 400;
    continued_is_uninterrupted("pour", &s, 2500, &[1, 700, 1601, 2400]);
}

#[test]
fn rods_on_a_mesh_with_jkr_continue_bit_for_bit() {
    let mut s = rods_scene(1000, 3.0, 1.0);
    s.contact.jkr = true;
    s.contact.rolling = calib::dem::Rolling::Epsd;
    s.interactions[0].surface_energy = 0.05;
    s.walls[0] = WallSpec::fixed("floor", Arc::new(bumpy_floor()), 0);
    s.run.block_spheres = 300;
    continued_is_uninterrupted("rods, mesh, JKR, EPSD", &s, 3000, &[900, 2950]);
}

#[test]
fn a_feed_into_a_moving_tube_continues_bit_for_bit() {
    let s = mixed_feed_in_moving_tube(600);
    continued_is_uninterrupted("feed, moving tube", &s, 4000, &[333, 2500]);
}

/// A sink removes bodies between two steps; the pair list is rebuilt only at the next
/// step, so the checkpoint holds the map from the spheres left to the old pair arrays.
#[test]
fn a_checkpoint_just_after_a_removal_continues_bit_for_bit() {
    let mut s = pour_scene(1500, 3.0, 1.0);
    s.run.block_spheres = 400;
    let remove_low = |sim: &mut Simulation| {
        let z = sim
            .snapshot()
            .bodies
            .iter()
            .map(|b| b.position[2])
            .fold(f64::INFINITY, f64::min);
        let (n, _) = sim.remove_bodies(&|b| b.position.z < z + 2e-3);
        assert!(n > 0, "the removal took nothing");
    };
    let mut whole = Simulation::new(&s, &opts(1)).unwrap();
    whole.run_steps(2200).unwrap();
    assert!(
        whole.pair_counts().1 > 20,
        "contacts wanted: {:?}",
        whole.pair_counts()
    );
    remove_low(&mut whole);
    whole.run_steps(800).unwrap();
    let mut first = Simulation::new(&s, &opts(2)).unwrap();
    first.run_steps(2200).unwrap();
    remove_low(&mut first);
    let bytes = first.checkpoint();
    let mut rest = Simulation::from_checkpoint(&s, &opts(1), &bytes).unwrap();
    rest.run_steps(800).unwrap();
    assert!(
        bits(&rest) == bits(&whole),
        "the run after the removal differs"
    );
}

#[test]
fn a_checkpoint_of_another_scene_or_cut_short_is_refused() {
    let s = pour_scene(300, 3.0, 1.0);
    let mut sim = Simulation::new(&s, &opts(1)).unwrap();
    sim.run_steps(50).unwrap();
    let bytes = sim.checkpoint();
    let refused = |scene: &Scene, b: &[u8]| match Simulation::from_checkpoint(scene, &opts(1), b) {
        Err(SimError::Checkpoint(why)) => why,
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("accepted"),
    };
    let why = refused(&s, &bytes[..bytes.len() - 3]);
    assert!(why.contains("truncated"), "{why}");
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(refused(&s, &longer).contains("left over"));
    assert!(refused(&s, b"not a checkpoint").contains("layout"));
    let mut other = s.clone();
    other.run.timestep = calib::dem::Timestep::RayleighFraction(0.1);
    assert!(refused(&other, &bytes).contains("another scene"));
    // The bytes are the state: taking them twice gives the same bytes.
    assert!(sim.checkpoint() == bytes);
}

/// The reference study's quick scene (`specs/sugarcane_stl.calib`, parameters at
/// mid-range, 31 306 spheres once fed): 0.42 s of the feed, a checkpoint, then 1 500 more
/// steps in the run itself and in one continued from the checkpoint on two threads. Slow
/// (about two minutes on one core): `cargo test --release --test dem_checkpoint --
/// --ignored`.
#[test]
#[ignore]
fn the_study_scene_continues_bit_for_bit() {
    let text = std::fs::read_to_string("specs/sugarcane_stl.calib").expect("spec");
    let (spec, d) = calib::check::check(&text, &calib::check::NoFiles);
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let req = calib::run::request(&spec, "funnel", &[], &[], 2023, "quick").expect("request");
    let scene = calib::run::builtin::scene(&spec, &req, &Default::default()).expect("scene");
    let mut sim = Simulation::new(&scene, &opts(1)).unwrap();
    let feed = (0.42 / sim.time_step()).round() as u64;
    let t0 = std::time::Instant::now();
    sim.run_steps(feed).unwrap();
    let bytes = sim.checkpoint();
    eprintln!(
        "study scene: {} bodies after {feed} steps ({:.0} s), pairs {:?}, checkpoint {} bytes",
        sim.body_count(),
        t0.elapsed().as_secs_f64(),
        sim.pair_counts(),
        bytes.len()
    );
    let mut rest = Simulation::from_checkpoint(&scene, &opts(2), &bytes).unwrap();
    sim.run_steps(1500).unwrap();
    rest.run_steps(1500).unwrap();
    assert!(bits(&rest) == bits(&sim), "the continued study run differs");
}
