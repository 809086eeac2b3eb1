//! The stepping engine: state in struct-of-arrays form, neighbour lists, the two passes of
//! a step, insertion, stability guards and snapshots.
//!
//! A step is two parallel passes inside the run's rayon pool:
//! 1. over the contact pairs (i < j, Verlet list): each pair's force and torques are
//!    evaluated once and stored in a per-pair array, with its history;
//! 2. over the rigid bodies (in chunks, each owning its spheres): every sphere sums its
//!    pairs' entries in a fixed order (its `i` pairs, then its `j` pairs in pair order),
//!    adds its wall contacts, the body integrates (leapfrog; body-frame Euler for
//!    non-spherical inertia) and writes its spheres' new state.
//!
//! Reductions are maxima only, and sums run in a fixed order, so results are bit-identical
//! for any thread count (the 1-thread path runs the same chunk kernels in a plain loop).

use super::contact::{evaluate, History, Kin, PairLaw};
use super::geometry::{Vec3, WallContact};
use super::rng::{mix, SplitMix64};
use super::scene::{Region, Rolling, RunOptions, Scene, Shape, Timestep, WallSpec};
use super::shape::{clump_props, sphere_props, MassProps};
use super::snapshot::{BodySnap, Snapshot, SphereSnap};
use nalgebra::{Quaternion, UnitQuaternion};
use rayon::prelude::*;
use std::sync::Arc;

/// Why a run could not start or had to stop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    #[error("simulation unstable at step {step} (t = {time:.6e} s): {what} (bodies {bodies:?}); likely cause: {cause}")]
    Unstable {
        step: u64,
        time: f64,
        /// Stable ids (creation order, = snapshot index) of the bodies involved.
        bodies: Vec<u64>,
        what: String,
        cause: String,
    },
    #[error("could not create the worker pool: {0}")]
    Threads(String),
}

/// Counters of a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    pub steps: u64,
    pub simulated_s: f64,
    pub time_step: f64,
    pub rayleigh_time_step: f64,
    pub particles: usize,
    pub spheres: usize,
    pub neighbour_rebuilds: u64,
    pub settled: bool,
    /// Mass the factories created, kg.
    pub created_mass: f64,
    /// Mass the factories were asked for but could not place (region full), kg.
    pub unplaced_mass: f64,
}

/// Result of [`simulate`].
#[derive(Clone, Debug, PartialEq)]
pub struct SimResult {
    pub snapshot: Snapshot,
    /// Intermediate snapshots (every `RunOptions::snapshot_every`), in time order.
    pub snapshots: Vec<Snapshot>,
    pub stats: Stats,
}

/// Runs a scene to its end time (or until settled).
pub fn simulate(scene: &Scene, opts: &RunOptions) -> Result<SimResult, SimError> {
    let mut sim = Simulation::new(scene, opts)?;
    sim.run()
}

/// [`simulate`], publishing the simulated time on `clock` as it goes (for progress bars;
/// the results are the same as without it).
pub fn simulate_watched(
    scene: &Scene,
    opts: &RunOptions,
    clock: &Clock,
) -> Result<SimResult, SimError> {
    let mut sim = Simulation::new(scene, opts)?;
    sim.clock = Some(clock.clone());
    sim.run()
}

/// [`simulate_watched`], also ending when `end` (asked every millisecond of simulated
/// time) says so: the end criteria of [`super::end`].
pub fn simulate_until(
    scene: &Scene,
    opts: &RunOptions,
    clock: &Clock,
    end: &mut (dyn FnMut(&mut Simulation) -> bool + Send),
) -> Result<SimResult, SimError> {
    let mut sim = Simulation::new(scene, opts)?;
    sim.clock = Some(clock.clone());
    sim.run_until(end)
}

/// The simulated time of a running simulation, readable from another thread. The engine
/// writes it about every millisecond of simulated time: one relaxed atomic store, which
/// nothing in the step reads back.
#[derive(Clone, Debug, Default)]
pub struct Clock(Arc<std::sync::atomic::AtomicU64>);

impl Clock {
    /// Seconds simulated so far.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(std::sync::atomic::Ordering::Relaxed))
    }
    fn set(&self, t: f64) {
        self.0
            .store(t.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }
}

/// Public view of one rigid body (for tests and responses).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    pub id: u64,
    pub template: usize,
    pub position: Vec3,
    pub velocity: Vec3,
    pub angular_velocity: Vec3,
    pub angular_momentum: Vec3,
    pub orientation: UnitQuaternion<f64>,
    pub mass: f64,
    pub inertia: Vec3,
}

#[derive(Clone, Copy, Debug, Default)]
struct PairOut {
    f: [f64; 3],
    ti: [f64; 3],
    tj: [f64; 3],
}

#[derive(Clone, Copy, Debug)]
struct WallHist {
    sphere: u32,
    wall: u32,
    feature: u32,
    touched: bool,
    h: History,
}

#[derive(Clone, Debug)]
struct Body {
    id: u64,
    template: u16,
    x: Vec3,
    v: Vec3,
    q: UnitQuaternion<f64>,
    l: Vec3,
    w: Vec3,
    mass: f64,
    inertia: Vec3,
    inv_inertia: Vec3,
    /// Single sphere at the centre of mass: no orientation to track.
    point: bool,
    iso: bool,
    first: u32,
    count: u32,
    walls: Vec<WallHist>,
}

/// A run of bodies and their spheres, with its intra-block pairs `k0..k1`.
#[derive(Clone, Copy, Debug)]
struct Block {
    b0: usize,
    b1: usize,
    s0: usize,
    s1: usize,
    k0: usize,
    k1: usize,
}

#[derive(Clone, Copy, Debug)]
struct WallNow {
    rot: UnitQuaternion<f64>,
    /// Rotation matrix of `rot` and whether the pose is the identity (skip transforms).
    m: nalgebra::Matrix3<f64>,
    identity: bool,
    trans: Vec3,
    vel: Vec3,
    omega: Vec3,
    pivot: Vec3,
    moving: bool,
    material: u16,
}

#[derive(Clone, Debug)]
struct FactoryState {
    rng: SplitMix64,
    inserted: Vec<u64>,
    done: bool,
}

/// Step parameters shared by the kernels (read-only during a pass).
#[derive(Clone, Copy, Debug)]
struct StepParams {
    dt: f64,
    gravity: Vec3,
    rolling: Rolling,
    nmat: usize,
    gap: f64,
}

/// Insert every this many seconds at most (factory tick).
const INSERT_TICK: f64 = 2e-3;
/// Re-sort particles spatially every this many neighbour rebuilds.
const SORT_EVERY: u64 = 16;
/// A sphere's Verlet skin is what it travels in this many steps at its speed at the rebuild…
const SKIN_STEPS: f64 = 20.0;
/// …but at most this many largest radii.
const SKIN_CAP_RADII: f64 = 2.0;

/// A simulation in progress: build with [`Simulation::new`], advance with
/// [`Simulation::run_steps`] or [`Simulation::run`].
pub struct Simulation {
    p: StepParams,
    laws: Vec<PairLaw>,
    props: Vec<MassProps>,
    tmpl_mat: Vec<u16>,
    walls: Vec<WallSpec>,
    wall_now: Vec<WallNow>,
    scene: Scene,
    rayleigh: f64,
    cell: f64,
    skin: f64,
    r_max: f64,
    max_overlap_fraction: f64,
    max_speed: f64,
    block_spheres: usize,
    time: f64,
    steps: u64,
    bodies: Vec<Body>,
    // Sphere arrays.
    pr: Vec<[f64; 4]>,
    vel: Vec<[f64; 3]>,
    omg: Vec<[f64; 3]>,
    mbody: Vec<f64>,
    mat: Vec<u16>,
    sbody: Vec<u32>,
    off: Vec<[f64; 3]>,
    x_build: Vec<[f64; 3]>,
    /// Per sphere: its Verlet skin, set at each rebuild from its speed (see `rebuild`).
    sskin: Vec<f64>,
    wall_mask: Vec<u64>,
    // Pair arrays (CSR by i).
    pi: Vec<u32>,
    pj: Vec<u32>,
    pstart: Vec<u32>,
    pout: Vec<PairOut>,
    phist: Vec<History>,
    /// Per-pair constants R*, m* (fixed for rigid bodies; set at each rebuild).
    pk: Vec<[f64; 2]>,
    /// Per pair: index of its body pair (sphere pairs of the same two bodies share one).
    pgrp: Vec<u32>,
    /// Per body pair: sphere pairs in contact at the previous step (≥ 1 used).
    gcount: Vec<u32>,
    /// 1 where the pair is in contact this step (its `pout` entry is valid).
    pact: Vec<u8>,
    /// One-thread path: per-sphere contact force and torque sums.
    acc: Vec<[f64; 6]>,
    jstart: Vec<u32>,
    jlist: Vec<u32>,
    /// Intra-block pair ranges of each sphere (for the history carry-over).
    seg: Vec<[u32; 2]>,
    /// First cross-block pair.
    kc0: usize,
    blocks: Vec<Block>,
    need_rebuild: bool,
    rebuilds: u64,
    factories: Vec<FactoryState>,
    created_mass: f64,
    next_id: u64,
    settle_since: Option<f64>,
    settled: bool,
    /// After [`Simulation::remove_bodies`]: for each sphere now, its index in the pair
    /// arrays (`u32::MAX`: none), until the next rebuild carries the histories over.
    removed_map: Option<Vec<u32>>,
    threads: usize,
    pool: Arc<rayon::ThreadPool>,
    snapshot_every: Option<f64>,
    clock: Option<Clock>,
}

