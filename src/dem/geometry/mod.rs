//! Walls: analytic primitives and triangle meshes, each placed in the world and optionally
//! moving. The engine asks a wall for the contacts of one sphere; the wall answers in the
//! world frame.

use nalgebra::Vector3;

pub type Vec3 = Vector3<f64>;

/// A contact between a sphere and a wall, in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallContact {
    /// Closest point of the wall surface to the sphere centre.
    pub point: Vec3,
    /// Unit normal pointing from the wall towards the sphere centre.
    pub normal: Vec3,
    /// Overlap (radius − distance), > 0 when touching; for cohesive contacts a wall may
    /// also report small negative overlaps down to −`reach`.
    pub overlap: f64,
    /// Identifies the feature touched (face, edge, triangle) so the engine can keep
    /// tangential history per (sphere, wall, feature).
    pub feature: u32,
}

/// The shape of a wall, in its own local frame.
pub trait Surface: Send + Sync + std::fmt::Debug {
    /// Push every contact of the sphere (`centre`, `radius`, local frame) with this surface
    /// whose overlap is > −`reach` (reach ≥ 0 lets cohesive models see near contacts).
    fn contacts(&self, centre: &Vec3, radius: f64, reach: f64, out: &mut Vec<WallContact>);
    /// Whether [`Surface::contacts`] would report anything (the neighbour rebuild's wall
    /// candidates); surfaces with many features answer it without resolving them.
    fn touches(&self, centre: &Vec3, radius: f64, reach: f64) -> bool {
        let mut v = Vec::new();
        self.contacts(centre, radius, reach, &mut v);
        !v.is_empty()
    }
    /// Axis-aligned bounding box (local frame), for the neighbour grid and checks.
    fn bounds(&self) -> (Vec3, Vec3);
}

/// Infinite plane through the local origin with normal +z (particles live on the +z side).
#[derive(Clone, Copy, Debug, Default)]
pub struct Plane;

impl Surface for Plane {
    fn contacts(&self, c: &Vec3, radius: f64, reach: f64, out: &mut Vec<WallContact>) {
        let overlap = radius - c.z;
        if overlap > -reach {
            out.push(WallContact {
                point: Vec3::new(c.x, c.y, 0.0),
                normal: Vec3::z(),
                overlap,
                feature: 0,
            });
        }
    }
    fn bounds(&self) -> (Vec3, Vec3) {
        let inf = f64::INFINITY;
        (Vec3::new(-inf, -inf, 0.0), Vec3::new(inf, inf, 0.0))
    }
}

/// Prescribed rigid motion of a wall: constant linear velocity plus constant rotation
/// about an axis through `pivot` (world frame at t = 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    pub velocity: Vec3,
    /// Rotation axis (unit) times angular speed, rad/s.
    pub angular_velocity: Vec3,
    pub pivot: Vec3,
    /// Motion starts at this time and stops at `end` (s); the wall is still outside.
    pub start: f64,
    pub end: f64,
}

pub mod mesh;
pub mod primitives;
mod resolve;
pub mod wall;

pub use mesh::{closest_point_on_triangle, Mesh, StlError, TriRegion};
pub use primitives::{BoxWall, Cone, Cylinder, GeometryError, Rect};
pub use wall::Wall;
