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

mod body_lanes;
mod checkpoint;
mod insert;
mod kernels;
mod lanes;
mod neighbours;

pub use lanes::Kernel;
pub use neighbours::CellIndex;

use super::contact::{History, PairLaw};
use super::geometry::{Vec3, WallContact};
use super::rng::{mix, SplitMix64};
use super::scene::{Checked, Region, Rolling, RunOptions, Scene, WallSpec};
use super::shape::MassProps;
use super::snapshot::{BodySnap, Snapshot, SphereSnap};
use kernels::{
    body_kernel, BodyChunk, BodyCtx, BodyReport, Near, PairCtx, PairOut, PairTask, Rot, Scatter,
    Sink, Sums, MOVED, MOVED_NEAR,
};
use nalgebra::UnitQuaternion;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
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
    #[error("cannot continue from the checkpoint: {0}")]
    Checkpoint(String),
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
    sim.watch(clock);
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

/// Sphere state, struct of arrays, indexed by sphere; a body's spheres are contiguous
/// (`Body::first .. first + count`).
#[derive(Clone, Debug, Default)]
struct Spheres {
    /// Centre and radius `[x, y, z, r]`.
    pos_r: Vec<[f64; 4]>,
    /// Velocity and angular velocity, extrapolated to the force time (see `body_kernel`).
    vel: Vec<[f64; 3]>,
    omega: Vec<[f64; 3]>,
    /// Mass of the sphere's body.
    body_mass: Vec<f64>,
    /// Rolling compliance of the sphere's body, N / I_min: its contacts of the last step
    /// (at least one) over its smallest principal moment (`contact::rolling_coefficient`).
    roll_c: Vec<f64>,
    material: Vec<u16>,
    /// Index of the sphere's body in `Simulation::bodies`.
    body: Vec<u32>,
    /// Offset from the body's centre of mass, body (principal) frame.
    offset: Vec<[f64; 3]>,
    /// Centre at the last neighbour rebuild.
    at_build: Vec<[f64; 3]>,
    /// Centre when the near list was made (`build_near`).
    at_near: Vec<[f64; 3]>,
    /// Verlet skin, set at each rebuild from the sphere's speed (see `rebuild`).
    skin: Vec<f64>,
    /// Walls that may touch the sphere until the next rebuild (bit k = wall k).
    wall_mask: Vec<u64>,
}

/// The Verlet pair list (i < j, different bodies): intra-block pairs block by block, then
/// the cross-block pairs from `cross0` on (CSR by i), with their per-pair state.
#[derive(Debug)]
struct Pairs {
    i: Vec<u32>,
    j: Vec<u32>,
    /// Per sphere i: its cross-block pairs `cross_start[i] .. cross_start[i + 1]`.
    cross_start: Vec<u32>,
    /// Per cross-block pair (index − `cross0`): force and torques of this step.
    out: Vec<PairOut>,
    /// Per intra-block pair, with more than one thread: the forces of the block's pieces
    /// after its first (see `pair_pass`).
    intra_out: Vec<PairOut>,
    hist: Vec<History>,
    /// Per-pair constants R*, m* (fixed for rigid bodies; set at each rebuild).
    consts: Vec<[f64; 2]>,
    /// Per pair: index of its body pair (sphere pairs of the same two bodies share one).
    group: Vec<u32>,
    /// Per body pair: sphere pairs in contact at the previous step (≥ 1 used).
    group_count: Vec<u32>,
    /// Per body pair: sphere pairs in contact this step, counted by the pair kernel (an
    /// integer sum: the same whatever the order of the tasks).
    group_next: Vec<AtomicU32>,
    /// 1 where the pair is in contact this step (its `out` entry is valid).
    active: Vec<u8>,
    /// Transposed index of the cross-block pairs: those of sphere j are
    /// `jlist[jstart[j] .. jstart[j + 1]]`, in pair order.
    jstart: Vec<u32>,
    jlist: Vec<u32>,
    /// Intra-block pair range of each sphere (for the history carry-over).
    intra: Vec<[u32; 2]>,
    /// First cross-block pair.
    cross0: usize,
    blocks: Vec<Block>,
    /// The near list (`kernels::Near`): listed pairs within the near skin, their spheres.
    near_k: Vec<u32>,
    near_i: Vec<u32>,
    near_j: Vec<u32>,
}