fn bad(msg: impl Into<String>) -> SimError {
    SimError::InvalidScene(msg.into())
}

fn finite_pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl Simulation {
    /// Validates the scene and sets up the state (placed particles included).
    pub fn new(scene: &Scene, opts: &RunOptions) -> Result<Simulation, SimError> {
        if opts.threads == 0 {
            return Err(bad("threads must be at least 1"));
        }
        let nmat = scene.materials.len();
        for (k, m) in scene.materials.iter().enumerate() {
            let valid = finite_pos(m.density)
                && finite_pos(m.shear_modulus)
                && m.poisson > -1.0
                && m.poisson < 0.5;
            if !valid {
                return Err(bad(format!(
                    "material {k} '{}': density and shear modulus must be positive, Poisson ratio in (−1, 0.5)",
                    m.name
                )));
            }
        }
        if !scene.gravity.iter().all(|g| g.is_finite()) {
            return Err(bad("gravity must be finite"));
        }
        // Templates.
        let mut props = Vec::new();
        let mut tmpl_mat = Vec::new();
        let mut r_min = f64::INFINITY;
        let mut r_max: f64 = 0.0;
        let mut rayleigh = f64::INFINITY;
        for (k, t) in scene.templates.iter().enumerate() {
            let m = scene.materials.get(t.material).ok_or_else(|| {
                bad(format!(
                    "template {k} '{}': no material {}",
                    t.name, t.material
                ))
            })?;
            let spheres: Vec<([f64; 3], f64)> = match &t.shape {
                Shape::Sphere { radius } => vec![([0.0; 3], *radius)],
                Shape::Clump { spheres } => spheres.clone(),
            };
            if spheres.is_empty() || spheres.len() > u32::MAX as usize / 2 {
                return Err(bad(format!(
                    "template {k} '{}': a clump needs at least one sphere",
                    t.name
                )));
            }
            for (c, r) in &spheres {
                if !finite_pos(*r) || !c.iter().all(|x| x.is_finite()) {
                    return Err(bad(format!(
                        "template {k} '{}': sphere radii must be positive and offsets finite",
                        t.name
                    )));
                }
                r_min = r_min.min(*r);
                r_max = r_max.max(*r);
                let tr = std::f64::consts::PI * r * (m.density / m.shear_modulus).sqrt()
                    / (0.1631 * m.poisson + 0.8766);
                rayleigh = rayleigh.min(tr);
            }
            props.push(match &t.shape {
                Shape::Sphere { radius } => sphere_props(*radius, m.density),
                Shape::Clump { spheres } => clump_props(spheres, m.density),
            });
            tmpl_mat.push(t.material as u16);
        }
        if nmat > u16::MAX as usize || scene.templates.len() > u16::MAX as usize {
            return Err(bad("too many materials or templates"));
        }
        for (k, w) in scene.walls.iter().enumerate() {
            if w.material >= nmat {
                return Err(bad(format!(
                    "wall {k} '{}': no material {}",
                    w.name, w.material
                )));
            }
            if !w.position.iter().all(|x| x.is_finite()) {
                return Err(bad(format!(
                    "wall {k} '{}': position must be finite",
                    w.name
                )));
            }
        }
        if scene.walls.len() > 64 {
            return Err(bad("at most 64 walls"));
        }
        // Interaction table.
        let mut laws = vec![None; nmat * nmat];
        for (k, it) in scene.interactions.iter().enumerate() {
            if it.a >= nmat || it.b >= nmat {
                return Err(bad(format!("interaction {k}: material index out of range")));
            }
            let nonneg = |x: f64| x >= 0.0 && x.is_finite();
            let valid = it.restitution > 0.0
                && it.restitution <= 1.0
                && nonneg(it.static_friction)
                && nonneg(it.rolling_friction)
                && nonneg(it.surface_energy);
            if !valid {
                return Err(bad(format!(
                    "interaction {k} ({} ~ {}): restitution in (0, 1], friction, rolling friction and surface energy ≥ 0",
                    scene.materials[it.a].name, scene.materials[it.b].name
                )));
            }
            let law = PairLaw::new(
                &scene.materials[it.a],
                &scene.materials[it.b],
                it,
                scene.contact.jkr,
            );
            laws[it.a * nmat + it.b] = Some(law);
            laws[it.b * nmat + it.a] = Some(law);
        }
        let mut needed = Vec::new();
        for a in &tmpl_mat {
            for b in &tmpl_mat {
                needed.push((*a as usize, *b as usize));
            }
            for w in &scene.walls {
                needed.push((*a as usize, w.material));
            }
        }
        let mut gap: f64 = 0.0;
        for (a, b) in needed {
            match laws[a * nmat + b] {
                None => {
                    return Err(bad(format!(
                        "no interaction given for materials '{}' ~ '{}'",
                        scene.materials[a].name, scene.materials[b].name
                    )))
                }
                Some(l) => gap = gap.max(-l.jkr_critical_overlap(r_max)),
            }
        }
        let laws: Vec<PairLaw> = laws
            .into_iter()
            .map(|l| {
                l.unwrap_or(PairLaw {
                    e_star: 0.0,
                    g_star: 0.0,
                    damp: 0.0,
                    mu: 0.0,
                    mu_r: 0.0,
                    gamma: 0.0,
                    t_over_n: 0.0,
                })
            })
            .collect();
        let rc = &scene.run;
        let dt = match rc.timestep {
            Timestep::Absolute(dt) => dt,
            Timestep::RayleighFraction(f) => {
                if !(f > 0.0 && f <= 1.0) {
                    return Err(bad("time step fraction of Rayleigh must be in (0, 1]"));
                }
                if !rayleigh.is_finite() {
                    return Err(bad(
                        "a Rayleigh time step needs at least one particle template",
                    ));
                }
                f * rayleigh
            }
        };
        if !finite_pos(dt) {
            return Err(bad("time step must be positive"));
        }
        if !(rc.end_time >= 0.0 && rc.end_time.is_finite()) {
            return Err(bad("end time must be finite and ≥ 0"));
        }
        let skin_ok = rc.skin_radii >= 0.0 && rc.skin_radii.is_finite();
        if !finite_pos(rc.cell_size_radii) || !skin_ok {
            return Err(bad("cell size must be positive and skin ≥ 0"));
        }
        if !finite_pos(rc.max_overlap_fraction) || !finite_pos(rc.max_speed) {
            return Err(bad("stability limits must be positive"));
        }
        if let Some(s) = rc.settle {
            if !(s.threshold >= 0.0 && s.window >= 0.0 && s.window.is_finite()) {
                return Err(bad("settle threshold and window must be ≥ 0"));
            }
        }
        for (k, f) in scene.factories.iter().enumerate() {
            for it in &f.items {
                if it.template >= scene.templates.len() {
                    return Err(bad(format!("factory {k}: no template {}", it.template)));
                }
                if !(it.mass >= 0.0 && it.mass.is_finite())
                    || it.rate.is_some_and(|r| !finite_pos(r))
                {
                    return Err(bad(format!(
                        "factory {k}: mass must be ≥ 0 and rate positive"
                    )));
                }
            }
            let ok = match f.region {
                Region::Box { min, max } => {
                    (0..3).all(|d| min[d].is_finite() && max[d].is_finite() && min[d] < max[d])
                }
                Region::Cylinder {
                    centre,
                    radius,
                    z_min,
                    z_max,
                } => {
                    centre.iter().all(|c| c.is_finite())
                        && finite_pos(radius)
                        && z_min.is_finite()
                        && z_max.is_finite()
                        && z_min < z_max
                }
            };
            if !ok || !f.velocity.iter().all(|v| v.is_finite()) || !f.start.is_finite() {
                return Err(bad(format!(
                    "factory {k}: region must be non-empty and finite, velocity finite"
                )));
            }
        }
        let r_min = if r_min.is_finite() { r_min } else { 1.0 };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| SimError::Threads(e.to_string()))?;
        let factories = scene
            .factories
            .iter()
            .map(|f| FactoryState {
                rng: SplitMix64::new(mix(opts.seed, f.seed)),
                inserted: vec![0; f.items.len()],
                done: f.items.is_empty(),
            })
            .collect();
        let mut sim = Simulation {
            p: StepParams {
                dt,
                gravity: Vec3::from(scene.gravity),
                rolling: scene.contact.rolling,
                nmat,
                gap: gap * 1.001,
            },
            laws,
            props,
            tmpl_mat,
            walls: scene.walls.clone(),
            wall_now: Vec::new(),
            scene: scene.clone(),
            rayleigh,
            cell: rc.cell_size_radii * r_min,
            skin: rc.skin_radii * r_min,
            r_max: r_max.max(r_min),
            max_overlap_fraction: rc.max_overlap_fraction,
            max_speed: rc.max_speed,
            block_spheres: rc.block_spheres.max(1),
            time: 0.0,
            steps: 0,
            bodies: Vec::new(),
            pr: Vec::new(),
            vel: Vec::new(),
            omg: Vec::new(),
            mbody: Vec::new(),
            mat: Vec::new(),
            sbody: Vec::new(),
            off: Vec::new(),
            x_build: Vec::new(),
            sskin: Vec::new(),
            wall_mask: Vec::new(),
            pi: Vec::new(),
            pj: Vec::new(),
            pstart: vec![0],
            pout: Vec::new(),
            phist: Vec::new(),
            pk: Vec::new(),
            pgrp: Vec::new(),
            gcount: Vec::new(),
            pact: Vec::new(),
            acc: Vec::new(),
            jstart: vec![0],
            jlist: Vec::new(),
            seg: Vec::new(),
            kc0: 0,
            blocks: Vec::new(),
            need_rebuild: true,
            rebuilds: 0,
            factories,
            created_mass: 0.0,
            next_id: 0,
            settle_since: None,
            settled: false,
            removed_map: None,
            threads: opts.threads,
            pool: Arc::new(pool),
            snapshot_every: opts.snapshot_every,
            clock: None,
        };
        for (k, pp) in scene.particles.iter().enumerate() {
            if pp.template >= sim.props.len() {
                return Err(bad(format!(
                    "placed particle {k}: no template {}",
                    pp.template
                )));
            }
            let ok = pp
                .position
                .iter()
                .chain(&pp.velocity)
                .chain(&pp.angular_velocity)
                .all(|x| x.is_finite());
            if !ok {
                return Err(bad(format!(
                    "placed particle {k}: position and velocities must be finite"
                )));
            }
            sim.add_body(
                pp.template,
                Vec3::from(pp.position),
                pp.orientation,
                Vec3::from(pp.velocity),
                Vec3::from(pp.angular_velocity),
            );
        }
        sim.update_walls();
        Ok(sim)
    }

    fn add_body(&mut self, t: usize, pos: Vec3, q_user: UnitQuaternion<f64>, v: Vec3, w: Vec3) {
        let mp = &self.props[t];
        let q = q_user * mp.principal;
        let x = pos + q_user * mp.com;
        let rot = q.to_rotation_matrix();
        let ib = nalgebra::Matrix3::from_diagonal(&mp.inertia);
        let l = rot * ib * rot.transpose() * w;
        let point = mp.spheres.len() == 1 && mp.spheres[0].0 == Vec3::zeros();
        let iso = (mp.inertia.max() - mp.inertia.min()) <= 1e-12 * mp.inertia.max();
        let first = self.pr.len() as u32;
        for (o, r) in &mp.spheres {
            let c = x + q * o;
            self.pr.push([c.x, c.y, c.z, *r]);
            let vs = v + w.cross(&(q * o));
            self.vel.push(vs.into());
            self.omg.push(w.into());
            self.mbody.push(mp.mass);
            self.mat.push(self.tmpl_mat[t]);
            self.sbody.push(self.bodies.len() as u32);
            self.off.push((*o).into());
            self.x_build.push(c.into());
            self.sskin.push(self.skin);
            self.wall_mask.push(u64::MAX);
        }
        self.bodies.push(Body {
            id: self.next_id,
            template: t as u16,
            x,
            v,
            q,
            l,
            w,
            mass: mp.mass,
            inertia: mp.inertia,
            inv_inertia: mp.inertia.map(|i| 1.0 / i),
            point,
            iso,
            first,
            count: mp.spheres.len() as u32,
            walls: Vec::new(),
        });
        self.next_id += 1;
        self.created_mass += mp.mass;
        self.need_rebuild = true;
    }

    // ----------------------------------------------------------------- accessors

    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn steps(&self) -> u64 {
        self.steps
    }
    pub fn time_step(&self) -> f64 {
        self.p.dt
    }
    /// Rayleigh time step of the smallest sphere (∞ without templates).
    pub fn rayleigh_time_step(&self) -> f64 {
        self.rayleigh
    }
    pub fn body_count(&self) -> usize {
        self.bodies.len()
    }
    pub fn neighbour_rebuilds(&self) -> u64 {
        self.rebuilds
    }
    /// (pairs in the Verlet list, pairs in contact at the last step, pairs across
    /// neighbour blocks).
    pub fn pair_counts(&self) -> (usize, usize, usize) {
        let active = self.pact.iter().filter(|&&a| a != 0).count();
        (self.pi.len(), active, self.pi.len() - self.kc0)
    }
    pub fn settled(&self) -> bool {
        self.settled
    }
    /// Mass properties of a template (body frame).
    pub fn mass_props(&self, template: usize) -> Option<&MassProps> {
        self.props.get(template)
    }
    /// Bodies in creation order.
    pub fn bodies(&self) -> Vec<BodyState> {
        let mut v: Vec<BodyState> = self
            .bodies
            .iter()
            .map(|b| BodyState {
                id: b.id,
                template: b.template as usize,
                position: b.x,
                velocity: b.v,
                angular_velocity: b.w,
                angular_momentum: b.l,
                orientation: b.q,
                mass: b.mass,
                inertia: b.inertia,
            })
            .collect();
        v.sort_by_key(|b| b.id);
        v
    }
    /// Translational plus rotational kinetic energy, J (summed in creation order).
    pub fn kinetic_energy(&self) -> f64 {
        let mut order: Vec<usize> = (0..self.bodies.len()).collect();
        order.sort_by_key(|&b| self.bodies[b].id);
        order
            .iter()
            .map(|&b| {
                let b = &self.bodies[b];
                0.5 * b.mass * b.v.norm_squared() + 0.5 * b.w.dot(&b.l)
            })
            .sum()
    }
    /// Translational kinetic energy, J (summed in creation order): the settle measure.
    pub fn translational_energy(&self) -> f64 {
        let mut order: Vec<usize> = (0..self.bodies.len()).collect();
        order.sort_by_key(|&b| self.bodies[b].id);
        order
            .iter()
            .map(|&b| 0.5 * self.bodies[b].mass * self.bodies[b].v.norm_squared())
            .sum()
    }
    fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }
    pub fn stats(&self) -> Stats {
        let unplaced = self
            .scene
            .factories
            .iter()
            .zip(&self.factories)
            .map(|(f, st)| {
                f.items
                    .iter()
                    .zip(&st.inserted)
                    .map(|(it, n)| {
                        let m = self.props[it.template].mass;
                        let want = (it.mass / m + 0.5).floor();
                        (want - *n as f64).max(0.0) * m
                    })
                    .sum::<f64>()
            })
            .sum();
        Stats {
            steps: self.steps,
            simulated_s: self.time,
            time_step: self.p.dt,
            rayleigh_time_step: self.rayleigh,
            particles: self.bodies.len(),
            spheres: self.pr.len(),
            neighbour_rebuilds: self.rebuilds,
            settled: self.settled,
            created_mass: self.created_mass,
            unplaced_mass: unplaced,
        }
    }

    /// The current state, bodies in creation order.
    pub fn snapshot(&self) -> Snapshot {
        let mut order: Vec<usize> = (0..self.bodies.len()).collect();
        order.sort_by_key(|&b| self.bodies[b].id);
        let mut spheres = Vec::with_capacity(self.pr.len());
        let mut bodies = Vec::with_capacity(order.len());
        for (k, &b) in order.iter().enumerate() {
            let body = &self.bodies[b];
            for s in body.first..body.first + body.count {
                let p = self.pr[s as usize];
                spheres.push(SphereSnap {
                    centre: [p[0], p[1], p[2]],
                    radius: p[3],
                    body: k as u32,
                });
            }
            bodies.push(BodySnap {
                position: body.x.into(),
                velocity: body.v.into(),
                angular_velocity: body.w.into(),
                mass: body.mass,
                kind: body.template,
            });
        }
        Snapshot {
            time: self.time,
            spheres,
            bodies,
        }
    }

    // ----------------------------------------------------------------- driving

    /// Advances `n` steps (stops early at the first error).
    pub fn run_steps(&mut self, n: u64) -> Result<(), SimError> {
        let pool = Arc::clone(&self.pool);
        pool.install(|| {
            for _ in 0..n {
                self.step_inner()?;
            }
            Ok(())
        })
    }

    /// Runs to the end time or until settled; returns the final state and stats.
    pub fn run(&mut self) -> Result<SimResult, SimError> {
        self.run_until(&mut |_| false)
    }

    /// Whether every factory has inserted all it will.
    pub fn factories_done(&self) -> bool {
        self.factories.iter().all(|f| f.done)
    }

    /// The bodies in storage order (not creation order; see [`Simulation::bodies`]).
    pub fn body_states(&self) -> impl Iterator<Item = BodyState> + '_ {
        self.bodies.iter().map(|b| BodyState {
            id: b.id,
            template: b.template as usize,
            position: b.x,
            velocity: b.v,
            angular_velocity: b.w,
            angular_momentum: b.l,
            orientation: b.q,
            mass: b.mass,
            inertia: b.inertia,
        })
    }

    /// Removes the bodies `doomed` selects (a sink, as LIGGGHTS deletes lost atoms) with
    /// their spheres, contacts and wall histories; returns (how many, their mass in kg).
    /// The neighbour lists are rebuilt at the next step, the other contacts' histories
    /// carried over.
    pub fn remove_bodies(&mut self, doomed: &dyn Fn(&BodyState) -> bool) -> (usize, f64) {
        let gone: Vec<bool> = self.body_states().map(|b| doomed(&b)).collect();
        if !gone.contains(&true) {
            return (0, 0.0);
        }
        let before = self.removed_map.take();
        let (mut n, mut mass) = (0, 0.0);
        let mut bodies = Vec::with_capacity(self.bodies.len());
        let mut old_of_new: Vec<u32> = Vec::with_capacity(self.pr.len());
        for (b, gone) in self.bodies.iter().zip(&gone) {
            if *gone {
                n += 1;
                mass += b.mass;
                continue;
            }
            let mut b = b.clone();
            let first = old_of_new.len() as u32;
            old_of_new.extend(b.first..b.first + b.count);
            b.first = first;
            bodies.push(b);
        }
        self.adopt(bodies, &old_of_new);
        // Two removals before a rebuild: compose, so the map still points into the pair
        // arrays of the last rebuild.
        self.removed_map = Some(match before {
            Some(m) => old_of_new
                .iter()
                .map(|&o| m.get(o as usize).copied().unwrap_or(u32::MAX))
                .collect(),
            None => old_of_new,
        });
        self.need_rebuild = true;
        (n, mass)
    }

    /// Runs to the end time, until settled, or until `end` (asked about every millisecond
    /// of simulated time, after the built-in settle check) says the run is done.
    pub fn run_until(
        &mut self,
        done: &mut (dyn FnMut(&mut Simulation) -> bool + Send),
    ) -> Result<SimResult, SimError> {
        let end = self.scene.run.end_time;
        let settle = self.scene.run.settle;
        let check = ((1e-3 / self.p.dt).round() as u64).max(1);
        let mut snapshots = Vec::new();
        let mut next_snap = self
            .snapshot_every
            .filter(|s| *s > 0.0)
            .map(|s| self.time + s);
        let pool = Arc::clone(&self.pool);
        let r = pool.install(|| {
            while self.time + 0.5 * self.p.dt < end {
                self.step_inner()?;
                if let (Some(t), Some(every)) = (next_snap, self.snapshot_every) {
                    if self.time + 0.5 * self.p.dt >= t {
                        snapshots.push(self.snapshot());
                        next_snap = Some(t + every);
                    }
                }
                if self.steps % check == 0 {
                    if let Some(c) = &self.clock {
                        c.set(self.time);
                    }
                }
                if let Some(s) = settle {
                    if self.steps % check == 0 && self.settle_check(s.threshold, s.window) {
                        break;
                    }
                }
                if self.steps % check == 0 && done(self) {
                    break;
                }
            }
            Ok(())
        });
        r?;
        Ok(SimResult {
            snapshot: self.snapshot(),
            snapshots,
            stats: self.stats(),
        })
    }

    fn settle_check(&mut self, threshold: f64, window: f64) -> bool {
        if self.factories.iter().any(|f| !f.done) {
            self.settle_since = None;
            return false;
        }
        let m = self.total_mass();
        let spec = if m > 0.0 {
            self.translational_energy() / m
        } else {
            0.0
        };
        if spec >= threshold {
            self.settle_since = None;
            return false;
        }
        let since = *self.settle_since.get_or_insert(self.time);
        if self.time - since >= window {
            self.settled = true;
        }
        self.settled
    }

    /// One step (inside the pool when called through `run_steps`/`run`).
    fn step_inner(&mut self) -> Result<(), SimError> {
        let tick = ((INSERT_TICK / self.p.dt).round() as u64).max(1);
        if self.steps % tick == 0 && self.factories.iter().any(|f| !f.done) {
            self.insert();
        }
        if self.need_rebuild {
            self.rebuild();
        }
        self.update_walls();
        self.pair_pass()?;
        self.body_pass()?;
        self.steps += 1;
        self.time = self.steps as f64 * self.p.dt;
        Ok(())
    }

    fn update_walls(&mut self) {
        let t = self.time;
        self.wall_now = self
            .walls
            .iter()
            .map(|w| {
                let q0 = w.orientation;
                let t0 = Vec3::from(w.position);
                match &w.motion {
                    None => WallNow {
                        rot: q0,
                        m: Default::default(),
                        identity: false,
                        trans: t0,
                        vel: Vec3::zeros(),
                        omega: Vec3::zeros(),
                        pivot: Vec3::zeros(),
                        moving: false,
                        material: w.material as u16,
                    },
                    Some(m) => {
                        let tau = (t - m.start).clamp(0.0, (m.end - m.start).max(0.0));
                        let active = t >= m.start && t < m.end;
                        let d = m.velocity * tau;
                        let qm = UnitQuaternion::from_scaled_axis(m.angular_velocity * tau);
                        let pivot = m.pivot + d;
                        WallNow {
                            rot: qm * q0,
                            m: Default::default(),
                            identity: false,
                            trans: qm * (t0 - m.pivot) + m.pivot + d,
                            vel: if active { m.velocity } else { Vec3::zeros() },
                            omega: if active {
                                m.angular_velocity
                            } else {
                                Vec3::zeros()
                            },
                            pivot,
                            moving: true,
                            material: w.material as u16,
                        }
                    }
                }
            })
            .map(|mut w: WallNow| {
                w.m = *w.rot.to_rotation_matrix().matrix();
                w.identity = w.rot == UnitQuaternion::identity() && w.trans == Vec3::zeros();
                w
            })
            .collect();
    }

    // ----------------------------------------------------------------- pass 1: pairs

    fn pair_pass(&mut self) -> Result<(), SimError> {
        let n = self.pi.len();
        if n == 0 {
            return Ok(());
        }
        // Sphere pairs of the same two bodies in contact together are springs and dashpots
        // in parallel between the same two masses: each is damped with m*/N (N of them in
        // contact last step), so the combined contact has the damping of its combined
        // stiffness, 2√(5/6) β √(N Sn m*), and the restitution of a single contact. With m*
        // each, the dashpots sum to N times that and the explicit damping goes unstable
        // (two parallel 5-sphere stems at 20 % of Rayleigh, e = 0.3: energy × 14).
        // (Scenes of single spheres have no such groups: nothing to count.)
        let grouped = self.gcount.len() < self.pgrp.len();
        if grouped {
            self.gcount.iter_mut().for_each(|c| *c = 0);
            for (g, &a) in self.pgrp.iter().zip(&self.pact) {
                if a != 0 {
                    self.gcount[*g as usize] += 1;
                }
            }
        }
        let ctx = PairCtx {
            grouped,
            pgrp: &self.pgrp,
            gcount: &self.gcount,
            p: self.p,
            laws: &self.laws,
            pi: &self.pi,
            pj: &self.pj,
            pr: &self.pr,
            vel: &self.vel,
            omg: &self.omg,
            pk: &self.pk,
            overlap_limit: self.max_overlap_fraction,
            mat: &self.mat,
        };
        // Tasks: each block's intra pairs (scattered into the block's sums), then chunks of
        // the cross pairs (stored). Every pair's result is independent of the tasks.
        let mut tasks = Vec::with_capacity(self.blocks.len() + 8);
        {
            let (mut h, hc) = self.phist.split_at_mut(self.kc0);
            let (mut a, ac) = self.pact.split_at_mut(self.kc0);
            let mut acc: &mut [[f64; 6]] = &mut self.acc;
            for blk in &self.blocks {
                let (hb, hr) = std::mem::take(&mut h).split_at_mut(blk.k1 - blk.k0);
                h = hr;
                let (ab, ar) = std::mem::take(&mut a).split_at_mut(blk.k1 - blk.k0);
                a = ar;
                let (sb, sr) = std::mem::take(&mut acc).split_at_mut(blk.s1 - blk.s0);
                acc = sr;
                tasks.push(PairTask::Intra {
                    k0: blk.k0,
                    s0: blk.s0,
                    acc: sb,
                    h: hb,
                    a: ab,
                });
            }
            let nc = n - self.kc0;
            let c = if self.threads == 1 {
                nc.max(1)
            } else {
                nc.div_ceil(self.threads * 2).max(512)
            };
            for (q, ((o, h), a)) in self
                .pout
                .chunks_mut(c)
                .zip(hc.chunks_mut(c))
                .zip(ac.chunks_mut(c))
                .enumerate()
            {
                tasks.push(PairTask::Cross {
                    k0: self.kc0 + q * c,
                    out: o,
                    h,
                    a,
                });
            }
        }
        let run = |t: PairTask| match t {
            PairTask::Intra { k0, s0, acc, h, a } => {
                pair_kernel(&ctx, k0, &mut Scatter { acc, s0 }, h, a)
            }
            PairTask::Cross { k0, out, h, a } => pair_kernel(&ctx, k0, &mut Store { out }, h, a),
        };
        // The first offending pair (lowest index) wins: independent of the tasks.
        let best = |a: (f64, usize), b: (f64, usize)| if b.1 < a.1 { b } else { a };
        let worst = if self.threads == 1 {
            tasks.into_iter().map(run).fold((0.0, usize::MAX), best)
        } else {
            tasks
                .into_par_iter()
                .map(run)
                .reduce(|| (0.0, usize::MAX), best)
        };
        if worst.1 != usize::MAX {
            let (i, j) = (self.pi[worst.1] as usize, self.pj[worst.1] as usize);
            let ids = vec![
                self.bodies[self.sbody[i] as usize].id,
                self.bodies[self.sbody[j] as usize].id,
            ];
            if std::env::var_os("CALIB_DEBUG_UNSTABLE").is_some() {
                self.debug_pair(worst.1);
            }
            return Err(self.unstable(
                ids,
                format!("overlap {:.1} % of the smaller radius", worst.0 * 100.0),
            ));
        }
        Ok(())
    }

    /// Diagnostic dump of pair `k` and its two bodies (env CALIB_DEBUG_UNSTABLE).
    fn debug_pair(&self, k: usize) {
        let (i, j) = (self.pi[k] as usize, self.pj[k] as usize);
        eprintln!(
            "--- unstable pair {k}: spheres {i} {j}, dt {:e}, rayleigh {:e}",
            self.p.dt, self.rayleigh
        );
        for &s in &[i, j] {
            let b = &self.bodies[self.sbody[s] as usize];
            eprintln!(
                "sphere {s}: pr {:?} vel {:?} omg {:?} mat {} mask {:x}\n  body id {} tmpl {} mass {:e} x {:?} v {:?} w {:?} inertia {:?} count {} walls {:?}",
                self.pr[s], self.vel[s], self.omg[s], self.mat[s], self.wall_mask[s],
                b.id, b.template, b.mass, b.x.as_slice(), b.v.as_slice(), b.w.as_slice(),
                b.inertia.as_slice(), b.count, b.walls
            );
        }
        eprintln!("pair hist {:?} pk {:?}", self.phist[k], self.pk[k]);
        // All pairs touching either body.
        let bi = self.sbody[i];
        let bj = self.sbody[j];
        for kk in 0..self.pi.len() {
            let (a, c) = (self.pi[kk] as usize, self.pj[kk] as usize);
            let (ba, bc) = (self.sbody[a], self.sbody[c]);
            if ba == bi || bc == bi || ba == bj || bc == bj {
                let pa = self.pr[a];
                let pc = self.pr[c];
                let d =
                    ((pa[0] - pc[0]).powi(2) + (pa[1] - pc[1]).powi(2) + (pa[2] - pc[2]).powi(2))
                        .sqrt();
                let delta = pa[3] + pc[3] - d;
                if delta > -1e-4 {
                    eprintln!(
                        "  pair {kk}: s{a}(b{} t{}) s{c}(b{} t{}) delta {:e} ({:.1} %) act {} hist {:?}",
                        self.bodies[ba as usize].id, self.bodies[ba as usize].template,
                        self.bodies[bc as usize].id, self.bodies[bc as usize].template,
                        delta, 100.0 * delta / pa[3].min(pc[3]), self.pact[kk], self.phist[kk]
                    );
                }
            }
        }
    }

    fn unstable(&self, bodies: Vec<u64>, what: String) -> SimError {
        let frac = self.p.dt / self.rayleigh;
        let cause = if frac > 0.3 {
            format!(
                "the time step is {:.0} % of the Rayleigh time step; use ≤ 20 %",
                frac * 100.0
            )
        } else if self.walls.iter().any(|w| w.motion.is_some()) {
            "a moving wall pushes particles faster than contacts can resolve, or particles were created overlapping".to_string()
        } else {
            "particles created overlapping, very soft material under high load, or an impact too fast for the time step".to_string()
        };
        SimError::Unstable {
            step: self.steps,
            time: self.time,
            bodies,
            what,
            cause,
        }
    }

    // ----------------------------------------------------------------- pass 2: bodies

    fn body_pass(&mut self) -> Result<(), SimError> {
        let nb = self.bodies.len();
        if nb == 0 {
            return Ok(());
        }
        // Split bodies and their spheres into the blocks' mutable chunks.
        let mut chunks = Vec::with_capacity(self.blocks.len());
        {
            let mut bodies: &mut [Body] = &mut self.bodies;
            let mut pr: &mut [[f64; 4]] = &mut self.pr;
            let mut vel: &mut [[f64; 3]] = &mut self.vel;
            let mut omg: &mut [[f64; 3]] = &mut self.omg;
            let mut acc: &mut [[f64; 6]] = &mut self.acc;
            for blk in &self.blocks {
                let (bc, br) = std::mem::take(&mut bodies).split_at_mut(blk.b1 - blk.b0);
                bodies = br;
                let ns = blk.s1 - blk.s0;
                let (pc, prr) = std::mem::take(&mut pr).split_at_mut(ns);
                pr = prr;
                let (vc, vr) = std::mem::take(&mut vel).split_at_mut(ns);
                vel = vr;
                let (oc, or) = std::mem::take(&mut omg).split_at_mut(ns);
                omg = or;
                let (ac, ar) = std::mem::take(&mut acc).split_at_mut(ns);
                acc = ar;
                chunks.push(BodyChunk {
                    bodies: bc,
                    pr: pc,
                    vel: vc,
                    omg: oc,
                    acc: ac,
                    s0: blk.s0,
                    b0: blk.b0,
                });
            }
        }
        let ctx = BodyCtx {
            p: self.p,
            laws: &self.laws,
            pstart: &self.pstart,
            jstart: &self.jstart,
            jlist: &self.jlist,
            pout: &self.pout,
            kc0: self.kc0,
            pact: &self.pact,
            mat: &self.mat,
            off: &self.off,
            x_build: &self.x_build,
            sskin: &self.sskin,
            wall_mask: &self.wall_mask,
            walls: &self.walls,
            wall_now: &self.wall_now,
        };
        let merge = |a: BodyReport, b: BodyReport| BodyReport {
            moved: a.moved.max(b.moved),
            bad: match (a.bad, b.bad) {
                (Some(x), Some(y)) => Some(if y.0 < x.0 { y } else { x }),
                (x, None) => x,
                (None, y) => y,
            },
            speed2: a.speed2.max(b.speed2),
            fast: if b.speed2 > a.speed2 { b.fast } else { a.fast },
        };
        let rep = if self.threads == 1 {
            chunks
                .into_iter()
                .map(|c| body_kernel(&ctx, c))
                .fold(BodyReport::default(), merge)
        } else {
            chunks
                .into_par_iter()
                .map(|c| body_kernel(&ctx, c))
                .reduce(BodyReport::default, merge)
        };
        if let Some((b, what)) = rep.bad {
            return Err(self.unstable(vec![self.bodies[b].id], what));
        }
        if rep.speed2 > self.max_speed * self.max_speed {
            let b = rep.fast;
            return Err(self.unstable(
                vec![self.bodies[b].id],
                format!(
                    "speed {:.3e} m/s above the limit {} m/s",
                    rep.speed2.sqrt(),
                    self.max_speed
                ),
            ));
        }
        if rep.moved > 1.0 {
            self.need_rebuild = true;
        }
        Ok(())
    }

    // ----------------------------------------------------------------- neighbours

    fn rebuild(&mut self) {
        self.rebuilds += 1;
        self.need_rebuild = false;
        let ns = self.pr.len();
        // Grid over the spheres' bounding box.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.pr {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let mut h = self.cell;
        let cap = (8 * ns + 4096) as f64;
        let dims_for = |h: f64| -> [usize; 3] {
            [0, 1, 2].map(|d| {
                if ns == 0 {
                    1
                } else {
                    ((hi[d] - lo[d]) / h).floor() as usize + 1
                }
            })
        };
        let mut dims = dims_for(h);
        while (dims[0] as f64) * (dims[1] as f64) * (dims[2] as f64) > cap {
            h *= 1.5;
            dims = dims_for(h);
        }
        let cell_of = |p: &[f64; 4]| -> usize {
            let c = [0, 1, 2].map(|d| (((p[d] - lo[d]) / h) as usize).min(dims[d] - 1));
            (c[2] * dims[1] + c[1]) * dims[0] + c[0]
        };
        // Periodic spatial sort of bodies along a Morton (Z-order) curve of the cells:
        // cache-friendly, and contiguous index ranges (the neighbour blocks) are compact
        // regions, so few pairs cross blocks.
        let morton_of = |p: &[f64; 4]| -> usize {
            let c = [0, 1, 2].map(|d| (((p[d] - lo[d]) / h) as usize).min(dims[d] - 1));
            morton3(c[0] as u64, c[1] as u64, c[2] as u64) as usize
        };
        // Spheres removed since the last rebuild: their pairs' indices moved.
        let removed = self.removed_map.take().map(|mut m| {
            m.resize(ns, u32::MAX);
            m
        });
        let mut old_of_new: Option<Vec<u32>> = removed.clone();
        if ns > 0 && (self.rebuilds % SORT_EVERY == 1) {
            let sorted = self.spatial_sort(&morton_of);
            old_of_new = Some(match &removed {
                Some(m) => sorted.iter().map(|&k| m[k as usize]).collect(),
                None => sorted,
            });
        }
        let ncell = dims[0] * dims[1] * dims[2];
        let mut cstart = vec![0u32; ncell + 1];
        let cells: Vec<usize> = self.pr.iter().map(cell_of).collect();
        for &c in &cells {
            cstart[c + 1] += 1;
        }
        for k in 0..ncell {
            cstart[k + 1] += cstart[k];
        }
        let mut fill = cstart.clone();
        let mut citems = vec![0u32; ns];
        for (s, &c) in cells.iter().enumerate() {
            citems[fill[c] as usize] = s as u32;
            fill[c] += 1;
        }
        // Each sphere's skin covers what it travels in about SKIN_STEPS steps at its
        // present speed, within [the scene's skin, SKIN_CAP_RADII · r_max]: a pair is a
        // candidate within r_i + r_j + (s_i + s_j)/2, and the lists are rebuilt when any
        // sphere has moved half its own skin, so no contact is missed whatever the skins.
        // Fast spheres (a falling stream) get wide skins and the packed bed narrow ones:
        // one skin for all rebuilt every few steps while anything fell fast.
        let (dt, s_lo) = (self.p.dt, self.skin);
        let s_hi = (SKIN_CAP_RADII * self.r_max).max(s_lo);
        self.sskin = self
            .vel
            .iter()
            .map(|v| {
                let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                (2.0 * SKIN_STEPS * speed * dt).clamp(s_lo, s_hi)
            })
            .collect();
        let s_max = self.sskin.iter().copied().fold(s_lo, f64::max);
        let sskin = &self.sskin;
        let gap = self.p.gap;
        let reach_extra = self.r_max + 0.5 * s_max + gap;
        let pr = &self.pr;
        let sbody = &self.sbody;
        let find = |i: usize| -> Vec<u32> {
            let a = pr[i];
            let reach = a[3] + 0.5 * sskin[i] + reach_extra;
            let mut out = Vec::new();
            let c0 = [0, 1, 2]
                .map(|d| (((a[d] - reach - lo[d]) / h).floor().max(0.0) as usize).min(dims[d] - 1));
            let c1 = [0, 1, 2]
                .map(|d| (((a[d] + reach - lo[d]) / h).floor().max(0.0) as usize).min(dims[d] - 1));
            for cz in c0[2]..=c1[2] {
                for cy in c0[1]..=c1[1] {
                    let row = (cz * dims[1] + cy) * dims[0];
                    let (s0, s1) = (
                        cstart[row + c0[0]] as usize,
                        cstart[row + c1[0] + 1] as usize,
                    );
                    for &j in &citems[s0..s1] {
                        let j = j as usize;
                        if j <= i || sbody[j] == sbody[i] {
                            continue;
                        }
                        let b = pr[j];
                        let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
                        let cut = a[3] + b[3] + 0.5 * (sskin[i] + sskin[j]) + gap;
                        if dx * dx + dy * dy + dz * dz < cut * cut {
                            out.push(j as u32);
                        }
                    }
                }
            }
            out.sort_unstable();
            out
        };
        let lists: Vec<Vec<u32>> = if self.threads == 1 {
            (0..ns).map(find).collect()
        } else {
            (0..ns)
                .into_par_iter()
                .with_min_len(256)
                .map(find)
                .collect()
        };
        // Blocks: contiguous runs of bodies (and their spheres) whose count depends only
        // on the scene size, never on the thread count. Pairs inside a block are summed by
        // scatter in the pair pass; pairs across blocks are stored and gathered.
        let nb = self.bodies.len();
        let nblocks = {
            let want = (ns / self.block_spheres).clamp(1, 16);
            1usize << (usize::BITS - 1 - want.leading_zeros())
        };
        let mut blocks: Vec<Block> = Vec::with_capacity(nblocks);
        {
            let mut b0 = 0;
            for kb in 0..nblocks {
                let target = ns * (kb + 1) / nblocks;
                let mut b1 = b0;
                while b1 < nb && (kb + 1 == nblocks || (self.bodies[b1].first as usize) < target) {
                    b1 += 1;
                }
                if b1 > b0 {
                    let s0 = self.bodies[b0].first as usize;
                    let s1 = if b1 < nb {
                        self.bodies[b1].first as usize
                    } else {
                        ns
                    };
                    blocks.push(Block {
                        b0,
                        b1,
                        s0,
                        s1,
                        k0: 0,
                        k1: 0,
                    });
                }
                b0 = b1;
            }
        }
        // Intra-block pairs block by block (ascending i, j), then cross pairs (ascending i, j).
        let total: usize = lists.iter().map(|l| l.len()).sum();
        let mut pi = Vec::with_capacity(total);
        let mut pj = Vec::with_capacity(total);
        let mut seg = vec![[0u32; 2]; ns];
        for blk in blocks.iter_mut() {
            blk.k0 = pi.len();
            for i in blk.s0..blk.s1 {
                seg[i][0] = pi.len() as u32;
                for &j in lists[i].iter().take_while(|&&j| (j as usize) < blk.s1) {
                    pi.push(i as u32);
                    pj.push(j);
                }
                seg[i][1] = pi.len() as u32;
            }
            blk.k1 = pi.len();
        }
        let kc0 = pi.len();
        let mut pstart = Vec::with_capacity(ns + 1);
        for blk in &blocks {
            for (i, list) in lists.iter().enumerate().take(blk.s1).skip(blk.s0) {
                pstart.push(pi.len() as u32);
                for &j in list.iter().skip_while(|&&j| (j as usize) < blk.s1) {
                    pi.push(i as u32);
                    pj.push(j);
                }
            }
        }
        pstart.push(pi.len() as u32);
        // Carry the contact history over (old pairs of sphere a: its intra segment, then
        // its cross range; both sorted by j).
        let old_start = std::mem::take(&mut self.pstart);
        let old_seg = std::mem::take(&mut self.seg);
        let old_j = std::mem::take(&mut self.pj);
        let old_hist = std::mem::take(&mut self.phist);
        let lookup = |oi: u32, oj: u32| -> History {
            let (a, b) = if oi < oj { (oi, oj) } else { (oj, oi) };
            let a = a as usize;
            if a + 1 >= old_start.len() || a >= old_seg.len() {
                return History::default();
            }
            for (s0, s1) in [
                (old_seg[a][0] as usize, old_seg[a][1] as usize),
                (old_start[a] as usize, old_start[a + 1] as usize),
            ] {
                if let Ok(k) = old_j[s0..s1].binary_search(&b) {
                    return old_hist[s0 + k];
                }
            }
            History::default()
        };
        let phist: Vec<History> = pi
            .iter()
            .zip(&pj)
            .map(|(&i, &j)| match &old_of_new {
                Some(m) => lookup(m[i as usize], m[j as usize]),
                None => lookup(i, j),
            })
            .collect();
        // Transposed index of the cross pairs: by j, in pair order.
        let mut jstart = vec![0u32; ns + 1];
        for &j in &pj[kc0..] {
            jstart[j as usize + 1] += 1;
        }
        for k in 0..ns {
            jstart[k + 1] += jstart[k];
        }
        let mut fill = jstart.clone();
        let mut jlist = vec![0u32; pj.len() - kc0];
        for (k, &j) in pj.iter().enumerate().skip(kc0) {
            jlist[fill[j as usize] as usize] = k as u32;
            fill[j as usize] += 1;
        }
        self.pout = vec![PairOut::default(); pi.len() - kc0];
        // Flag carried-over histories as active so the pair pass clears them if the pair
        // has separated (their `pout` entries are zero until then).
        self.pact = phist
            .iter()
            .map(|h| u8::from(*h != History::default()))
            .collect();
        self.acc = vec![[0.0; 6]; ns];
        self.pk = pi
            .iter()
            .zip(&pj)
            .map(|(&i, &j)| {
                let (ri, rj) = (self.pr[i as usize][3], self.pr[j as usize][3]);
                let (mi, mj) = (self.mbody[i as usize], self.mbody[j as usize]);
                [ri * rj / (ri + rj), mi * mj / (mi + mj)]
            })
            .collect();
        // Body-pair groups: the sphere pairs of two clumps act in parallel on the same
        // two masses (see `pair_pass`).
        {
            let mut map: std::collections::HashMap<(u32, u32), u32> =
                std::collections::HashMap::new();
            let mut next = 0u32;
            self.pgrp = pi
                .iter()
                .zip(&pj)
                .map(|(&i, &j)| {
                    let (bi, bj) = (self.sbody[i as usize], self.sbody[j as usize]);
                    let single =
                        self.bodies[bi as usize].count == 1 && self.bodies[bj as usize].count == 1;
                    let g = if single {
                        next
                    } else {
                        *map.entry((bi.min(bj), bi.max(bj))).or_insert(next)
                    };
                    if g == next {
                        next += 1;
                    }
                    g
                })
                .collect();
            self.gcount = vec![0; next as usize];
        }
        self.pi = pi;
        self.pj = pj;
        self.pstart = pstart;
        self.seg = seg;
        self.kc0 = kc0;
        self.blocks = blocks;
        self.phist = phist;
        self.jstart = jstart;
        self.jlist = jlist;
        // Wall candidates and build positions.
        let sskin = &self.sskin;
        let walls = &self.walls;
        let now = &self.wall_now;
        let mask = |s: usize| -> u64 {
            let p = pr[s];
            let c = Vec3::new(p[0], p[1], p[2]);
            let mut m = 0u64;
            let mut tmp = Vec::new();
            for (k, w) in walls.iter().enumerate() {
                let Some(wn) = now.get(k) else {
                    return u64::MAX;
                };
                if wn.moving {
                    m |= 1 << k;
                    continue;
                }
                tmp.clear();
                let local = wn.rot.inverse() * (c - wn.trans);
                w.surface.contacts(&local, p[3], sskin[s] + gap, &mut tmp);
                if !tmp.is_empty() {
                    m |= 1 << k;
                }
            }
            m
        };
        self.wall_mask = if self.threads == 1 {
            (0..ns).map(mask).collect()
        } else {
            (0..ns)
                .into_par_iter()
                .with_min_len(256)
                .map(mask)
                .collect()
        };
        self.x_build = self.pr.iter().map(|p| [p[0], p[1], p[2]]).collect();
    }

    /// Reorders bodies (and their sphere blocks) by the grid cell of their first sphere.
    /// Returns, for each new sphere index, its old index.
    fn spatial_sort(&mut self, cell_of: &dyn Fn(&[f64; 4]) -> usize) -> Vec<u32> {
        let mut order: Vec<(usize, u64, usize)> = self
            .bodies
            .iter()
            .enumerate()
            .map(|(k, b)| (cell_of(&self.pr[b.first as usize]), b.id, k))
            .collect();
        order.sort_unstable();
        let mut bodies = Vec::with_capacity(self.bodies.len());
        let mut old_of_new = Vec::with_capacity(self.pr.len());
        for &(_, _, k) in &order {
            let mut b = self.bodies[k].clone();
            let first = old_of_new.len() as u32;
            for s in b.first..b.first + b.count {
                old_of_new.push(s);
            }
            b.first = first;
            bodies.push(b);
        }
        self.adopt(bodies, &old_of_new);
        old_of_new
    }

    /// Takes `bodies` (reordered or fewer) with their spheres: sphere `k` now is sphere
    /// `old_of_new[k]` before. The rebuild's own arrays (skins, wall masks, build
    /// positions) follow too, so the state is whole until it runs.
    fn adopt(&mut self, bodies: Vec<Body>, old_of_new: &[u32]) {
        fn perm<T: Copy>(v: &[T], m: &[u32]) -> Vec<T> {
            m.iter().map(|&o| v[o as usize]).collect()
        }
        self.pr = perm(&self.pr, old_of_new);
        self.vel = perm(&self.vel, old_of_new);
        self.omg = perm(&self.omg, old_of_new);
        self.mbody = perm(&self.mbody, old_of_new);
        self.mat = perm(&self.mat, old_of_new);
        self.off = perm(&self.off, old_of_new);
        self.x_build = perm(&self.x_build, old_of_new);
        self.sskin = perm(&self.sskin, old_of_new);
        self.wall_mask = perm(&self.wall_mask, old_of_new);
        self.sbody = bodies
            .iter()
            .enumerate()
            .flat_map(|(k, b)| std::iter::repeat_n(k as u32, b.count as usize))
            .collect();
        self.bodies = bodies;
    }

    // ----------------------------------------------------------------- insertion

    fn insert(&mut self) {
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
                let m = self.props[it.template].mass;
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
                    let tpl = spec.items[k].template;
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
        for s in &sim.pr {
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
            self.add_sphere(sim.pr[s as usize]);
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
        spec: &super::scene::Factory,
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

/// Interleaves the low 21 bits of three cell coordinates (Morton / Z-order key).
fn morton3(x: u64, y: u64, z: u64) -> u64 {
    fn spread(mut v: u64) -> u64 {
        v &= 0x1f_ffff;
        v = (v | (v << 32)) & 0x1f_0000_0000_ffff;
        v = (v | (v << 16)) & 0x1f_0000_ff00_00ff;
        v = (v | (v << 8)) & 0x100f_00f0_0f00_f00f;
        v = (v | (v << 4)) & 0x10c3_0c30_c30c_30c3;
        v = (v | (v << 2)) & 0x1249_2492_4924_9249;
        v
    }
    spread(x) | (spread(y) << 1) | (spread(z) << 2)
}

struct PairCtx<'a> {
    p: StepParams,
    laws: &'a [PairLaw],
    pi: &'a [u32],
    pj: &'a [u32],
    pr: &'a [[f64; 4]],
    vel: &'a [[f64; 3]],
    omg: &'a [[f64; 3]],
    /// Per-pair constants: R*, m*.
    pk: &'a [[f64; 2]],
    /// Whether any two listed pairs share a body pair (else `gcount` is not maintained).
    grouped: bool,
    pgrp: &'a [u32],
    gcount: &'a [u32],
    overlap_limit: f64,
    mat: &'a [u16],
}

#[inline(always)]
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Pair forces for pairs `start..start+out.len()`; returns the largest overlap fraction
/// and its pair index.
enum PairTask<'a> {
    Intra {
        k0: usize,
        s0: usize,
        acc: &'a mut [[f64; 6]],
        h: &'a mut [History],
        a: &'a mut [u8],
    },
    Cross {
        k0: usize,
        out: &'a mut [PairOut],
        h: &'a mut [History],
        a: &'a mut [u8],
    },
}

