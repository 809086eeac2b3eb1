//! Fixed spheres: a wall made of glued spheres that are never integrated (a rough
//! surface), optionally on a base surface, and the random layer of them on a flat face.
//!
//! A fixed sphere touches a particle sphere like another particle would (the contact law
//! with R* = r R / (r + R), see [`Surface::feature_radius`]) but with the mass of a wall:
//! it does not move, so the effective mass is the particle's own.

use super::{Surface, Vec3, WallContact};
use crate::rng::SplitMix64;
use std::sync::Arc;

/// Features of the fixed spheres start here (a base surface keeps the features below:
/// a mesh has fewer than 2³¹ triangles).
const FIRST: u32 = 1 << 31;

/// Glued spheres `[x, y, z, r]` (local frame), with a uniform grid over them, on an
/// optional base surface (the face they are glued to).
#[derive(Debug)]
pub struct FixedSpheres {
    base: Option<Arc<dyn Surface>>,
    spheres: Vec<[f64; 4]>,
    lo: Vec3,
    hi: Vec3,
    cell: f64,
    dims: [usize; 3],
    /// Spheres of cell c: `items[start[c] .. start[c + 1]]`, in sphere order.
    start: Vec<u32>,
    items: Vec<u32>,
    r_max: f64,
}

impl FixedSpheres {
    /// The wall of `spheres` (each radius finite and > 0, each centre finite) on `base`.
    pub fn new(spheres: Vec<[f64; 4]>, base: Option<Arc<dyn Surface>>) -> Result<Self, String> {
        if spheres.is_empty() {
            return Err("a wall of fixed spheres needs at least one sphere".into());
        }
        if spheres.len() >= FIRST as usize {
            return Err(format!("too many fixed spheres ({})", spheres.len()));
        }
        if let Some(k) = spheres
            .iter()
            .position(|s| !(s.iter().all(|v| v.is_finite()) && s[3] > 0.0))
        {
            return Err(format!(
                "fixed sphere {} must have a finite centre and a radius > 0",
                k + 1
            ));
        }
        let r_max = spheres.iter().map(|s| s[3]).fold(0.0, f64::max);
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        for s in &spheres {
            for k in 0..3 {
                lo[k] = lo[k].min(s[k] - s[3]);
                hi[k] = hi[k].max(s[k] + s[3]);
            }
        }
        // Cells of two largest radii, at most about 2²⁰ of them.
        let ext = hi - lo;
        let mut cell = 2.0 * r_max;
        let count = |c: f64| ext.map(|e| (e / c).floor() as usize + 1);
        while count(cell).iter().product::<usize>() > 1 << 20 {
            cell *= 2.0;
        }
        let d = count(cell);
        let mut set = FixedSpheres {
            base,
            spheres,
            lo,
            hi,
            cell,
            dims: [d[0], d[1], d[2]],
            start: Vec::new(),
            items: Vec::new(),
            r_max,
        };
        let cells: Vec<usize> = set.spheres.iter().map(|s| set.cell_index(s)).collect();
        let n = set.dims.iter().product::<usize>();
        let mut start = vec![0u32; n + 1];
        for &c in &cells {
            start[c + 1] += 1;
        }
        for c in 0..n {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; set.spheres.len()];
        for (k, &c) in cells.iter().enumerate() {
            items[fill[c] as usize] = k as u32;
            fill[c] += 1;
        }
        set.start = start;
        set.items = items;
        Ok(set)
    }

    /// The spheres `[x, y, z, r]`, local frame.
    pub fn spheres(&self) -> &[[f64; 4]] {
        &self.spheres
    }

    fn axis_cell(&self, x: f64, k: usize) -> usize {
        let i = ((x - self.lo[k]) / self.cell).floor();
        if i <= 0.0 {
            0
        } else {
            (i as usize).min(self.dims[k] - 1)
        }
    }

