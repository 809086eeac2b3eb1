//! Walls as triangles: the spec's primitive bodies tessellated finely enough for the
//! smallest particle, meshes as they are, written as ASCII STL for `fix mesh/surface`.

use crate::check::{self, BodyShape, Caps};
use crate::dem::geometry::Mesh;
use crate::run::builtin::Meshes;
use std::fmt::Write as _;

type Tri = [[f64; 3]; 3];

/// Segments around a circle of radius `r` so the chords stay within 5 % of the smallest
/// particle radius of the true surface (at least 48, at most 720).
fn segments(r: f64, rmin: f64) -> usize {
    let tol = 0.05 * rmin;
    if r <= tol {
        return 48;
    }
    let half = (1.0 - tol / r).clamp(-1.0, 1.0).acos();
    ((std::f64::consts::PI / half).ceil() as usize).clamp(48, 720)
}

/// A surface of revolution about z between (r0, z0) and (r1, z1), in rings of quads split
/// into triangles no longer than about ten times their width (fewer triangles keep
/// LIGGGHTS' mesh walls fast: they cost more than the particle pairs in a small pour).
fn band(r0: f64, z0: f64, r1: f64, z1: f64, n: usize, out: &mut Vec<Tri>) {
    let rmean = 0.5 * (r0 + r1);
    let width = 2.0 * std::f64::consts::PI * rmean.max(1e-9) / n as f64;
    let slant = (r1 - r0).hypot(z1 - z0);
    let rings = ((slant / (10.0 * width)).ceil() as usize).clamp(1, 400);
    let at = |i: usize, k: usize| {
        let s = k as f64 / rings as f64;
        let (r, z) = (r0 + (r1 - r0) * s, z0 + (z1 - z0) * s);
        let a = 2.0 * std::f64::consts::PI * (i % n) as f64 / n as f64;
        [r * a.cos(), r * a.sin(), z]
    };
    for k in 0..rings {
        for i in 0..n {
            let (a, b, c, d) = (at(i, k), at(i + 1, k), at(i + 1, k + 1), at(i, k + 1));
            if r0 + (r1 - r0) * (k as f64 / rings as f64) > 0.0 {
                out.push([a, b, c]);
            }
            if r0 + (r1 - r0) * ((k + 1) as f64 / rings as f64) > 0.0 {
                out.push([a, c, d]);
            }
        }
    }
}

/// A horizontal disc at height `z`.
fn disc(r: f64, z: f64, n: usize, out: &mut Vec<Tri>) {
    band(0.0, z, r, z, n, out);
}

/// The triangles of a body in its local frame (m).
pub(super) fn triangles(
    shape: &BodyShape,
    r: &dyn Fn(&check::Val) -> Result<f64, String>,
    meshes: &Meshes,
    rmin: f64,
) -> Result<Vec<Tri>, String> {
    let mut out = Vec::new();
    match shape {
        BodyShape::Plane => {}
        BodyShape::Cylinder {
            diameter,
            height,
            capped,
        } => {
            let (rad, h) = (r(diameter)? / 2.0, r(height)?);
            let n = segments(rad, rmin);
            band(rad, 0.0, rad, h, n, &mut out);
            if matches!(capped, Caps::Bottom | Caps::Both) {
                disc(rad, 0.0, n, &mut out);
            }
            if matches!(capped, Caps::Top | Caps::Both) {
                disc(rad, h, n, &mut out);
            }
        }
        BodyShape::Cone {
            top,
            bottom,
            height,
        } => {
            let (rt, rb, h) = (r(top)? / 2.0, r(bottom)? / 2.0, r(height)?);
            band(rb, 0.0, rt, h, segments(rt.max(rb), rmin), &mut out);
        }
        BodyShape::Box { size, open_top } => {
            let s = [r(&size[0])?, r(&size[1])?, r(&size[2])?];
            let (x, y, z) = (s[0] / 2.0, s[1] / 2.0, s[2]);
            let quad = |a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3], o: &mut Vec<Tri>| {
                o.push([a, b, c]);
                o.push([a, c, d]);
            };
            let p = |i: f64, j: f64, k: f64| [i, j, k];
            quad(
                p(-x, -y, 0.0),
                p(x, -y, 0.0),
                p(x, y, 0.0),
                p(-x, y, 0.0),
                &mut out,
            );
            if !open_top {
                quad(p(-x, -y, z), p(x, -y, z), p(x, y, z), p(-x, y, z), &mut out);
            }
            quad(
                p(-x, -y, 0.0),
                p(x, -y, 0.0),
                p(x, -y, z),
                p(-x, -y, z),
                &mut out,
            );
            quad(
                p(-x, y, 0.0),
                p(x, y, 0.0),
                p(x, y, z),
                p(-x, y, z),
                &mut out,
            );
            quad(
                p(-x, -y, 0.0),
                p(-x, y, 0.0),
                p(-x, y, z),
                p(-x, -y, z),
                &mut out,
            );
            quad(
                p(x, -y, 0.0),
                p(x, y, 0.0),
                p(x, y, z),
                p(x, -y, z),
                &mut out,
            );
        }
        BodyShape::Mesh { path, scale } => {
            let bytes = meshes
                .get(path)
                .ok_or_else(|| format!("mesh `{path}` was not loaded"))?;
            let m = Mesh::from_stl(bytes, *scale).map_err(|e| e.to_string())?;
            for (v, _) in m.triangles() {
                out.push(v.map(|p| [p.x, p.y, p.z]));
            }
        }
    }
    Ok(out)
}

/// ASCII STL of triangles shifted by `offset`.
pub(super) fn stl(name: &str, tris: &[Tri], offset: [f64; 3]) -> String {
    let mut s = format!("solid {name}\n");
    for t in tris {
        let v = t.map(|p| [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]]);
        let (a, b) = (sub(v[1], v[0]), sub(v[2], v[0]));
        let n = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if l <= 0.0 {
            continue;
        }
        let _ = writeln!(
            s,
            "facet normal {:e} {:e} {:e}\n outer loop",
            n[0] / l,
            n[1] / l,
            n[2] / l
        );
        for p in v {
            let _ = writeln!(s, "  vertex {:e} {:e} {:e}", p[0], p[1], p[2]);
        }
        let _ = writeln!(s, " endloop\nendfacet");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_facets_stay_near_the_surface() {
        let n = segments(0.04, 0.001);
        // Chord sag r (1 − cos(π/n)) within 5 % of the particle radius.
        assert!(0.04 * (1.0 - (std::f64::consts::PI / n as f64).cos()) <= 0.05 * 0.001);
        let mut t = Vec::new();
        band(0.04, 0.0, 0.04, 0.002, n, &mut t);
        assert_eq!(t.len(), 2 * n, "a 2 mm band is one ring of quads");
        // A disc covers the inscribed n-gon exactly: area n/2 r² sin(2π/n) (1e-12 relative).
        let mut d = Vec::new();
        disc(0.04, 0.0, n, &mut d);
        let area: f64 = d
            .iter()
            .map(|[a, b, c]| {
                let (u, v) = (sub(*b, *a), sub(*c, *a));
                0.5 * (u[0] * v[1] - u[1] * v[0]).abs()
            })
            .sum();
        let ngon = 0.5 * n as f64 * 0.04f64.powi(2) * (2.0 * std::f64::consts::PI / n as f64).sin();
        assert!((area - ngon).abs() <= 1e-12 * ngon, "{area} vs {ngon}");
        assert!(d.iter().flatten().all(|p| p[2] == 0.0));
    }
}