/// Where a pair's force goes: the per-pair array (parallel path) or straight into the
/// spheres' sums (one-thread path, in pair order).
trait Sink {
    fn put(&mut self, k: usize, i: usize, j: usize, o: PairOut);
}

struct Store<'a> {
    out: &'a mut [PairOut],
}

impl Sink for Store<'_> {
    #[inline(always)]
    fn put(&mut self, k: usize, _i: usize, _j: usize, o: PairOut) {
        self.out[k] = o;
    }
}

struct Scatter<'a> {
    acc: &'a mut [[f64; 6]],
    s0: usize,
}

impl Sink for Scatter<'_> {
    #[inline(always)]
    fn put(&mut self, _k: usize, i: usize, j: usize, o: PairOut) {
        let a = &mut self.acc[i - self.s0];
        for d in 0..3 {
            a[d] += o.f[d];
            a[d + 3] += o.ti[d];
        }
        let b = &mut self.acc[j - self.s0];
        for d in 0..3 {
            b[d] -= o.f[d];
            b[d + 3] += o.tj[d];
        }
    }
}

fn pair_kernel<S: Sink>(
    ctx: &PairCtx,
    start: usize,
    sink: &mut S,
    hist: &mut [History],
    act: &mut [u8],
) -> (f64, usize) {
    let mut worst = (0.0f64, usize::MAX);
    let gap = ctx.p.gap;
    for (k, (h, ac)) in hist.iter_mut().zip(act.iter_mut()).enumerate() {
        let kk = start + k;
        let i = ctx.pi[kk] as usize;
        let j = ctx.pj[kk] as usize;
        let a = ctx.pr[i];
        let b = ctx.pr[j];
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let rs = a[3] + b[3];
        if d2 >= (rs + gap) * (rs + gap) || d2 == 0.0 {
            // Only a pair active last step can hold history (see `rebuild`): one byte read
            // instead of the whole history for the many listed pairs not in contact.
            if *ac != 0 {
                *h = History::default();
                *ac = 0;
            }
            continue;
        }
        let dist = d2.sqrt();
        let inv = 1.0 / dist;
        let n = [d[0] * inv, d[1] * inv, d[2] * inv];
        let delta = rs - dist;
        if delta > ctx.overlap_limit * a[3].min(b[3]) && worst.1 == usize::MAX {
            worst = (delta / a[3].min(b[3]), kk);
        }
        let li = a[3] - 0.5 * delta;
        let lj = b[3] - 0.5 * delta;
        let wi = ctx.omg[i];
        let wj = ctx.omg[j];
        let wsum = [
            li * wi[0] + lj * wj[0],
            li * wi[1] + lj * wj[1],
            li * wi[2] + lj * wj[2],
        ];
        let wxn = cross(&wsum, &n);
        let vi = ctx.vel[i];
        let vj = ctx.vel[j];
        let vrel = [
            vi[0] - vj[0] + wxn[0],
            vi[1] - vj[1] + wxn[1],
            vi[2] - vj[2] + wxn[2],
        ];
        let kin = Kin {
            n,
            delta,
            vrel,
            wrel: [wi[0] - wj[0], wi[1] - wj[1], wi[2] - wj[2]],
            r_eff: ctx.pk[kk][0],
            m_eff: if ctx.grouped {
                ctx.pk[kk][1] / ctx.gcount[ctx.pgrp[kk] as usize].max(1) as f64
            } else {
                ctx.pk[kk][1]
            },
        };
        let law = &ctx.laws[ctx.mat[i] as usize * ctx.p.nmat + ctx.mat[j] as usize];
        let (f, tr) = evaluate(law, ctx.p.rolling, &kin, h, ctx.p.dt);
        if !(delta > 0.0 || h.bonded) {
            *ac = 0;
            continue;
        }
        *ac = 1;
        let nxf = cross(&n, &f);
        let o = PairOut {
            f,
            ti: [
                li * nxf[0] + tr[0],
                li * nxf[1] + tr[1],
                li * nxf[2] + tr[2],
            ],
            tj: [
                lj * nxf[0] - tr[0],
                lj * nxf[1] - tr[1],
                lj * nxf[2] - tr[2],
            ],
        };
        sink.put(k, i, j, o);
    }
    worst
}