    fn cell_index(&self, s: &[f64; 4]) -> usize {
        let [i, j, k] = [0, 1, 2].map(|a| self.axis_cell(s[a], a));
        i + self.dims[0] * (j + self.dims[1] * k)
    }
}

impl Surface for FixedSpheres {
    fn contacts(&self, c: &Vec3, radius: f64, reach: f64, out: &mut Vec<WallContact>) {
        if let Some(base) = &self.base {
            base.contacts(c, radius, reach, out);
        }
        let range = radius + reach + self.r_max;
        if (0..3).any(|k| c[k] + range < self.lo[k] || c[k] - range > self.hi[k]) {
            return;
        }
        let a = [0, 1, 2].map(|k| self.axis_cell(c[k] - range, k));
        let b = [0, 1, 2].map(|k| self.axis_cell(c[k] + range, k));
        for k in a[2]..=b[2] {
            for j in a[1]..=b[1] {
                for i in a[0]..=b[0] {
                    let cell = i + self.dims[0] * (j + self.dims[1] * k);
                    for &s in &self.items[self.start[cell] as usize..self.start[cell + 1] as usize]
                    {
                        let p = self.spheres[s as usize];
                        let centre = Vec3::new(p[0], p[1], p[2]);
                        let d = c - centre;
                        let dist = d.norm();
                        let overlap = radius + p[3] - dist;
                        if overlap <= -reach {
                            continue;
                        }
                        let normal = if dist > 0.0 { d / dist } else { Vec3::z() };
                        out.push(WallContact {
                            point: centre + normal * p[3],
                            normal,
                            overlap,
                            feature: FIRST + s,
                        });
                    }
                }
            }
        }
    }

    fn bounds(&self) -> (Vec3, Vec3) {
        match &self.base {
            Some(base) => {
                let (l, h) = base.bounds();
                (self.lo.inf(&l), self.hi.sup(&h))
            }
            None => (self.lo, self.hi),
        }
    }

    fn feature_radius(&self, feature: u32) -> Option<f64> {
        if feature >= FIRST {
            self.spheres.get((feature - FIRST) as usize).map(|s| s[3])
        } else {
            self.base.as_ref().and_then(|b| b.feature_radius(feature))
        }
    }
}

/// A flat horizontal face at height `z` (local frame) that a layer of spheres covers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Face {
    /// A disc of `radius` centred on the z axis.
    Disc { radius: f64, z: f64 },
    /// A rectangle of half extents `half_x`, `half_y` centred on the z axis.
    Rect { half_x: f64, half_y: f64, z: f64 },
}

impl Face {
    fn area(&self) -> f64 {
        match *self {
            Face::Disc { radius, .. } => std::f64::consts::PI * radius * radius,
            Face::Rect { half_x, half_y, .. } => 4.0 * half_x * half_y,
        }
    }
}

/// Attempts per sphere of the random sequential addition before it gives up.
const ATTEMPTS_PER_SPHERE: usize = 20_000;