impl Default for Pairs {
    fn default() -> Pairs {
        Pairs {
            i: Vec::new(),
            j: Vec::new(),
            cross_start: vec![0],
            out: Vec::new(),
            intra_out: Vec::new(),
            hist: Vec::new(),
            consts: Vec::new(),
            group: Vec::new(),
            group_count: Vec::new(),
            group_next: Vec::new(),
            active: Vec::new(),
            jstart: vec![0],
            jlist: Vec::new(),
            intra: Vec::new(),
            cross0: 0,
            blocks: Vec::new(),
            near_k: Vec::new(),
            near_i: Vec::new(),
            near_j: Vec::new(),
        }
    }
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
    /// dt / mass and (dt / 2) / mass (the step is fixed: the same divisions every step).
    dt_m: f64,
    half_dt_m: f64,
    inertia: Vec3,
    inv_inertia: Vec3,
    rot: Rot,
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

/// A block's intra pairs for the pair pass: the block, its pairs' histories and activity,
/// its spheres' sums and its pairs' force slots.
type BlockPairs<'a> = (
    Block,
    &'a mut [History],
    &'a mut [u8],
    &'a mut [Sums],
    &'a mut [PairOut],
);

/// Splits the intra-block pair arrays and the sphere sums by block.
#[allow(clippy::type_complexity)]
fn split3<'a>(
    blocks: &[Block],
    mut h: &'a mut [History],
    mut a: &'a mut [u8],
    mut acc: &'a mut [Sums],
) -> Vec<(&'a mut [History], (&'a mut [u8], &'a mut [Sums]))> {
    let mut v = Vec::with_capacity(blocks.len());
    for blk in blocks {
        let (hb, hr) = std::mem::take(&mut h).split_at_mut(blk.k1 - blk.k0);
        h = hr;
        let (ab, ar) = std::mem::take(&mut a).split_at_mut(blk.k1 - blk.k0);
        a = ar;
        let (sb, sr) = std::mem::take(&mut acc).split_at_mut(blk.s1 - blk.s0);
        acc = sr;
        v.push((hb, (ab, sb)));
    }
    v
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
/// The near list's skin, in smallest radii (`build_near`): 0.08–0.25 gave the same CPU
/// time within the noise on the 2 000- and 10 000-sphere pours.
const NEAR_SKIN_RADII: f64 = 0.15;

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
    sph: Spheres,
    pairs: Pairs,
    /// Per-sphere contact force and torque sums of the intra-block pairs (scattered by the
    /// pair pass, read and cleared by the body pass).
    acc: Vec<Sums>,
    need_rebuild: bool,
    /// The near list is to be made again before the next pair pass (`build_near`).
    need_near: bool,
    /// Its skin: a listed pair is near within r_i + r_j + gap + this.
    near_skin: f64,
    rebuilds: u64,
    /// The body pass's chunks (`cut_bodies`) and the (rebuilds, bodies, spheres) they were
    /// cut for.
    #[allow(clippy::type_complexity)]
    body_cuts: (
        Option<(u64, usize, usize)>,
        Vec<(usize, usize, usize, usize)>,
    ),
    /// Wall seconds spent in the neighbour rebuild, the pair pass and the body pass (for
    /// `calib bench`; read nowhere in the step).
    pass_s: [f64; 3],
    factories: Vec<FactoryState>,
    created_mass: f64,
    next_id: u64,
    settle_since: Option<f64>,
    settled: bool,
    /// After [`Simulation::remove_bodies`]: for each sphere now, its index in the pair
    /// arrays (`u32::MAX`: none), until the next rebuild carries the histories over.
    removed_map: Option<Vec<u32>>,
    threads: usize,
    /// The pair kernel (scalar or vector lanes: the same bits).
    kernel: Kernel,
    cells: CellIndex,
    pool: Arc<rayon::ThreadPool>,
    snapshot_every: Option<f64>,
    /// The snapshots [`Simulation::run_until`] has kept so far, and when the next is due.
    snaps: Vec<Snapshot>,
    next_snap: Option<f64>,
    /// Made from a checkpoint and not yet run on: `run_until` goes on with the
    /// checkpoint's snapshots instead of starting its own.
    resumed: bool,
    /// The scene's fingerprint, for checkpoints (made at the first).
    fingerprint: std::sync::OnceLock<[u8; 32]>,
    clock: Option<Clock>,
}