struct BodyCtx<'a> {
    p: StepParams,
    laws: &'a [PairLaw],
    pstart: &'a [u32],
    jstart: &'a [u32],
    jlist: &'a [u32],
    pout: &'a [PairOut],
    kc0: usize,
    pact: &'a [u8],
    mat: &'a [u16],
    off: &'a [[f64; 3]],
    x_build: &'a [[f64; 3]],
    sskin: &'a [f64],
    wall_mask: &'a [u64],
    walls: &'a [WallSpec],
    wall_now: &'a [WallNow],
}

struct BodyChunk<'a> {
    bodies: &'a mut [Body],
    pr: &'a mut [[f64; 4]],
    vel: &'a mut [[f64; 3]],
    omg: &'a mut [[f64; 3]],
    /// Intra-block contact sums scattered by the pair pass (read and cleared here).
    acc: &'a mut [[f64; 6]],
    s0: usize,
    b0: usize,
}

#[derive(Clone, Debug, Default)]
struct BodyReport {
    /// Largest (displacement since the rebuild / half the sphere's skin)²: > 1 → rebuild.
    moved: f64,
    /// First (lowest index) body with a non-finite state, and what.
    bad: Option<(usize, String)>,
    speed2: f64,
    fast: usize,
}

/// Sum of sphere `s`'s contact forces and torques from the per-pair array.
#[inline(always)]
fn gather(ctx: &BodyCtx, s: usize, mut fs: [f64; 3], mut ts: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    for &k in &ctx.jlist[ctx.jstart[s] as usize..ctx.jstart[s + 1] as usize] {
        if ctx.pact[k as usize] == 0 {
            continue;
        }
        let o = &ctx.pout[k as usize - ctx.kc0];
        for d in 0..3 {
            fs[d] -= o.f[d];
            ts[d] += o.tj[d];
        }
    }
    for k in ctx.pstart[s] as usize..ctx.pstart[s + 1] as usize {
        if ctx.pact[k] == 0 {
            continue;
        }
        let o = &ctx.pout[k - ctx.kc0];
        for d in 0..3 {
            fs[d] += o.f[d];
            ts[d] += o.ti[d];
        }
    }
    (fs, ts)
}