/// A layer of non-overlapping spheres of `radius` centred on `face` (half above it, half
/// below), covering the fraction `coverage` of its area with their discs, placed by random
/// sequential addition from `SplitMix64::new(seed)`: each new centre uniform on the face,
/// kept when it is at least 2 `radius` from every kept one. The jamming limit of discs is
/// 0.547 (Feder 1980), so `coverage` ≤ 0.5 is reached; a centre may lie on the face's edge.
/// The same arguments give the same layer on every machine.
pub fn layer(face: Face, radius: f64, coverage: f64, seed: u64) -> Result<Vec<[f64; 4]>, String> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    let (hx, hy, z) = match face {
        Face::Disc { radius: rd, z } => (rd, rd, z),
        Face::Rect { half_x, half_y, z } => (half_x, half_y, z),
    };
    if !(ok(radius) && ok(hx) && ok(hy) && z.is_finite()) {
        return Err("a layer of spheres needs a face and a sphere radius > 0".into());
    }
    if !(coverage > 0.0 && coverage <= 0.5) {
        return Err(format!("coverage {coverage} is outside (0, 0.5]"));
    }
    let want = (coverage * face.area() / (std::f64::consts::PI * radius * radius)).round() as usize;
    let want = want.max(1);
    // A 2-D grid of cells 2 r wide: a kept centre's neighbours are in the 3 × 3 around it.
    let cell = 2.0 * radius;
    let nx = (2.0 * hx / cell).ceil() as usize + 1;
    let ny = (2.0 * hy / cell).ceil() as usize + 1;
    if nx.saturating_mul(ny) > 1 << 24 {
        return Err(format!(
            "a layer of {want} spheres of radius {radius} m is too fine for its face"
        ));
    }
    let at = |x: f64, y: f64| {
        (
            (((x + hx) / cell).floor() as usize).min(nx - 1),
            (((y + hy) / cell).floor() as usize).min(ny - 1),
        )
    };
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
    let mut kept: Vec<[f64; 4]> = Vec::with_capacity(want);
    let mut rng = SplitMix64::new(seed);
    let mut tries = 0usize;
    let min2 = cell * cell;
    while kept.len() < want {
        if tries >= ATTEMPTS_PER_SPHERE * want {
            return Err(format!(
                "coverage {coverage} not reached: {} of {want} spheres placed after {tries} tries",
                kept.len()
            ));
        }
        tries += 1;
        let (x, y) = (rng.range(-hx, hx), rng.range(-hy, hy));
        if matches!(face, Face::Disc { .. }) && x * x + y * y > hx * hx {
            continue;
        }
        let (i, j) = at(x, y);
        let free = (i.saturating_sub(1)..=(i + 1).min(nx - 1)).all(|a| {
            (j.saturating_sub(1)..=(j + 1).min(ny - 1)).all(|b| {
                grid[a + nx * b].iter().all(|&k| {
                    let s = kept[k as usize];
                    (s[0] - x).powi(2) + (s[1] - y).powi(2) >= min2
                })
            })
        });
        if free {
            grid[i + nx * j].push(kept.len() as u32);
            kept.push([x, y, z, radius]);
        }
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_reaches_its_coverage_without_overlaps_and_is_reproducible() {
        let face = Face::Disc {
            radius: 0.02,
            z: 0.001,
        };
        let a = layer(face, 0.001, 0.5, 1).expect("layer");
        assert_eq!(a, layer(face, 0.001, 0.5, 1).expect("layer"));
        assert_ne!(a, layer(face, 0.001, 0.5, 2).expect("layer"));
        // 0.5 × π 20² / (π 1²) = 200 spheres.
        assert_eq!(a.len(), 200);
        for (k, s) in a.iter().enumerate() {
            assert!(s[0].hypot(s[1]) <= 0.02 && s[2] == 0.001 && s[3] == 0.001);
            for t in &a[k + 1..] {
                assert!((s[0] - t[0]).hypot(s[1] - t[1]) >= 0.002);
            }
        }
        assert!(layer(face, 0.001, 0.6, 1).is_err());
    }

    #[test]
    fn a_sphere_on_a_fixed_sphere_touches_it_along_the_line_of_centres() {
        let w = FixedSpheres::new(vec![[0.0, 0.0, 0.0, 0.001]], None).expect("wall");
        let mut out = Vec::new();
        // Particle of radius 1 mm at (0.6, 0, 0.8) × 1.9 mm: 0.1 mm overlap.
        let c = Vec3::new(0.6, 0.0, 0.8) * 0.0019;
        w.contacts(&c, 0.001, 0.0, &mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].overlap - 0.0001).abs() < 1e-15);
        assert!((out[0].normal - Vec3::new(0.6, 0.0, 0.8)).norm() < 1e-12);
        assert_eq!(w.feature_radius(out[0].feature), Some(0.001));
        out.clear();
        w.contacts(&(c * 2.0), 0.001, 0.0, &mut out);
        assert!(out.is_empty());
    }
}
