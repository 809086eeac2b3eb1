//! Same scene and seed → the same bits on 1 and 2 threads and with every pair kernel
//! (scalar, and the vector lanes at the x86-64 baseline and with AVX), for the engine's
//! scene kinds:
//! the sphere pour of `calib bench`, the rod pour (five-sphere clumps) on a 7 200-triangle
//! bumpy mesh floor with JKR cohesion and EPSD rolling, and rods mixed with spheres fed at
//! a rate into a rising, spinning tube — several neighbour blocks each (cross-block pairs
//! and the gather exercised), and the sphere pour with EPSD rolling (the lanes' EPSD law;
//! the JKR pairs go through the scalar law in every kernel). Exact equality: there is no
//! tolerance.
use calib::cli::bench::{pour_scene, rods_scene};
use calib::dem::{
    CellIndex, Kernel, PlacedParticle, Rolling, RunOptions, Scene, Shape, Simulation, Template,
    WallSpec,
};
use nalgebra::UnitQuaternion;
use std::sync::Arc;

mod common;
use common::{bumpy_floor, mixed_feed_in_moving_tube};

/// Bits of every sphere centre, body velocity and spin, and the kinetic energy, after
/// `steps`; and the pair counts.
fn state(
    scene: &Scene,
    steps: u64,
    threads: usize,
    kernel: Kernel,
) -> (Vec<u64>, (usize, usize, usize)) {
    state_with(scene, steps, threads, kernel, CellIndex::Auto)
}

fn state_with(
    scene: &Scene,
    steps: u64,
    threads: usize,
    kernel: Kernel,
    cells: CellIndex,
) -> (Vec<u64>, (usize, usize, usize)) {
    let opts = RunOptions {
        threads,
        seed: 3,
        snapshot_every: None,
    };
    let mut sim = Simulation::new(scene, &opts).unwrap();
    sim.set_kernel(kernel);
    sim.set_cell_index(cells);
    if cfg!(target_arch = "x86_64") && kernel != Kernel::Avx {
        assert_eq!(sim.kernel(), kernel, "the kernel asked for runs");
    }
    sim.run_steps(steps).unwrap();
    let snap = sim.snapshot();
    let mut bits: Vec<u64> = Vec::new();
    for s in &snap.spheres {
        bits.extend(s.centre.map(f64::to_bits));
    }
    for b in &snap.bodies {
        bits.extend(b.velocity.map(f64::to_bits));
        bits.extend(b.angular_velocity.map(f64::to_bits));
    }
    bits.push(sim.kinetic_energy().to_bits());
    (bits, sim.pair_counts())
}

/// The scalar kernel on one thread is the reference; the vector kernels on one and two
/// threads must give its bits.
fn same_on_1_and_2_threads(name: &str, scene: &Scene, steps: u64) {
    let (a, pa) = state(scene, steps, 1, Kernel::Scalar);
    eprintln!("{name}: pairs (listed, contacts, cross-block) {pa:?}");
    assert!(
        pa.1 > 0 && pa.2 > 0,
        "{name}: contacts and cross-block pairs wanted: {pa:?}"
    );
    for (threads, kernel) in [(2, Kernel::Scalar), (1, Kernel::Sse2), (2, Kernel::Avx)] {
        let (b, pb) = state(scene, steps, threads, kernel);
        assert_eq!(
            pa, pb,
            "{name}: pair counts differ ({threads} threads, {kernel:?})"
        );
        assert!(
            a == b,
            "{name}: states differ: 1 thread scalar vs {threads} threads {kernel:?}"
        );
    }
}

#[test]
fn sphere_pour_is_thread_independent() {
    let mut s = pour_scene(2000, 3.0, 1.0);
    s.run.block_spheres = 500;
    same_on_1_and_2_threads("pour", &s, 3000);
}

#[test]
fn sphere_pour_with_epsd_is_thread_independent() {
    let mut s = pour_scene(2000, 3.0, 1.0);
    s.contact.rolling = Rolling::Epsd;
    s.run.block_spheres = 500;
    same_on_1_and_2_threads("pour, EPSD", &s, 3000);
}

