//! Insertion: factories create what their rates make due, at random free poses.

use super::*;
use nalgebra::Quaternion;

impl Simulation {
    // ----------------------------------------------------------------- insertion

    /// The (mean) particle mass of a factory item, kg.
    pub(super) fn item_mass(&self, it: &super::super::scene::FactoryItem) -> f64 {
        if it.classes.is_empty() {
            return self.props[it.template].mass;
        }
        let mut prev = 0.0;
        let mut m = 0.0;
        for (t, cum) in &it.classes {
            m += (cum - prev) * self.props[*t].mass;
            prev = *cum;
        }
        m
    }

    pub(super) fn insert(&mut self) {
        let t = self.time;
        for fi in 0..self.factories.len() {
            let spec = self.scene.factories[fi].clone();
            if self.factories[fi].done || t + 0.5 * self.p.dt < spec.start {
                continue;
            }
            // Particles due per item by now, and in total.
            let mut missing: Vec<u64> = Vec::new();
            let mut all_done = true;
            for (k, it) in spec.items.iter().enumerate() {
                let m = self.item_mass(it);
                let total = (it.mass / m + 0.5).floor() as u64;
                let due_mass = match it.rate {
                    None => it.mass,
                    Some(r) => (r * (t - spec.start + INSERT_TICK)).min(it.mass),
                };
                let due = ((due_mass / m + 0.5).floor() as u64).min(total);
                let have = self.factories[fi].inserted[k];
                missing.push(due.saturating_sub(have));
                if have < total {
                    all_done = false;
                }
            }
            if all_done {
                self.factories[fi].done = true;
                continue;
            }
            let mut placer = Placer::new(self, &spec.region);
            let mut rng = self.factories[fi].rng.clone();
            // Round robin over items so templates mix.
            let mut blocked = vec![false; missing.len()];
            loop {
                let mut any = false;
                for k in 0..missing.len() {
                    if missing[k] == 0 || blocked[k] {
                        continue;
                    }
                    any = true;
                    let tpl = draw_class(&spec.items[k], &mut rng);
                    match placer.place(self, tpl, &spec, &mut rng) {
                        Some((pos, q)) => {
                            let v = Vec3::from(spec.velocity);
                            self.add_body(tpl, pos, q, v, Vec3::zeros());
                            let b = self.bodies.len() - 1;
                            placer.add_body(self, b);
                            missing[k] -= 1;
                            self.factories[fi].inserted[k] += 1;
                        }
                        None => blocked[k] = true,
                    }
                }
                if !any {
                    break;
                }
            }
            self.factories[fi].rng = rng;
        }
    }
}

/// Dense grid over a factory region for overlap checks at insertion.
struct Placer {
    lo: Vec3,
    h: f64,
    dims: [usize; 3],
    cells: Vec<Vec<[f64; 4]>>,
    region: Region,
}

