//! The plain-data description of one DEM run, in SI units. The language front end lowers a
//! checked `.calib` test into a [`Scene`]; tests and `calib bench` build one directly.
//!
//! Indices (`material`, `template`, interaction `a`/`b`) refer to positions in the scene's
//! vectors. Everything is validated by [`crate::dem::Simulation::new`], which returns a
//! [`SimError`](crate::dem::SimError) for a bad scene instead of panicking.

use super::contact::{jkr_slip_damping, PairLaw, JKR_SLIP_DAMPING_LIMIT};
use super::engine::SimError;
use super::geometry::{Motion, Surface};
use super::shape::{clump_props, sphere_props, MassProps};
use nalgebra::UnitQuaternion;
use std::sync::Arc;

/// A bulk material.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Density, kg/m³ (> 0). Walls ignore it (infinite mass).
    pub density: f64,
    /// Poisson ratio, dimensionless, in (−1, 0.5).
    pub poisson: f64,
    /// Shear modulus G, Pa (> 0). Young's modulus is E = 2 G (1 + ν).
    pub shear_modulus: f64,
}

impl Material {
    /// Builds a material from Young's modulus instead of the shear modulus.
    pub fn from_young(name: &str, density: f64, young: f64, poisson: f64) -> Material {
        Material {
            name: name.to_string(),
            density,
            poisson,
            shear_modulus: young / (2.0 * (1.0 + poisson)),
        }
    }
    pub fn young(&self) -> f64 {
        2.0 * self.shear_modulus * (1.0 + self.poisson)
    }
}

/// Contact coefficients of one (unordered) pair of materials.
#[derive(Clone, Debug, PartialEq)]
pub struct Interaction {
    /// Material indices; `a == b` for like-like contacts. Order does not matter.
    pub a: usize,
    pub b: usize,
    /// Coefficient of restitution, in (0, 1].
    pub restitution: f64,
    /// Coefficient of static friction μs (≥ 0), the Coulomb limit |Ft| ≤ μs Fn.
    pub static_friction: f64,
    /// Coefficient of rolling friction μr (≥ 0, dimensionless; torque = μr R* Fn).
    pub rolling_friction: f64,
    /// JKR surface energy γ, J/m² (≥ 0); used only when [`ContactModel::jkr`] is set.
    pub surface_energy: f64,
}

/// Rolling resistance law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Rolling {
    #[default]
    None,
    /// Constant directional torque (EDEM type A, LIGGGHTS `cdt`):
    /// Tr = −μr R* Fn,el ωrel,t / |ωrel| (no torsion part).
    ConstantTorque,
    /// Elastic–plastic spring–dashpot (EDEM type C, LIGGGHTS `epsd2`): an incremental
    /// rolling spring kr = 2.25 kn μr² R*² limited to μr R* Fn,el; holds a static pile.
    Epsd,
}

/// The contact model: Hertz–Mindlin (no-slip) always, plus named effects.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ContactModel {
    pub rolling: Rolling,
    /// JKR cohesion (particle–particle and particle–wall) with each interaction's
    /// `surface_energy`.
    pub jkr: bool,
}

/// The shape of a particle template.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A sphere of this radius, m.
    Sphere { radius: f64 },
    /// A rigid clump of spheres: (offset of the sphere centre in the template frame, m;
    /// radius, m). Spheres may overlap; mass properties are those of their union.
    Clump { spheres: Vec<([f64; 3], f64)> },
}

impl Shape {
    /// A cylinder along the template x axis of total `length` and `diameter` (m),
    /// approximated by `n` ≥ 1 equal overlapping spheres of radius diameter/2 whose
    /// centres are evenly spaced so the end spheres touch the cylinder's end faces.
    pub fn cylinder(length: f64, diameter: f64, n: usize) -> Shape {
        let r = 0.5 * diameter;
        let n = n.max(1);
        let span = (length - diameter).max(0.0);
        let spheres = (0..n)
            .map(|k| {
                let x = if n == 1 {
                    0.0
                } else {
                    -0.5 * span + span * k as f64 / (n - 1) as f64
                };
                ([x, 0.0, 0.0], r)
            })
            .collect();
        Shape::Clump { spheres }
    }
}

/// A particle type.
#[derive(Clone, Debug, PartialEq)]
pub struct Template {
    pub name: String,
    pub material: usize,
    pub shape: Shape,
}