#[test]
fn rods_on_mesh_with_jkr_are_thread_independent() {
    let mut s = rods_scene(1500, 3.0, 1.0);
    s.contact.jkr = true;
    s.contact.rolling = Rolling::Epsd;
    s.interactions[0].surface_energy = 0.05;
    s.walls[0] = WallSpec::fixed("floor", Arc::new(bumpy_floor()), 0);
    s.run.block_spheres = 300;
    same_on_1_and_2_threads("rods, mesh, JKR, EPSD", &s, 4000);
}

#[test]
fn mixed_feed_in_moving_tube_is_thread_independent() {
    let s = mixed_feed_in_moving_tube(1000);
    same_on_1_and_2_threads("mixed feed, moving tube", &s, 6000);
}

/// Rods spinning so fast that the quaternion exponential halves its angle (ω dt / 2 >
/// 1/8): the body lanes hand such a run of four to the scalar code, before writing
/// anything; the slow rods around them stay in lanes, and a sphere breaks the runs. Every
/// kernel must give the scalar kernel's bits (the rods fall apart, without contacts).
#[test]
fn fast_spinning_rods_are_kernel_independent() {
    let mut s = rods_scene(5000, 3.0, 1.0);
    s.factories.clear();
    s.templates.push(Template {
        name: "s".into(),
        material: 0,
        shape: Shape::Sphere { radius: 6e-4 },
    });
    for k in 0..14 {
        // Runs of four: 0–3 (a fast one: scalar), 4–7 (lanes), 8 alone, the sphere 9,
        // 10–13 (a fast one: scalar).
        let fast = k == 2 || k == 12;
        let w = if fast {
            [3.0e4, 4.0e3, -7.0e3]
        } else {
            [40.0 * k as f64, -20.0, 5.0]
        };
        s.particles.push(PlacedParticle {
            template: usize::from(k == 9),
            position: [0.0, 0.0, 0.01 + 0.008 * k as f64],
            orientation: UnitQuaternion::from_euler_angles(0.3 * k as f64, 0.7, 1.1 * k as f64),
            velocity: [0.0; 3],
            angular_velocity: w,
        });
    }
    let (a, _) = state(&s, 300, 1, Kernel::Scalar);
    for (threads, kernel) in [(1, Kernel::Sse2), (2, Kernel::Avx)] {
        let (b, _) = state(&s, 300, threads, kernel);
        assert!(
            a == b,
            "spinning rods: scalar vs {threads} threads {kernel:?}"
        );
    }
}

/// A sphere 3 m above the pour (as one rolled away across a table): its box is too big for a
/// dense table of nominal cells, so the search keeps rows of nominal cells (or the occupied
/// cells as keys) instead of coarsening them. Every grid finds the same candidates, so the
/// bits are the same as with the dense (coarsened) table, on one thread and two.
#[test]
fn a_far_particle_changes_the_search_grid_not_the_results() {
    let mut s = pour_scene(2000, 3.0, 1.0);
    s.run.block_spheres = 500;
    s.particles.push(PlacedParticle {
        template: 0,
        position: [0.0, 0.0, 3.0],
        orientation: UnitQuaternion::identity(),
        velocity: [0.0, 0.0, 0.5],
        angular_velocity: [0.0; 3],
    });
    let (a, pa) = state_with(&s, 1500, 1, Kernel::Scalar, CellIndex::Dense);
    assert!(pa.1 > 0, "contacts wanted: {pa:?}");
    for (threads, cells) in [
        (1, CellIndex::Sparse),
        (1, CellIndex::Rows),
        (1, CellIndex::Auto),
        (2, CellIndex::Sparse),
        (2, CellIndex::Rows),
    ] {
        let (b, pb) = state_with(&s, 1500, threads, Kernel::Scalar, cells);
        assert_eq!(pa, pb, "pair counts differ ({threads} threads, {cells:?})");
        assert!(
            a == b,
            "states differ: dense vs {cells:?} on {threads} threads"
        );
    }
}