impl Simulation {
    /// Validates the scene and sets up the state (placed particles included).
    pub fn new(scene: &Scene, opts: &RunOptions) -> Result<Simulation, SimError> {
        if opts.threads == 0 {
            return Err(SimError::InvalidScene("threads must be at least 1".into()));
        }
        let c: Checked = scene.check()?;
        let (r_min, dt) = (c.r_min, c.dt);
        let rc = &scene.run;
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
                nmat: scene.materials.len(),
                gap: c.gap * 1.001,
            },
            laws: c.laws,
            props: c.props,
            tmpl_mat: c.tmpl_mat,
            walls: scene.walls.clone(),
            wall_now: Vec::new(),
            scene: scene.clone(),
            rayleigh: c.rayleigh,
            cell: rc.cell_size_radii * r_min,
            skin: rc.skin_radii * r_min,
            r_max: c.r_max.max(r_min),
            max_overlap_fraction: rc.max_overlap_fraction,
            max_speed: rc.max_speed,
            block_spheres: rc.block_spheres.max(1),
            time: 0.0,
            steps: 0,
            bodies: Vec::new(),
            sph: Spheres::default(),
            pairs: Pairs::default(),
            acc: Vec::new(),
            need_rebuild: true,
            need_near: true,
            near_skin: NEAR_SKIN_RADII * r_min,
            rebuilds: 0,
            body_cuts: (None, Vec::new()),
            pass_s: [0.0; 3],
            factories,
            created_mass: 0.0,
            next_id: 0,
            settle_since: None,
            settled: false,
            removed_map: None,
            threads: opts.threads,
            kernel: Kernel::best(),
            cells: CellIndex::Auto,
            pool: Arc::new(pool),
            snapshot_every: opts.snapshot_every,
            snaps: Vec::new(),
            next_snap: None,
            resumed: false,
            fingerprint: std::sync::OnceLock::new(),
            clock: None,
        };
        for pp in &scene.particles {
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
        let first = self.sph.pos_r.len() as u32;
        for (o, r) in &mp.spheres {
            let c = x + q * o;
            self.sph.pos_r.push([c.x, c.y, c.z, *r]);
            let vs = v + w.cross(&(q * o));
            self.sph.vel.push(vs.into());
            self.sph.omega.push(w.into());
            self.sph.body_mass.push(mp.mass);
            self.sph.roll_c.push(1.0 / mp.inertia.min());
            self.sph.material.push(self.tmpl_mat[t]);
            self.sph.body.push(self.bodies.len() as u32);
            self.sph.offset.push((*o).into());
            self.sph.at_build.push(c.into());
            self.sph.skin.push(self.skin);
            self.sph.wall_mask.push(u64::MAX);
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
            dt_m: self.p.dt / mp.mass,
            half_dt_m: 0.5 * self.p.dt / mp.mass,
            inertia: mp.inertia,
            inv_inertia: mp.inertia.map(|i| 1.0 / i),
            rot: Rot::of(&mp.inertia, point),
            first,
            count: mp.spheres.len() as u32,
            walls: Vec::new(),
        });
        self.next_id += 1;
        self.created_mass += mp.mass;
        self.need_rebuild = true;
    }

    /// Publish the simulated time on `clock` from now on (progress bars; the results are
    /// the same without it).
    pub fn watch(&mut self, clock: &Clock) {
        clock.set(self.time);
        self.clock = Some(clock.clone());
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
    /// The pair kernel in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    /// Chooses the pair kernel (to compare them: every kernel gives the same bits). A
    /// vector kernel this CPU cannot run is replaced by the best one it can.
    pub fn set_kernel(&mut self, k: Kernel) {
        let best = Kernel::best();
        self.kernel = match (k, best) {
            (Kernel::Scalar, _) => Kernel::Scalar,
            (Kernel::Avx, b) | (Kernel::Sse2, b @ Kernel::Scalar) => b,
            (Kernel::Sse2, _) => Kernel::Sse2,
        };
        // Only the vector kernels use the near list: made again for them.
        self.need_near = true;
    }
    /// Chooses the neighbour search's grid (to compare them: both give the same bits).
    pub fn set_cell_index(&mut self, c: CellIndex) {
        self.cells = c;
    }
    /// Wall seconds spent so far in (neighbour rebuilds, pair passes, body passes).
    pub fn pass_seconds(&self) -> [f64; 3] {
        self.pass_s
    }
    /// (pairs in the Verlet list, pairs in contact at the last step, pairs across
    /// neighbour blocks).
    pub fn pair_counts(&self) -> (usize, usize, usize) {
        let active = self.pairs.active.iter().filter(|&&a| a != 0).count();
        (
            self.pairs.i.len(),
            active,
            self.pairs.i.len() - self.pairs.cross0,
        )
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
                        let m = self.item_mass(it);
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
            spheres: self.sph.pos_r.len(),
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
        let mut spheres = Vec::with_capacity(self.sph.pos_r.len());
        let mut bodies = Vec::with_capacity(order.len());
        for (k, &b) in order.iter().enumerate() {
            let body = &self.bodies[b];
            for s in body.first..body.first + body.count {
                let p = self.sph.pos_r[s as usize];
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
        install_awake(&pool, self.threads, || {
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
        let mut old_of_new: Vec<u32> = Vec::with_capacity(self.sph.pos_r.len());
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
        if !std::mem::take(&mut self.resumed) {
            self.snaps.clear();
            self.next_snap = self
                .snapshot_every
                .filter(|s| *s > 0.0)
                .map(|s| self.time + s);
        }
        let pool = Arc::clone(&self.pool);
        let r = install_awake(&pool, self.threads, || {
            while self.time + 0.5 * self.p.dt < end {
                self.step_inner()?;
                if let (Some(t), Some(every)) = (self.next_snap, self.snapshot_every) {
                    if self.time + 0.5 * self.p.dt >= t {
                        let snap = self.snapshot();
                        self.snaps.push(snap);
                        self.next_snap = Some(t + every);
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
            snapshots: std::mem::take(&mut self.snaps),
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
        let t0 = std::time::Instant::now();
        if self.need_rebuild {
            self.rebuild();
            self.need_near = true;
        }
        if self.need_near {
            self.build_near();
        }
        // Fixed walls stand where `new` put them: recomputed only where one moves.
        if self.walls.iter().any(|w| w.motion.is_some()) {
            self.update_walls();
        }
        let t1 = std::time::Instant::now();
        self.pair_pass()?;
        let t2 = std::time::Instant::now();
        self.body_pass()?;
        let t3 = std::time::Instant::now();
        for (acc, (a, b)) in self.pass_s.iter_mut().zip([(t0, t1), (t1, t2), (t2, t3)]) {
            *acc += (b - a).as_secs_f64();
        }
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
        let n = self.pairs.i.len();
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
        let grouped = self.pairs.group_count.len() < self.pairs.group.len();
        let ctx = PairCtx {
            grouped,
            exclusive: self.threads == 1,
            group: &self.pairs.group,
            group_count: &self.pairs.group_count,
            group_next: &self.pairs.group_next,
            p: self.p,
            laws: &self.laws,
            i: &self.pairs.i,
            j: &self.pairs.j,
            pos_r: &self.sph.pos_r,
            vel: &self.sph.vel,
            omega: &self.sph.omega,
            consts: &self.pairs.consts,
            roll_c: &self.sph.roll_c,
            overlap_limit: self.max_overlap_fraction,
            material: &self.sph.material,
            near: Near {
                k: &self.pairs.near_k,
                i: &self.pairs.near_i,
                j: &self.pairs.near_j,
            },
        };
        // Tasks: each block's intra pairs (scattered into the block's sums), then chunks of
        // the cross pairs (stored). Every pair's result is independent of the tasks.
        let kernel = self.kernel;
        let run = |t: PairTask| t.run(kernel, &ctx);
        // The first offending pair (lowest index) wins: independent of the tasks.
        let best = |a: (f64, usize), b: (f64, usize)| if b.1 < a.1 { b } else { a };
        let worst = if self.threads == 1 {
            let (h, hc) = self.pairs.hist.split_at_mut(self.pairs.cross0);
            let (a, ac) = self.pairs.active.split_at_mut(self.pairs.cross0);
            let mut w = (0.0, usize::MAX);
            for (blk, (h, (a, acc))) in
                self.pairs
                    .blocks
                    .iter()
                    .zip(split3(&self.pairs.blocks, h, a, &mut self.acc))
            {
                w = best(
                    w,
                    run(PairTask::Intra {
                        k0: blk.k0,
                        s0: blk.s0,
                        acc,
                        h,
                        a,
                    }),
                );
            }
            let k0 = self.pairs.cross0;
            best(
                w,
                run(PairTask::Cross {
                    k0,
                    out: &mut self.pairs.out,
                    h: hc,
                    a: ac,
                }),
            )
        } else {
            // A block's intra pairs are summed in pair order; to share a large block
            // between threads, it is cut into pieces: the first scatters into the block's
            // sums as it goes, the others store their forces, which are then added in pair
            // order: the same additions in the same order as one piece.
            let piece = (self.pairs.cross0.div_ceil(self.threads * 4)).max(1024);
            self.pairs
                .intra_out
                .resize(self.pairs.cross0, PairOut::default());
            let (h, hc) = self.pairs.hist.split_at_mut(self.pairs.cross0);
            let (a, ac) = self.pairs.active.split_at_mut(self.pairs.cross0);
            let mut io: &mut [PairOut] = &mut self.pairs.intra_out;
            let mut blocks = Vec::with_capacity(self.pairs.blocks.len());
            for (blk, (h, (a, acc))) in
                self.pairs
                    .blocks
                    .iter()
                    .zip(split3(&self.pairs.blocks, h, a, &mut self.acc))
            {
                let (o, rest) = std::mem::take(&mut io).split_at_mut(blk.k1 - blk.k0);
                io = rest;
                blocks.push((*blk, h, a, acc, o));
            }
            let nc = n - self.pairs.cross0;
            let c = nc.div_ceil(self.threads * 2).max(512);
            let cross: Vec<PairTask> = self
                .pairs
                .out
                .chunks_mut(c)
                .zip(hc.chunks_mut(c))
                .zip(ac.chunks_mut(c))
                .enumerate()
                .map(|(q, ((out, h), a))| PairTask::Cross {
                    k0: self.pairs.cross0 + q * c,
                    out,
                    h,
                    a,
                })
                .collect();
            let (i, j) = (&self.pairs.i, &self.pairs.j);
            let block = |(blk, h, a, acc, o): BlockPairs| {
                let m = (blk.k1 - blk.k0).min(piece);
                let (h0, hr) = h.split_at_mut(m);
                let (a0, ar) = a.split_at_mut(m);
                let mut tasks = vec![PairTask::Intra {
                    k0: blk.k0,
                    s0: blk.s0,
                    acc: &mut *acc,
                    h: h0,
                    a: a0,
                }];
                for (q, ((out, h), a)) in o[m..]
                    .chunks_mut(piece)
                    .zip(hr.chunks_mut(piece))
                    .zip(ar.chunks_mut(piece))
                    .enumerate()
                {
                    tasks.push(PairTask::Cross {
                        k0: blk.k0 + m + q * piece,
                        out,
                        h,
                        a,
                    });
                }
                let w = tasks
                    .into_par_iter()
                    .map(run)
                    .reduce(|| (0.0, usize::MAX), best);
                let mut sc = Scatter { acc, s0: blk.s0 };
                for k in m..blk.k1 - blk.k0 {
                    if a[k] != 0 {
                        let kk = blk.k0 + k;
                        sc.put(k, i[kk] as usize, j[kk] as usize, o[k]);
                    }
                }
                w
            };
            let (wb, wc) = rayon::join(
                || {
                    blocks
                        .into_par_iter()
                        .map(block)
                        .reduce(|| (0.0, usize::MAX), best)
                },
                || {
                    cross
                        .into_par_iter()
                        .map(run)
                        .reduce(|| (0.0, usize::MAX), best)
                },
            );
            best(wb, wc)
        };
        if grouped {
            for (c, n) in self
                .pairs
                .group_count
                .iter_mut()
                .zip(self.pairs.group_next.iter_mut())
            {
                // Exclusive access here: plain loads and stores, not a locked swap per group.
                *c = std::mem::take(n.get_mut());
            }
        }
        if worst.1 != usize::MAX {
            let (i, j) = (
                self.pairs.i[worst.1] as usize,
                self.pairs.j[worst.1] as usize,
            );
            let ids = vec![
                self.bodies[self.sph.body[i] as usize].id,
                self.bodies[self.sph.body[j] as usize].id,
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
        let (i, j) = (self.pairs.i[k] as usize, self.pairs.j[k] as usize);
        eprintln!(
            "--- unstable pair {k}: spheres {i} {j}, dt {:e}, rayleigh {:e}",
            self.p.dt, self.rayleigh
        );
        for &s in &[i, j] {
            let b = &self.bodies[self.sph.body[s] as usize];
            eprintln!(
                "sphere {s}: pr {:?} vel {:?} omg {:?} mat {} mask {:x}\n  body id {} tmpl {} mass {:e} x {:?} v {:?} w {:?} inertia {:?} count {} walls {:?}",
                self.sph.pos_r[s], self.sph.vel[s], self.sph.omega[s], self.sph.material[s], self.sph.wall_mask[s],
                b.id, b.template, b.mass, b.x.as_slice(), b.v.as_slice(), b.w.as_slice(),
                b.inertia.as_slice(), b.count, b.walls
            );
        }
        eprintln!(
            "pair hist {:?} pk {:?}",
            self.pairs.hist[k], self.pairs.consts[k]
        );
        // All pairs touching either body.
        let bi = self.sph.body[i];
        let bj = self.sph.body[j];
        for kk in 0..self.pairs.i.len() {
            let (a, c) = (self.pairs.i[kk] as usize, self.pairs.j[kk] as usize);
            let (ba, bc) = (self.sph.body[a], self.sph.body[c]);
            if ba == bi || bc == bi || ba == bj || bc == bj {
                let pa = self.sph.pos_r[a];
                let pc = self.sph.pos_r[c];
                let d =
                    ((pa[0] - pc[0]).powi(2) + (pa[1] - pc[1]).powi(2) + (pa[2] - pc[2]).powi(2))
                        .sqrt();
                let delta = pa[3] + pc[3] - d;
                if delta > -1e-4 {
                    eprintln!(
                        "  pair {kk}: s{a}(b{} t{}) s{c}(b{} t{}) delta {:e} ({:.1} %) act {} hist {:?}",
                        self.bodies[ba as usize].id, self.bodies[ba as usize].template,
                        self.bodies[bc as usize].id, self.bodies[bc as usize].template,
                        delta, 100.0 * delta / pa[3].min(pc[3]), self.pairs.active[kk], self.pairs.hist[kk]
                    );
                }
            }
        }
    }

    /// The JKR pair of materials whose tangential dashpot is the most explicit at rest
    /// (`contact::jkr_slip_damping`, the smallest sphere and lightest body of each
    /// material), said as a cause with the time step that would keep it below
    /// `JKR_SLIP_DAMPING_LIMIT`; None where every pair is below it.
    pub fn jkr_chatter(&self) -> Option<String> {
        let (laws, props) = (&self.laws, &self.props);
        let worst =
            crate::dem::scene::jkr_worst(laws, self.p.nmat, props, &self.tmpl_mat, self.p.dt);
        let (x, a, b) = worst?;
        let limit = crate::dem::contact::JKR_SLIP_DAMPING_LIMIT;
        // `Timestep::Stable` scales the step to the limit itself: only beyond rounding.
        (x > limit * (1.0 + 1e-9)).then(|| {
            let name = |m: usize| self.scene.materials.get(m).map_or("?", |x| x.name.as_str());
            format!(
                "the JKR contacts of {} ~ {} are stiff at rest and heavily damped: their \
                 tangential dashpot takes {x:.2} of the sliding velocity a step (above about \
                 {limit} the explicit step chatters and gains energy); use a time step of \
                 at most {:.0} % of the Rayleigh step (`timestep stable(max 20 %)` lowers \
                 it only where this is needed), or a higher restitution",
                name(a),
                name(b),
                (100.0 * self.p.dt / self.rayleigh * limit / x).floor()
            )
        })
    }

    fn unstable(&self, bodies: Vec<u64>, what: String) -> SimError {
        let frac = self.p.dt / self.rayleigh;
        let cause = if frac > 0.3 {
            format!(
                "the time step is {:.0} % of the Rayleigh time step; use ≤ 20 %",
                frac * 100.0
            )
        } else if let Some(cause) = self.jkr_chatter() {
            cause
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
        // Split bodies and their spheres into mutable chunks: the blocks, cut further with
        // more than one thread (each body's update reads only its own spheres' sums, the
        // stored cross-block forces and its walls, so any cut gives the same bits).
        let ns_all = self.sph.pos_r.len();
        // The cuts change only with the bodies' layout, which changes only at a rebuild
        // (insertions and removals ask for one): kept until then, as walking every body
        // for them each step cost 7.6 % of a two-thread 10 000-sphere pour.
        let key = (self.rebuilds, nb, ns_all);
        if self.body_cuts.0 != Some(key) {
            self.body_cuts = (Some(key), self.cut_bodies(ns_all));
        }
        let cuts = std::mem::take(&mut self.body_cuts.1);
        let mut chunks = Vec::with_capacity(cuts.len());
        {
            let mut bodies: &mut [Body] = &mut self.bodies;
            let mut pr: &mut [[f64; 4]] = &mut self.sph.pos_r;
            let mut vel: &mut [[f64; 3]] = &mut self.sph.vel;
            let mut omg: &mut [[f64; 3]] = &mut self.sph.omega;
            let mut acc: &mut [Sums] = &mut self.acc;
            let mut rc: &mut [f64] = &mut self.sph.roll_c;
            for &(b0, b1, s0, s1) in &cuts {
                let (bc, br) = std::mem::take(&mut bodies).split_at_mut(b1 - b0);
                bodies = br;
                let ns = s1 - s0;
                let (pc, prr) = std::mem::take(&mut pr).split_at_mut(ns);
                pr = prr;
                let (vc, vr) = std::mem::take(&mut vel).split_at_mut(ns);
                vel = vr;
                let (oc, or) = std::mem::take(&mut omg).split_at_mut(ns);
                omg = or;
                let (ac, ar) = std::mem::take(&mut acc).split_at_mut(ns);
                acc = ar;
                let (rcc, rcr) = std::mem::take(&mut rc).split_at_mut(ns);
                rc = rcr;
                chunks.push(BodyChunk {
                    bodies: bc,
                    pos_r: pc,
                    vel: vc,
                    omega: oc,
                    acc: ac,
                    roll_c: rcc,
                    s0,
                    b0,
                });
            }
        }
        let ctx = BodyCtx {
            p: self.p,
            laws: &self.laws,
            cross_start: &self.pairs.cross_start,
            jstart: &self.pairs.jstart,
            jlist: &self.pairs.jlist,
            out: &self.pairs.out,
            cross0: self.pairs.cross0,
            active: &self.pairs.active,
            material: &self.sph.material,
            offset: &self.sph.offset,
            at_build: &self.sph.at_build,
            skin: &self.sph.skin,
            at_near: &self.sph.at_near,
            near_half2: (0.5 * self.near_skin) * (0.5 * self.near_skin),
            wall_mask: &self.sph.wall_mask,
            walls: &self.walls,
            wall_now: &self.wall_now,
            kernel: self.kernel,
        };
        let merge = |a: BodyReport, b: BodyReport| BodyReport {
            moved: a.moved | b.moved,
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
        self.body_cuts.1 = cuts;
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
        if rep.moved & MOVED != 0 {
            self.need_rebuild = true;
        }
        if rep.moved & MOVED_NEAR != 0 {
            self.need_near = true;
        }
        Ok(())
    }
}

impl Simulation {
    /// The body pass's chunks `(b0, b1, s0, s1)`: the blocks, cut further with more than
    /// one thread into runs of about `ns_all / (8 threads)` spheres, at any body.
    fn cut_bodies(&self, ns_all: usize) -> Vec<(usize, usize, usize, usize)> {
        let target = if self.threads == 1 {
            usize::MAX
        } else {
            ns_all.div_ceil(self.threads * 8).max(128)
        };
        let mut cuts = Vec::new();
        for blk in &self.pairs.blocks {
            if self.threads == 1 {
                // One thread: the blocks whole (the same cut as the loop below gives).
                cuts.push((blk.b0, blk.b1, blk.s0, blk.s1));
                continue;
            }
            let (mut b0, mut s0) = (blk.b0, blk.s0);
            for b in blk.b0..blk.b1 {
                let end = self.bodies[b].first as usize + self.bodies[b].count as usize;
                if end - s0 >= target || b + 1 == blk.b1 {
                    cuts.push((b0, b + 1, s0, end));
                    (b0, s0) = (b + 1, end);
                }
            }
        }
        cuts
    }
}

/// Runs `op` in the pool with its other workers kept awake: each polls the pool for work
/// (`rayon::yield_now`) until `op` returns, instead of going to sleep after every pass of
/// every step and being woken for the next (a wake-up per pass cost more than the pass:
/// 13 583 context switches in a 5 000-step two-thread bench, docs/engine.md). Which
/// worker runs which piece of a pass does not change any result.
fn install_awake<R: Send>(
    pool: &rayon::ThreadPool,
    threads: usize,
    op: impl FnOnce() -> R + Send,
) -> R {
    if threads <= 1 {
        return pool.install(op);
    }
    struct Stop<'a>(&'a AtomicBool);
    impl Drop for Stop<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let stop = AtomicBool::new(false);
    let started = AtomicUsize::new(0);
    pool.scope(|scope| {
        let _stop = Stop(&stop); // set when `op` returns or unwinds, so the scope ends
        for _ in 1..threads {
            scope.spawn(|_| {
                started.fetch_add(1, Ordering::AcqRel);
                while !stop.load(Ordering::Acquire) {
                    if rayon::yield_now() != Some(rayon::Yield::Executed) {
                        std::hint::spin_loop();
                    }
                }
            });
        }
        // The pollers must run on the other workers before `op` starts: a poller left in
        // this worker's queue could be taken up by `op`'s own waits and never return.
        while started.load(Ordering::Acquire) < threads - 1 {
            std::hint::spin_loop();
        }
        op()
    })
}