/// Where a factory creates particles. Every sphere of a new particle lies fully inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region {
    /// Axis-aligned box, corners in m.
    Box { min: [f64; 3], max: [f64; 3] },
    /// Cylinder with its axis parallel to z through (`centre[0]`, `centre[1]`), radius m,
    /// from `z_min` to `z_max` (m).
    Cylinder {
        centre: [f64; 2],
        radius: f64,
        z_min: f64,
        z_max: f64,
    },
}

impl Region {
    /// Axis-aligned bounding box (min, max), m.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Region::Box { min, max } => (min, max),
            Region::Cylinder {
                centre: [x, y],
                radius: r,
                z_min,
                z_max,
            } => ([x - r, y - r, z_min], [x + r, y + r, z_max]),
        }
    }
    /// Whether the sphere (centre `c`, radius `r`) lies entirely inside.
    pub fn contains_sphere(&self, c: [f64; 3], r: f64) -> bool {
        match *self {
            Region::Box { min, max } => (0..3).all(|d| c[d] - r >= min[d] && c[d] + r <= max[d]),
            Region::Cylinder {
                centre: [x, y],
                radius,
                z_min,
                z_max,
            } => {
                let rho = ((c[0] - x).powi(2) + (c[1] - y).powi(2)).sqrt();
                c[2] - r >= z_min && c[2] + r <= z_max && rho <= radius - r
            }
        }
    }
}

/// How much of one template a factory makes.
#[derive(Clone, Debug, PartialEq)]
pub struct FactoryItem {
    pub template: usize,
    /// Total mass to create, kg. Particles are whole: creation stops at the last particle
    /// whose mass does not exceed the target by more than half a particle (of the mean
    /// mass, for a size distribution).
    pub mass: f64,
    /// Mass rate, kg/s; `None`: everything at the factory's start time.
    pub rate: Option<f64>,
    /// A size distribution: (template, cumulative number fraction) per class, the last
    /// ending at 1. Each particle's class is drawn from the factory's stream; `template`
    /// is then unused. Empty: every particle is `template`.
    pub classes: Vec<(usize, f64)>,
}

/// Dynamic insertion of particles: random, non-overlapping, seeded placement.
#[derive(Clone, Debug, PartialEq)]
pub struct Factory {
    pub region: Region,
    pub items: Vec<FactoryItem>,
    /// Initial velocity of created particles, m/s.
    pub velocity: [f64; 3],
    /// Random orientation for clumps (spheres are isotropic anyway).
    pub random_orientation: bool,
    /// Start time, s.
    pub start: f64,
    /// Seed of this factory's placement stream (mixed with the run seed).
    pub seed: u64,
    /// Placement attempts per particle before it is deferred to the next insertion tick.
    pub max_attempts: u32,
}

/// A wall: a surface (in its own frame) placed in the world, optionally moving.
#[derive(Clone, Debug)]
pub struct WallSpec {
    pub name: String,
    pub surface: Arc<dyn Surface>,
    /// Position of the surface's local origin in the world at t = 0, m.
    pub position: [f64; 3],
    /// Rotation from the local to the world frame at t = 0.
    pub orientation: UnitQuaternion<f64>,
    pub motion: Option<Motion>,
    pub material: usize,
}

impl WallSpec {
    /// A wall fixed at the world origin with the identity orientation.
    pub fn fixed(name: &str, surface: Arc<dyn Surface>, material: usize) -> WallSpec {
        WallSpec {
            name: name.to_string(),
            surface,
            position: [0.0; 3],
            orientation: UnitQuaternion::identity(),
            motion: None,
            material,
        }
    }
}

/// A particle placed explicitly at t = 0 (tests, restarts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacedParticle {
    pub template: usize,
    /// Position of the template-frame origin (for spheres: the centre), m.
    pub position: [f64; 3],
    /// Rotation from template to world frame.
    pub orientation: UnitQuaternion<f64>,
    /// Velocity of the centre of mass, m/s.
    pub velocity: [f64; 3],
    /// Angular velocity, rad/s (world frame).
    pub angular_velocity: [f64; 3],
}