fn body_kernel(ctx: &BodyCtx, c: BodyChunk) -> BodyReport {
    let mut rep = BodyReport::default();
    let dt = ctx.p.dt;
    let mut wc: Vec<WallContact> = Vec::new();
    let first_body_sphere = c.s0;
    for (kb, body) in c.bodies.iter_mut().enumerate() {
        let bidx = c.b0 + kb;
        let mut f = ctx.p.gravity * body.mass;
        let mut t = Vec3::zeros();
        // The body's wall contacts act in parallel on its mass (a clump lying on a floor,
        // or on a container cap that coincides with a table plane): each is damped with
        // m/N, N the wall contacts held from the last step (see `pair_pass`).
        let wall_m_eff = body.mass / body.walls.len().max(1) as f64;
        for s in body.first as usize..(body.first + body.count) as usize {
            let ls = s - first_body_sphere;
            // Intra-block pairs were summed in pair order by the pair pass; add the
            // cross-block pairs in pair order (those where s is j have i < s, so they come
            // first). The order depends on the blocks only, never on the threads.
            let a = std::mem::take(&mut c.acc[ls]);
            let (mut fs, mut ts) = gather(ctx, s, [a[0], a[1], a[2]], [a[3], a[4], a[5]]);
            let mask = ctx.wall_mask[s];
            if mask != 0 && !ctx.walls.is_empty() {
                wall_forces(
                    ctx,
                    body,
                    s,
                    (c.pr[ls], c.vel[ls], c.omg[ls]),
                    mask,
                    wall_m_eff,
                    &mut wc,
                    &mut fs,
                    &mut ts,
                );
            }
            let fsv = Vec3::from(fs);
            f += fsv;
            t += Vec3::from(ts);
            if !body.point {
                let p = c.pr[ls];
                let r = Vec3::new(p[0], p[1], p[2]) - body.x;
                t += r.cross(&fsv);
            }
        }
        // Integrate (leapfrog).
        body.v += f * (dt / body.mass);
        body.x += body.v * dt;
        body.l += t * dt;
        if body.point || body.iso {
            body.w = body.l * body.inv_inertia.x;
            if !body.point {
                body.q = UnitQuaternion::from_scaled_axis(body.w * dt) * body.q;
                body.q.renormalize_fast();
            }
        } else {
            // Implicit midpoint for the orientation with L fixed over the step.
            let omega_at = |q: &UnitQuaternion<f64>| -> Vec3 {
                let lb = q.inverse() * body.l;
                q * lb.component_mul(&body.inv_inertia)
            };
            let w0 = omega_at(&body.q);
            let mut q_new = UnitQuaternion::from_scaled_axis(w0 * dt) * body.q;
            for _ in 0..3 {
                let q_mid = body.q.nlerp(&q_new, 0.5);
                let wm = omega_at(&q_mid);
                q_new = UnitQuaternion::from_scaled_axis(wm * dt) * body.q;
            }
            body.q = q_new;
            body.q.renormalize_fast();
            body.w = omega_at(&body.q);
        }
        let sp2 = body.v.norm_squared();
        // NaN and ±∞ propagate through the sum: one test instead of nine.
        let ok = (body.x.sum() + body.v.sum() + body.l.sum()).is_finite();
        // Spheres follow. The contact law sees velocities extrapolated to the next force
        // time, v(t+dt) ≈ v(t+dt/2) + a dt/2, not the leapfrog half-step ones: this removes
        // the half-step lag of the damping (restitution error 4 % → < 1 % at e = 0.2).
        let vp = body.v + f * (0.5 * dt / body.mass);
        let wp = if body.point || body.iso {
            (body.l + t * (0.5 * dt)) * body.inv_inertia.x
        } else {
            let half = body.q.inverse() * (t * (0.5 * dt));
            body.w + body.q * half.component_mul(&body.inv_inertia)
        };
        for s in body.first as usize..(body.first + body.count) as usize {
            let ls = s - first_body_sphere;
            let (x, v) = if body.point {
                (body.x, vp)
            } else {
                let r = body.q * Vec3::from(ctx.off[s]);
                (body.x + r, vp + wp.cross(&r))
            };
            let radius = c.pr[ls][3];
            c.pr[ls] = [x.x, x.y, x.z, radius];
            c.vel[ls] = v.into();
            c.omg[ls] = wp.into();
            let xb = ctx.x_build[s];
            let d2 = (x.x - xb[0]).powi(2) + (x.y - xb[1]).powi(2) + (x.z - xb[2]).powi(2);
            let half = 0.5 * ctx.sskin[s];
            rep.moved = rep.moved.max(d2 / (half * half));
        }
        if !ok && rep.bad.is_none() {
            rep.bad = Some((
                bidx,
                "non-finite position, velocity or angular momentum".to_string(),
            ));
        }
        if sp2 > rep.speed2 {
            rep.speed2 = sp2;
            rep.fast = bidx;
        }
    }
    rep
}

