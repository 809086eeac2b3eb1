//! Scenes shared by the engine's tests.
use calib::cli::bench::rods_scene;
use calib::dem::geometry::{Mesh, Motion, Vec3};
use calib::dem::{FactoryItem, Scene, Shape, Template};

/// A 60 × 60 grid of triangle pairs over ±30 mm, heights −0.4 … 0.4 mm.
pub fn bumpy_floor() -> Mesh {
    let n = 60;
    let (lo, hi) = (-0.03, 0.03);
    let z = |i: usize, j: usize| 2e-4 * (((i * 7 + j * 13) % 5) as f64 - 2.0);
    let p = |i: usize, j: usize| {
        let x = lo + (hi - lo) * i as f64 / n as f64;
        let y = lo + (hi - lo) * j as f64 / n as f64;
        Vec3::new(x, y, z(i, j))
    };
    let mut t = Vec::new();
    for i in 0..n {
        for j in 0..n {
            t.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            t.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    Mesh::from_triangles(t).unwrap()
}

/// `rods` rods of the bench's rod pour mixed with 0.6 mm spheres, both fed at a rate into
/// the tube, which rises and spins from 0.01 s on; neighbour blocks of 200 spheres.
pub fn mixed_feed_in_moving_tube(rods: usize) -> Scene {
    let mut s = rods_scene(rods, 3.0, 1.0);
    s.templates.push(Template {
        name: "s".into(),
        material: 0,
        shape: Shape::Sphere { radius: 6e-4 },
    });
    s.factories[0].items.push(FactoryItem {
        template: 1,
        mass: 1e-4,
        rate: Some(0.01),
        classes: Vec::new(),
    });
    s.factories[0].items[0].rate = Some(0.05);
    s.walls[1].motion = Some(Motion {
        velocity: Vec3::new(0.0, 0.0, 0.01),
        angular_velocity: Vec3::new(0.0, 0.0, 3.0),
        pivot: Vec3::zeros(),
        start: 0.01,
        end: 1.0,
    });
    s.run.block_spheres = 200;
    s
}