/// Time-step choice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Timestep {
    /// Fraction (0, 1] of the Rayleigh time step of the smallest sphere
    /// T_R = π r √(ρ/G) / (0.1631 ν + 0.8766). EDEM's usual choice is 0.2.
    RayleighFraction(f64),
    /// Seconds.
    Absolute(f64),
    /// At most this fraction of the Rayleigh time step, lowered where a JKR pair's
    /// tangential dashpot would take more than `contact::JKR_SLIP_DAMPING_LIMIT` of the
    /// sliding velocity a step (`jkr_worst`): the step of `stable(max 20 %)`.
    Stable(f64),
}

/// Stop when the bed is at rest: specific translational kinetic energy (over total mass,
/// J/kg = m²/s², i.e. half the mean square speed) below `threshold` at every check (each
/// millisecond) during `window` seconds, all factories finished. Rotation is left out: a
/// particle spinning in place does not change the bed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settle {
    pub threshold: f64,
    pub window: f64,
}

/// Run control.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunControl {
    pub timestep: Timestep,
    /// End time, s (the run also ends earlier when settled).
    pub end_time: f64,
    pub settle: Option<Settle>,
    /// Neighbour-grid cell size as a multiple of the smallest sphere radius (EDEM's
    /// "grid cell size, R min" convention; 2.5 default). Each sphere searches the cells its
    /// own reach covers, so fine cells stay efficient with mixed sizes.
    pub cell_size_radii: f64,
    /// Verlet skin as a multiple of the smallest sphere radius (0.5 default). The list is
    /// rebuilt when some sphere moved more than half the skin.
    pub skin_radii: f64,
    /// Blow-up guard: overlap larger than this fraction of the smaller radius stops the
    /// run with an error (0.5 default).
    pub max_overlap_fraction: f64,
    /// Blow-up guard: a particle faster than this stops the run, m/s (100 default).
    pub max_speed: f64,
    /// Spheres per neighbour block (1000 default; the block count is a power of two ≤ 16).
    /// Blocks fix the order of force sums, so results depend on this, never on threads.
    pub block_spheres: usize,
}

impl Default for RunControl {
    fn default() -> Self {
        RunControl {
            timestep: Timestep::RayleighFraction(0.2),
            end_time: 1.0,
            settle: None,
            cell_size_radii: 2.5,
            skin_radii: 0.5,
            max_overlap_fraction: 0.5,
            max_speed: 100.0,
            block_spheres: 1000,
        }
    }
}

/// Everything one run needs, SI units throughout.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Gravitational acceleration, m/s².
    pub gravity: [f64; 3],
    pub materials: Vec<Material>,
    /// One entry per material pair that can touch (particle–particle and particle–wall).
    pub interactions: Vec<Interaction>,
    pub contact: ContactModel,
    pub templates: Vec<Template>,
    pub walls: Vec<WallSpec>,
    pub factories: Vec<Factory>,
    pub particles: Vec<PlacedParticle>,
    pub run: RunControl,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            gravity: [0.0, 0.0, -9.81],
            materials: Vec::new(),
            interactions: Vec::new(),
            contact: ContactModel::default(),
            templates: Vec::new(),
            walls: Vec::new(),
            factories: Vec::new(),
            particles: Vec::new(),
            run: RunControl::default(),
        }
    }
}

/// Options of one execution (not part of the physics).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// Worker threads (≥ 1). Results are bit-identical for any count.
    pub threads: usize,
    /// Run seed, mixed into each factory's seed.
    pub seed: u64,
    /// Keep a snapshot every this many simulated seconds (`None`: only the final one).
    pub snapshot_every: Option<f64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            threads: 1,
            seed: 0,
            snapshot_every: None,
        }
    }
}