#[allow(clippy::too_many_arguments)]
fn wall_forces(
    ctx: &BodyCtx,
    body: &mut Body,
    s: usize,
    (p, v, w): ([f64; 4], [f64; 3], [f64; 3]),
    mask: u64,
    m_eff: f64,
    wc: &mut Vec<WallContact>,
    fs: &mut [f64; 3],
    ts: &mut [f64; 3],
) {
    let c = Vec3::new(p[0], p[1], p[2]);
    let r = p[3];
    let local_s = (s - body.first as usize) as u32;
    let had = !body.walls.is_empty();
    for h in body.walls.iter_mut().filter(|h| h.sphere == local_s) {
        h.touched = false;
    }
    for (k, (wall, now)) in ctx.walls.iter().zip(ctx.wall_now).enumerate() {
        if mask & (1 << k) == 0 {
            continue;
        }
        wc.clear();
        let local = if now.identity {
            c
        } else {
            now.m.tr_mul(&(c - now.trans))
        };
        wall.surface.contacts(&local, r, ctx.p.gap, wc);
        for contact in wc.iter() {
            // Wall → sphere.
            let nw = if now.identity {
                contact.normal
            } else {
                now.m * contact.normal
            };
            let n = -nw;
            let delta = contact.overlap;
            let lever = r - 0.5 * delta;
            let arm = n * lever;
            let wv = Vec3::from(w);
            let vc = Vec3::from(v) + wv.cross(&arm);
            let pw = c + arm;
            let vwall = if now.moving {
                now.vel + now.omega.cross(&(pw - now.pivot))
            } else {
                Vec3::zeros()
            };
            let law = &ctx.laws[ctx.mat[s] as usize * ctx.p.nmat + now.material as usize];
            let key = (local_s, k as u32, contact.feature);
            let pos = body
                .walls
                .iter()
                .position(|h| (h.sphere, h.wall, h.feature) == key);
            let mut hist = pos.map(|i| body.walls[i].h).unwrap_or_default();
            let kin = Kin {
                n: n.into(),
                delta,
                vrel: (vc - vwall).into(),
                wrel: (wv - now.omega).into(),
                r_eff: r,
                m_eff,
            };
            let (f, tr) = evaluate(law, ctx.p.rolling, &kin, &mut hist, ctx.p.dt);
            let fv = Vec3::from(f);
            let tq = arm.cross(&fv) + Vec3::from(tr);
            for d in 0..3 {
                fs[d] += f[d];
                ts[d] += tq[d];
            }
            let active = hist != History::default() || delta > 0.0;
            match pos {
                Some(i) => {
                    body.walls[i].h = hist;
                    body.walls[i].touched = active;
                }
                None if active => body.walls.push(WallHist {
                    sphere: key.0,
                    wall: key.1,
                    feature: key.2,
                    touched: true,
                    h: hist,
                }),
                None => {}
            }
        }
    }
    if had {
        body.walls.retain(|h| h.sphere != local_s || h.touched);
    }
}

#[cfg(test)]
mod tests {
    use super::morton3;
    #[test]
    fn morton_interleaves_bits() {
        assert_eq!(morton3(1, 0, 0), 1);
        assert_eq!(morton3(0, 1, 0), 2);
        assert_eq!(morton3(0, 0, 1), 4);
        assert_eq!(morton3(3, 0, 0), 9);
        assert_eq!(morton3(0x1f_ffff, 0x1f_ffff, 0x1f_ffff), (1u64 << 63) - 1);
    }
}