impl Placer {
    fn new(sim: &Simulation, region: &Region) -> Placer {
        let (lo, hi) = region.bounds();
        let (lo, hi) = (Vec3::from(lo), Vec3::from(hi));
        let pad = Vec3::repeat(2.0 * sim.r_max);
        let lo = lo - pad;
        let hi = hi + pad;
        let mut h = 2.0 * sim.r_max;
        let dims_for = |h: f64| [0, 1, 2].map(|d| ((hi[d] - lo[d]) / h).floor() as usize + 1);
        let mut dims = dims_for(h);
        while dims.iter().map(|&d| d as f64).product::<f64>() > 4.0e6 {
            h *= 1.5;
            dims = dims_for(h);
        }
        let mut p = Placer {
            lo,
            h,
            dims,
            cells: vec![Vec::new(); dims[0] * dims[1] * dims[2]],
            region: *region,
        };
        for s in &sim.sph.pos_r {
            p.add_sphere(*s);
        }
        p
    }
    fn cell(&self, c: &Vec3) -> Option<[usize; 3]> {
        let mut out = [0; 3];
        for d in 0..3 {
            let x = ((c[d] - self.lo[d]) / self.h).floor();
            if x < 0.0 || x >= self.dims[d] as f64 {
                return None;
            }
            out[d] = x as usize;
        }
        Some(out)
    }
    fn add_sphere(&mut self, s: [f64; 4]) {
        if let Some(c) = self.cell(&Vec3::new(s[0], s[1], s[2])) {
            let k = (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0];
            self.cells[k].push(s);
        }
    }
    fn add_body(&mut self, sim: &Simulation, b: usize) {
        let body = &sim.bodies[b];
        for s in body.first..body.first + body.count {
            self.add_sphere(sim.sph.pos_r[s as usize]);
        }
    }
    fn free(&self, c: &Vec3, r: f64) -> bool {
        let Some(k) = self.cell(c) else { return true };
        for cz in k[2].saturating_sub(1)..=(k[2] + 1).min(self.dims[2] - 1) {
            for cy in k[1].saturating_sub(1)..=(k[1] + 1).min(self.dims[1] - 1) {
                for cx in k[0].saturating_sub(1)..=(k[0] + 1).min(self.dims[0] - 1) {
                    for s in &self.cells[(cz * self.dims[1] + cy) * self.dims[0] + cx] {
                        let d2 = (s[0] - c.x).powi(2) + (s[1] - c.y).powi(2) + (s[2] - c.z).powi(2);
                        if d2 < (s[3] + r) * (s[3] + r) {
                            return false;
                        }
                    }
                }
            }
        }
        true
    }
    fn inside(&self, c: &Vec3, r: f64) -> bool {
        self.region.contains_sphere([c.x, c.y, c.z], r)
    }
    fn sample(&self, rng: &mut SplitMix64, shrink: f64) -> Vec3 {
        match self.region {
            Region::Box { min, max } => {
                let f = |d: usize, rng: &mut SplitMix64| {
                    let (a, b) = (min[d] + shrink, max[d] - shrink);
                    if a < b {
                        rng.range(a, b)
                    } else {
                        0.5 * (min[d] + max[d])
                    }
                };
                let x = f(0, rng);
                let y = f(1, rng);
                let z = f(2, rng);
                Vec3::new(x, y, z)
            }
            Region::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => {
                let rr = (radius - shrink).max(0.0);
                let rad = rr * rng.next_f64().sqrt();
                let th = 2.0 * std::f64::consts::PI * rng.next_f64();
                let (a, b) = (z_min + shrink, z_max - shrink);
                let z = if a < b {
                    rng.range(a, b)
                } else {
                    0.5 * (z_min + z_max)
                };
                Vec3::new(centre[0] + rad * th.cos(), centre[1] + rad * th.sin(), z)
            }
        }
    }
    /// Finds a free pose for a template: (template-origin position, orientation).
    fn place(
        &self,
        sim: &Simulation,
        tpl: usize,
        spec: &crate::dem::scene::Factory,
        rng: &mut SplitMix64,
    ) -> Option<(Vec3, UnitQuaternion<f64>)> {
        let mp = &sim.props[tpl];
        let rmin = mp.spheres.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        let mut tmp: Vec<WallContact> = Vec::new();
        for _ in 0..spec.max_attempts.max(1) {
            let com = self.sample(rng, rmin);
            let q_user = if spec.random_orientation && mp.spheres.len() > 1 {
                let (u1, u2, u3) = (rng.next_f64(), rng.next_f64(), rng.next_f64());
                let tau = 2.0 * std::f64::consts::PI;
                UnitQuaternion::from_quaternion(Quaternion::new(
                    u1.sqrt() * (tau * u3).cos(),
                    (1.0 - u1).sqrt() * (tau * u2).sin(),
                    (1.0 - u1).sqrt() * (tau * u2).cos(),
                    u1.sqrt() * (tau * u3).sin(),
                ))
            } else {
                UnitQuaternion::identity()
            };
            let q = q_user * mp.principal;
            let ok = mp.spheres.iter().all(|(o, r)| {
                let c = com + q * o;
                if !self.inside(&c, *r) || !self.free(&c, *r) {
                    return false;
                }
                sim.walls.iter().zip(&sim.wall_now).all(|(w, wn)| {
                    tmp.clear();
                    let local = wn.rot.inverse() * (c - wn.trans);
                    w.surface.contacts(&local, *r, 0.0, &mut tmp);
                    tmp.iter().all(|wc| wc.overlap <= 0.0)
                })
            });
            if ok {
                // Template origin such that the COM lands at `com`.
                return Some((com - q_user * mp.com, q_user));
            }
        }
        None
    }
}

/// The template of the next particle of an item: a class drawn by its number fraction.
fn draw_class(it: &super::super::scene::FactoryItem, rng: &mut SplitMix64) -> usize {
    if it.classes.is_empty() {
        return it.template;
    }
    let u = rng.next_f64();
    it.classes
        .iter()
        .find(|(_, cum)| u < *cum)
        .or(it.classes.last())
        .map_or(it.template, |(t, _)| *t)
}