impl Scene {
    /// Coarse-grained copy of the scene for fast fidelity presets: every particle becomes a
    /// parcel `k` ≥ 1 times larger (sphere radii and clump offsets × k), with the same
    /// material (density, E, ν), restitution, static and rolling friction — the Hertz–Mindlin
    /// scale invariance of Bierwisch et al. (2009, J. Mech. Phys. Solids 57, 10–31): with
    /// unchanged ρ and E the parcel system reproduces the energy density and the bulk
    /// stress–strain response of the original. JKR surface energy is scaled by k, so the
    /// pull-off force grows as k² and the cohesive stress (pull-off per contact area,
    /// ∝ γ/R) is unchanged (the cohesive scaling of Radl et al. 2011 / Chu et al. 2016).
    /// Factory masses and rates are unchanged, so a factory makes ~k³ fewer particles;
    /// regions, walls and run control are unchanged (the Rayleigh step grows with k).
    pub fn coarse_grained(&self, k: f64) -> Option<Scene> {
        if !(k.is_finite() && k >= 1.0) {
            return None;
        }
        let mut s = self.clone();
        for t in &mut s.templates {
            t.shape = match &t.shape {
                Shape::Sphere { radius } => Shape::Sphere { radius: radius * k },
                Shape::Clump { spheres } => Shape::Clump {
                    spheres: spheres
                        .iter()
                        .map(|(c, r)| ([c[0] * k, c[1] * k, c[2] * k], r * k))
                        .collect(),
                },
            };
        }
        for it in &mut s.interactions {
            it.surface_energy *= k;
        }
        Some(s)
    }
}

/// What validating a scene derives from it: per-template mass properties and materials,
/// the pair-law table, the size range, the time step.
pub(crate) struct Checked {
    pub props: Vec<MassProps>,
    pub tmpl_mat: Vec<u16>,
    /// Laws by `a * nmat + b` (pairs that cannot touch hold a zero law).
    pub laws: Vec<PairLaw>,
    /// Smallest sphere radius (1 m without templates), largest.
    pub r_min: f64,
    pub r_max: f64,
    /// Rayleigh time step of the smallest sphere (∞ without templates).
    pub rayleigh: f64,
    /// Largest JKR separation at which a contact persists.
    pub gap: f64,
    pub dt: f64,
}

/// The JKR pair of materials whose tangential dashpot takes the most of the sliding
/// velocity a step `dt` at rest (`contact::jkr_slip_damping` at each material's smallest
/// sphere and lightest body): (that fraction, material a, material b); None without
/// cohesion between particle materials.
pub(crate) fn jkr_worst(
    laws: &[PairLaw],
    nmat: usize,
    props: &[MassProps],
    tmpl_mat: &[u16],
    dt: f64,
) -> Option<(f64, usize, usize)> {
    let mut least = vec![(f64::INFINITY, f64::INFINITY); nmat];
    for (mp, &m) in props.iter().zip(tmpl_mat) {
        let r = mp.spheres.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        let l = &mut least[m as usize];
        *l = (l.0.min(r), l.1.min(mp.mass));
    }
    let mut worst: Option<(f64, usize, usize)> = None;
    for a in 0..nmat {
        for b in a..nmat {
            let ((ra, ma), (rb, mb)) = (least[a], least[b]);
            let law = &laws[a * nmat + b];
            if !(ra.is_finite() && rb.is_finite()) || law.gamma <= 0.0 {
                continue;
            }
            let x = jkr_slip_damping(law, (ra, ma), (rb, mb), dt);
            if worst.is_none_or(|w| x > w.0) {
                worst = Some((x, a, b));
            }
        }
    }
    worst
}

fn bad(msg: impl Into<String>) -> SimError {
    SimError::InvalidScene(msg.into())
}

fn finite_pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl Scene {
    /// Validates the scene (a [`SimError::InvalidScene`] naming the first bad item,
    /// never a panic) and derives what the engine needs from it.
    pub(crate) fn check(&self) -> Result<Checked, SimError> {
        let scene = self;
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
            Timestep::RayleighFraction(f) | Timestep::Stable(f) => {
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
        // The dashpot's fraction is proportional to the step: scale it to the limit.
        let dt = match (rc.timestep, jkr_worst(&laws, nmat, &props, &tmpl_mat, dt)) {
            (Timestep::Stable(_), Some((x, _, _))) if x > JKR_SLIP_DAMPING_LIMIT => {
                dt * (JKR_SLIP_DAMPING_LIMIT / x)
            }
            _ => dt,
        };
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
                if it.template >= scene.templates.len()
                    || it.classes.iter().any(|(t, _)| *t >= scene.templates.len())
                {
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
        for (k, pp) in scene.particles.iter().enumerate() {
            if pp.template >= scene.templates.len() {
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
        }
        Ok(Checked {
            props,
            tmpl_mat,
            laws,
            r_min,
            r_max,
            rayleigh,
            gap,
            dt,
        })
    }
}
