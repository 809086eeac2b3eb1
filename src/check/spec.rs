//! The typed spec: every name resolved, every value in SI. This is what the planner, the
//! engine and the reports consume; nothing here refers back to source text except spans
//! kept for later diagnostics.

use crate::span::Span;
use crate::units::Dim;
use indexmap::IndexMap;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spec {
    pub study: Study,
    /// Always holds `full` (mass scale 1, no coarse-graining) plus the spec's presets.
    pub fidelities: IndexMap<String, Fidelity>,
    pub materials: IndexMap<String, Material>,
    pub particles: IndexMap<String, ParticleType>,
    pub contact: Contact,
    /// One entry per unordered material pair that can meet (particle–particle and
    /// particle–wall), with `a <= b` in material order.
    pub interactions: Vec<Interaction>,
    pub parameters: IndexMap<String, Parameter>,
    pub tests: IndexMap<String, Test>,
    pub measurements: Vec<Measurement>,
    pub design: Vec<Stage>,
    /// The bytes of the files the mesh bodies read, by path, as their SHA-256 (hex):
    /// stamped by whoever reads the files (the command line's `load_meshes`), empty until
    /// then. A run's identity includes them, so a changed STL under the same name is
    /// another run; a run whose mesh bytes are not these is refused.
    #[serde(skip)]
    pub mesh_digests: IndexMap<String, String>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Study {
    pub name: String,
    pub seed: u64,
    /// The default fidelity preset (a key of [`Spec::fidelities`]).
    pub fidelity: String,
    /// How many times a failed or unstable run is run again, each time with another seed
    /// derived from its own (0: a failed run stops the stage).
    pub retries: u32,
}

/// The largest `retries` a study may ask for.
pub const MAX_RETRIES: u32 = 3;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fidelity {
    /// Fraction of every factory's mass actually inserted (scales the particle count).
    pub mass_scale: f64,
    /// Coarse-graining factor: parcels of radius `coarse_grain × r` (1 = none).
    pub coarse_grain: f64,
    /// Factors for particular particle types, overriding `coarse_grain`.
    pub coarse_grain_of: IndexMap<String, f64>,
}

impl Fidelity {
    /// The coarse-graining factor of a particle type.
    pub fn coarse_grain_for(&self, particle: &str) -> f64 {
        self.coarse_grain_of
            .get(particle)
            .copied()
            .unwrap_or(self.coarse_grain)
    }

    /// The coarse-graining factor of a material's contacts: that of its coarsest particle
    /// type (1 when none is coarse-grained). Cohesion scales with it (γ × k).
    pub fn coarse_grain_of_material(
        &self,
        particles: &IndexMap<String, ParticleType>,
        material: &str,
    ) -> f64 {
        particles
            .iter()
            .filter(|(_, p)| p.material == material)
            .map(|(n, _)| self.coarse_grain_for(n))
            .fold(1.0, f64::max)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Material {
    /// kg/m³
    pub density: Val,
    pub poisson: Val,
    /// Pa (derived from Young's modulus when that is what the spec gives).
    pub shear_modulus: Val,
    /// Pa, when the spec gives Young's modulus instead of the shear modulus.
    pub youngs_modulus: Option<Val>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParticleType {
    pub material: String,
    /// For a size distribution: the shape of its smallest class.
    pub shape: Shape,
    /// A size distribution (empty: every particle is `shape`). Each insertion draws a
    /// class from the run's seeded stream with its number fraction.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sizes: Vec<SizeClass>,
}

/// One class of a particle size distribution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SizeClass {
    /// Size relative to the type's `shape` (≥ 1: the shape is the smallest class).
    pub scale: f64,
    /// Fraction of the particles (sums to 1 over the classes).
    pub number: f64,
    /// Fraction of the mass (sums to 1 over the classes).
    pub mass: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// m
    Sphere { radius: f64 },
    /// A cylinder of `length` and `diameter` (m) built from `spheres` overlapping spheres of
    /// the cylinder's radius, centres evenly spaced on the axis so the ends are flush.
    Cylinder {
        length: f64,
        diameter: f64,
        spheres: u32,
    },
    /// Explicit spheres: (centre offset in m, radius in m).
    Clump { spheres: Vec<([f64; 3], f64)> },
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Contact {
    pub base: ContactBase,
    pub rolling: Option<Rolling>,
    pub jkr: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactBase {
    HertzMindlin,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rolling {
    /// EDEM type A / LIGGGHTS `cdt`: a constant torque against the rolling direction.
    ConstantTorque,
    /// EDEM type C / LIGGGHTS `epsd2`: elastic–plastic spring–dashpot.
    Epsd,
}

/// A literal (SI) or a reference to a parameter or to a test condition.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Val {
    Fixed(f64),
    Param(String),
    Condition(String),
    /// Arithmetic on literals, parameters and conditions (`5 * size * 3 mm`), SI.
    Expr(Box<Expr>),
}

impl Val {
    pub fn fixed(&self) -> Option<f64> {
        match self {
            Val::Fixed(v) => Some(*v),
            _ => None,
        }
    }
    /// The value, with parameters and conditions looked up (`None` where one has no value).
    pub fn eval(
        &self,
        param: &dyn Fn(&str) -> Option<f64>,
        condition: &dyn Fn(&str) -> Option<f64>,
    ) -> Option<f64> {
        match self {
            Val::Fixed(x) => Some(*x),
            Val::Param(p) => param(p),
            Val::Condition(c) => condition(c),
            Val::Expr(e) => e.eval(param, condition).map(round_expression),
        }
    }
}

/// An expression's value, rounded to 15 significant digits: `15 mm * 0.6` is the 9 mm it
/// means (9 / 1000, as the literal `9 mm` is read), not 0.009000000000000001. The rounding
/// goes through Rust's exact decimal formatting, the same on every machine.
pub fn round_expression(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    format!("{x:.14e}").parse().unwrap_or(x)
}

/// Arithmetic in a value, in SI (`Val::Expr`, derived conditions).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Expr {
    Num(f64),
    Param(String),
    Condition(String),
    Add(Box<Expr>, Box<Expr>),
    Sub(Box<Expr>, Box<Expr>),
    Mul(Box<Expr>, Box<Expr>),
    Div(Box<Expr>, Box<Expr>),
    Neg(Box<Expr>),
    Min(Vec<Expr>),
    Max(Vec<Expr>),
    Sqrt(Box<Expr>),
}

impl Expr {
    /// The exact value (not rounded; see [`round_expression`]).
    pub fn eval(
        &self,
        param: &dyn Fn(&str) -> Option<f64>,
        condition: &dyn Fn(&str) -> Option<f64>,
    ) -> Option<f64> {
        let e = |x: &Expr| x.eval(param, condition);
        Some(match self {
            Expr::Num(x) => *x,
            Expr::Param(p) => param(p)?,
            Expr::Condition(c) => condition(c)?,
            Expr::Add(a, b) => e(a)? + e(b)?,
            Expr::Sub(a, b) => e(a)? - e(b)?,
            Expr::Mul(a, b) => e(a)? * e(b)?,
            Expr::Div(a, b) => e(a)? / e(b)?,
            Expr::Neg(a) => -e(a)?,
            Expr::Min(xs) => xs
                .iter()
                .map(e)
                .try_fold(f64::INFINITY, |m, x| Some(m.min(x?)))?,
            Expr::Max(xs) => xs
                .iter()
                .map(e)
                .try_fold(f64::NEG_INFINITY, |m, x| Some(m.max(x?)))?,
            Expr::Sqrt(a) => e(a)?.sqrt(),
        })
    }
    /// Spec text of the expression, numbers in SI: `0.015 * size`.
    pub fn text(&self) -> String {
        let bin = |a: &Expr, op: &str, b: &Expr| format!("({} {op} {})", a.text(), b.text());
        let list = |xs: &[Expr]| xs.iter().map(Expr::text).collect::<Vec<_>>().join(", ");
        match self {
            Expr::Num(x) => format!("{x}"),
            Expr::Param(n) | Expr::Condition(n) => n.clone(),
            Expr::Add(a, b) => bin(a, "+", b),
            Expr::Sub(a, b) => bin(a, "-", b),
            Expr::Mul(a, b) => bin(a, "*", b),
            Expr::Div(a, b) => bin(a, "/", b),
            Expr::Neg(a) => format!("-{}", a.text()),
            Expr::Min(xs) => format!("min({})", list(xs)),
            Expr::Max(xs) => format!("max({})", list(xs)),
            Expr::Sqrt(a) => format!("sqrt({})", a.text()),
        }
    }
    /// The names it refers to: (is a parameter, name).
    pub fn names(&self, out: &mut Vec<(bool, String)>) {
        match self {
            Expr::Num(_) => {}
            Expr::Param(p) => out.push((true, p.clone())),
            Expr::Condition(c) => out.push((false, c.clone())),
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
                a.names(out);
                b.names(out);
            }
            Expr::Neg(a) | Expr::Sqrt(a) => a.names(out),
            Expr::Min(xs) | Expr::Max(xs) => xs.iter().for_each(|x| x.names(out)),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Interaction {
    pub a: String,
    pub b: String,
    pub restitution: Val,
    pub static_friction: Val,
    pub rolling_friction: Val,
    /// J/m²
    pub surface_energy: Val,
    /// True when the pair took its values from `interaction default`.
    pub from_default: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Parameter {
    pub label: String,
    /// SI
    pub low: f64,
    pub high: f64,
    pub dim: Dim,
    /// The unit the spec wrote the range in (for reports), empty when dimensionless.
    pub unit: String,
    pub fixed: Option<f64>,
    /// Where it is used: "tail_stem ~ dust static_friction", ...
    pub used_by: Vec<String>,
    pub span: Span,
}

impl serde::Serialize for Dim {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Test {
    pub bodies: IndexMap<String, Body>,
    pub factories: IndexMap<String, Factory>,
    pub run: RunControl,
    pub responses: IndexMap<String, Response>,
    /// Condition variables and their values (SI), in spec order.
    pub conditions: IndexMap<String, Condition>,
    /// What computes this test's responses.
    pub backend: Backend,
    /// Groups of conditions that vary together, value by value (`conditions zip(a, b)`);
    /// the others are crossed.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub zip: Vec<Vec<String>>,
    #[serde(skip)]
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Backend {
    /// calib's own DEM engine.
    Builtin,
    /// Responses recorded elsewhere (EDEM, a lab notebook): one table per design stage,
    /// rows matched to runs by their parameter values (natural units of each parameter's
    /// range, or coded −1 … +1).
    Recorded {
        tables: IndexMap<String, RecordedTable>,
        /// The table column holding the response (default: the response's name).
        column: Option<String>,
    },
    /// A command template with `{name}` placeholders that prints JSON responses.
    External { command: String },
    /// LIGGGHTS-PUBLIC (3.8): calib writes its input, runs it and computes the responses
    /// from its dump with the built-in response functions (`docs/liggghts.md`).
    Liggghts(Liggghts),
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Liggghts {
    /// MPI processes (`mpirun -np N` when N > 1).
    pub processes: u32,
    /// The LIGGGHTS executable (default `liggghts` on the PATH).
    pub executable: Option<String>,
    /// The cohesion model that stands in for JKR, chosen explicitly (LIGGGHTS-PUBLIC has no
    /// JKR model).
    pub cohesion: Option<Sjkr>,
}

/// LIGGGHTS' simplified JKR cohesion: a force `energy_density × contact area` (J/m³).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sjkr {
    /// `sjkr` (contact area of the sphere intersection) or `sjkr2` (2π R* δ).
    pub model: SjkrModel,
    /// J/m³ (LIGGGHTS `cohesionEnergyDensity`).
    pub energy_density: Val,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SjkrModel {
    Sjkr,
    Sjkr2,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordedTable {
    pub path: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Condition {
    pub dim: Dim,
    /// Every value it takes (for a derived condition: at every combination of the others).
    pub values: Vec<f64>,
    /// `condition y = EXPR`: its value follows from the other conditions. Not part of the
    /// serialised spec (a run's identity holds every condition's value anyway).
    #[serde(skip)]
    pub derived: Option<Expr>,
    /// The unit the spec wrote the first value in (for messages; empty when none).
    #[serde(skip)]
    pub unit: String,
}

pub type Vec3 = [Val; 3];

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Body {
    pub shape: BodyShape,
    pub material: String,
    /// Base centre of the body (bottom face of a box or cylinder, outlet of a cone), m.
    pub position: Vec3,
    pub motion: Vec<Motion>,
    /// Fixed spheres glued to one of the body's faces (a rough surface).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rough: Option<Rough>,
}

/// A layer of fixed spheres on a flat face of a body, placed at random without overlap
/// (`dem::geometry::layer`): centres on the face, so each sphere stands `radius` above it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Rough {
    /// m
    pub radius: f64,
    /// Fraction of the face's area the spheres' discs cover, (0, 0.5].
    pub coverage: f64,
    /// Seed of the layer's placement (the same layer in every run).
    pub seed: u64,
    pub face: Face,
}

/// A flat face of a body: a cylinder's cap or a box's floor or lid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Face {
    Top,
    Bottom,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BodyShape {
    /// Horizontal plane through the body position, particles above.
    Plane,
    /// Box of `size` (m), centred on the position in x and y, bottom face at its z.
    Box { size: Vec3, open_top: bool },
    /// Vertical cylinder, particles inside.
    Cylinder {
        diameter: Val,
        height: Val,
        capped: Caps,
    },
    /// Cone frustum (funnel): outlet `bottom` at the position, `top` diameter `height` above.
    Cone { top: Val, bottom: Val, height: Val },
    /// Triangle mesh from an STL file (path relative to the spec), scaled by `scale` m per
    /// file unit.
    Mesh { path: String, scale: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Caps {
    None,
    Bottom,
    Top,
    Both,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Motion {
    /// m/s, from `start` to `stop` s.
    Translate {
        velocity: [f64; 3],
        start: f64,
        /// `None`: never stops.
        stop: Option<f64>,
    },
    /// About `axis` (unit) through `pivot` (m) at `speed` rad/s.
    Rotate {
        axis: [f64; 3],
        speed: f64,
        pivot: [f64; 3],
        start: f64,
        stop: Option<f64>,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Factory {
    pub region: Region,
    pub feeds: Vec<Feed>,
    /// m/s
    pub velocity: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Region {
    /// The top opening of a body (cone or cylinder): a disc of its top diameter.
    TopOf { body: String },
    /// Axis-aligned box between two corners, m.
    Box { min: Vec3, max: Vec3 },
    /// Vertical cylinder with base centre `at`, m.
    Cylinder {
        at: Vec3,
        diameter: Val,
        height: Val,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Feed {
    pub particle: String,
    /// kg
    pub mass: Val,
    /// kg/s
    pub rate: Val,
    /// Size factor applied to the particle type (1 = as defined).
    pub scale: Val,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunControl {
    pub timestep: Timestep,
    /// Simulated time limit, s.
    pub max_time: Val,
    pub settle: Option<Settle>,
    /// Ends when a response has stopped changing (`end converged(...)`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub converge: Option<Converge>,
    /// Where particles are removed (`sink`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sink: Option<Sink>,
    /// Neighbour-grid cell size as a multiple of the largest particle radius.
    pub grid: f64,
    /// m/s²
    pub gravity: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Timestep {
    /// Fraction of the Rayleigh time step of the smallest sphere (0.2 = 20 %).
    Rayleigh(f64),
    /// s
    Absolute(f64),
    /// `stable(max F %)`: the fraction F of the Rayleigh step, lowered per run where a
    /// JKR pair's tangential dashpot needs it (`dem::Timestep::Stable`, W0511).
    Stable(f64),
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Settle {
    /// Settled when the RMS particle speed stays below `speed` (m/s) for `window` (s).
    pub speed: f64,
    pub window: f64,
    /// Over the particles in/on this body (`settled(on plate)`); `None`: in/on the bodies
    /// the test's responses measure, or every particle when a response measures no body.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub on: Option<SettleOn>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SettleOn {
    /// The column over a body (its volume, unbounded above).
    Body(String),
    /// Every particle (`settled(on all)`).
    All,
}

/// `end converged(RESPONSE, within TOL, over T, max T)`: the run ends when the response,
/// measured every `over / 10`, has varied by at most `within` (SI) over the last `over` s.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Converge {
    pub response: String,
    pub within: f64,
    pub over: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Sink {
    /// Bodies whose centre falls below this height (m) are removed.
    Below { z: Val },
    /// Bodies whose centre enters this region are removed.
    Region { region: Region },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Response {
    ReposeAngle {
        on: String,
    },
    PileHeight {
        on: String,
    },
    MassIn {
        body: String,
    },
    BulkDensity {
        body: String,
    },
    /// Mass flow out of a body's outlet between `start` and `end` (s).
    DischargeRate {
        body: String,
        start: f64,
        end: f64,
    },
    KineticEnergy,
}

impl Response {
    pub fn dim(&self) -> Dim {
        match self {
            Response::ReposeAngle { .. } => Dim::ANGLE,
            Response::PileHeight { .. } => Dim::LENGTH,
            Response::MassIn { .. } => Dim::MASS,
            Response::BulkDensity { .. } => Dim::DENSITY,
            Response::DischargeRate { .. } => Dim::MASS_RATE,
            Response::KineticEnergy => Dim::ENERGY,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Measurement {
    pub test: String,
    pub response: String,
    /// Condition values (SI), one per condition of the test, in the test's order.
    pub at: Vec<(String, f64)>,
    /// SI
    pub value: f64,
    pub sd: Option<f64>,
    pub n: Option<u64>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "stage", rename_all = "snake_case")]
pub enum Stage {
    /// Plackett–Burman screening of all free parameters.
    Screen {
        runs: u32,
        centers: u32,
        alpha: f64,
    },
    /// Steepest climb over the screen's significant factors (or `factors`).
    Climb {
        method: ClimbMethod,
        steps: u32,
        factors: Vec<String>,
    },
    /// Response surface around the climb's best step (or over `factors`).
    Surface {
        design: SurfaceDesign,
        centers: u32,
        factors: Vec<String>,
    },
    Optimise {
        goals: Vec<Goal>,
    },
    /// Sequential model-based calibration to the measured targets (Gaussian-process
    /// surrogates, batches of proposals, replicate verification built in).
    Calibrate {
        method: CalibrateMethod,
        /// Most simulations (design points × measured conditions count once per point).
        budget: u32,
        /// Space-filling start (0: the calibrator's default).
        initial: u32,
        /// Proposals per round, run in parallel.
        batch: u32,
        /// Empty: the screen's significant factors, the climb's, or every free parameter.
        factors: Vec<String>,
    },
    Verify {
        replicates: u32,
        tolerance: f64,
        /// Runs a failed verification may spend on a follow-up calibration (0: none).
        budget: u32,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrateMethod {
    Bayesian,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClimbMethod {
    /// Equal steps from each factor's low to its high level (the reference study's Table 4).
    Path,
    /// Along the first-order gradient in coded units, `step` coded units per step for the
    /// factor with the largest coefficient.
    Gradient { step: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceDesign {
    BoxBehnken,
    CentralComposite { alpha: CcdAlpha },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CcdAlpha {
    Rotatable,
    Spherical,
    FaceCentred,
    Practical,
    Orthogonal,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Goal {
    pub test: String,
    pub response: String,
    pub kind: GoalKind,
    pub weight: f64,
    pub importance: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalKind {
    /// Hit the measured value.
    Target,
    Minimise,
    Maximise,
}
