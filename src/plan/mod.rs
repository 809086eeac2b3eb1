//! Spec → plan: the campaign's stages, their designs and their run requests. Pure: the
//! adaptive steps (which factors the climb takes, where the surface is centred) are
//! functions of the previous stage's results, computed here and called by the runner.

use crate::check::{ClimbMethod, GoalKind, Spec, Stage, SurfaceDesign};
use crate::doe::{self, Range};
use crate::units::{parse_unit, Dim};
use serde::Serialize;

pub mod request;
pub use request::{default_point, request, resolve, resolve3, RequestError, RunRequest};

/// What the campaign is fitted to: one response of one test at one condition, with the
/// measured value it is aimed at (when there is one).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Objective {
    pub test: String,
    pub response: String,
    pub conditions: Vec<(String, f64)>,
    pub kind: GoalKind,
    /// Measured value, in `unit`.
    pub target: Option<f64>,
    /// Analysis unit of the response (deg, mm, g, ...), with its factor from SI.
    pub unit: String,
    #[serde(skip)]
    pub si_per_unit: f64,
}

impl Objective {
    pub fn label(&self) -> String {
        format!("{}.{}", self.test, self.response)
    }
}

/// The unit a response of `dim` is analysed and reported in, and SI per unit.
pub fn analysis_unit(dim: Dim) -> (&'static str, f64) {
    let u = match dim {
        d if d == Dim::ANGLE => "deg",
        d if d == Dim::LENGTH => "mm",
        d if d == Dim::MASS => "g",
        d if d == Dim::MASS_RATE => "g/s",
        d if d == Dim::DENSITY => "kg/m3",
        d if d == Dim::ENERGY => "J",
        _ => "",
    };
    let f = if u.is_empty() {
        1.0
    } else {
        parse_unit(u).map_or(1.0, |(f, _)| f)
    };
    (u, f)
}

/// The objectives: the optimisation's goals, else every measurement.
pub fn objectives(spec: &Spec) -> Vec<Objective> {
    let goals: Vec<(String, String, GoalKind)> = spec
        .design
        .iter()
        .find_map(|s| match s {
            Stage::Optimise { goals } => Some(
                goals
                    .iter()
                    .map(|g| (g.test.clone(), g.response.clone(), g.kind))
                    .collect(),
            ),
            _ => None,
        })
        .unwrap_or_else(|| {
            spec.measurements
                .iter()
                .map(|m| (m.test.clone(), m.response.clone(), GoalKind::Target))
                .collect()
        });
    let mut out: Vec<Objective> = Vec::new();
    for (test, response, kind) in goals {
        let Some(t) = spec.tests.get(&test) else {
            continue;
        };
        let Some(r) = t.responses.get(&response) else {
            continue;
        };
        let (unit, f) = analysis_unit(r.dim());
        let ms: Vec<_> = spec
            .measurements
            .iter()
            .filter(|m| m.test == test && m.response == response)
            .collect();
        if ms.is_empty() {
            let conditions = t
                .conditions
                .iter()
                .map(|(n, c)| (n.clone(), c.values[0]))
                .collect();
            out.push(Objective {
                test,
                response,
                conditions,
                kind,
                target: None,
                unit: unit.into(),
                si_per_unit: f,
            });
            continue;
        }
        for m in ms {
            let o = Objective {
                test: test.clone(),
                response: response.clone(),
                conditions: m.at.clone(),
                kind,
                target: Some(m.value / f),
                unit: unit.into(),
                si_per_unit: f,
            };
            if !out.contains(&o) {
                out.push(o);
            }
        }
    }
    out
}

/// A parameter's natural unit (as its range was written) and SI per that unit.
pub fn parameter_unit(spec: &Spec, name: &str) -> (String, f64) {
    let Some(p) = spec.parameters.get(name) else {
        return (String::new(), 1.0);
    };
    let f = if p.unit.is_empty() {
        1.0
    } else {
        parse_unit(&p.unit).map_or(1.0, |(f, _)| f)
    };
    (p.unit.clone(), f)
}

/// The free parameters (not fixed), in spec order: the screening factors.
pub fn free_parameters(spec: &Spec) -> Vec<String> {
    spec.parameters
        .iter()
        .filter(|(_, p)| p.fixed.is_none())
        .map(|(n, _)| n.clone())
        .collect()
}

/// Ranges (natural units of each parameter) of the named parameters.
pub fn ranges(spec: &Spec, names: &[String]) -> Vec<Range> {
    names
        .iter()
        .map(|n| {
            let p = &spec.parameters[n];
            let (_, f) = parameter_unit(spec, n);
            Range {
                low: p.low / f,
                high: p.high / f,
            }
        })
        .collect()
}

/// One design point: values (natural units) of the stage's factors; every other
/// parameter at its fixed value or mid-range.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    pub factors: Vec<String>,
    pub coded: Vec<f64>,
    pub natural: Vec<f64>,
}

/// The run requests of a design point: one per distinct (test, conditions) of the
/// objectives, all with `seed`.
pub fn requests(
    spec: &Spec,
    objectives: &[Objective],
    point: &Point,
    seed: u64,
    fidelity: &str,
) -> Vec<RunRequest> {
    let mut values = default_point(spec);
    for (name, v) in point.factors.iter().zip(&point.natural) {
        let (_, f) = parameter_unit(spec, name);
        values.insert(name.clone(), v * f);
    }
    let mut out: Vec<RunRequest> = Vec::new();
    for o in objectives {
        let req = RunRequest {
            test: o.test.clone(),
            conditions: o.conditions.clone(),
            point: values.clone(),
            seed,
            fidelity: fidelity.to_string(),
        };
        if !out.contains(&req) {
            out.push(req);
        }
    }
    out
}

/// The seed of the `replicate`-th run at a design point: distinct and reproducible, so
/// replicated points (centre points) are independent replicates.
pub fn run_seed(study: u64, replicate: usize) -> u64 {
    crate::rng::mix(study, replicate as u64)
}

/// Design points of a stage given its factors and ranges (coded design → natural).
pub fn points(design: &doe::Design, factors: &[String], ranges: &[Range]) -> Vec<Point> {
    design
        .runs
        .iter()
        .map(|c| Point {
            factors: factors.to_vec(),
            coded: c.clone(),
            natural: doe::to_natural(c, ranges),
        })
        .collect()
}

/// The screening design over all free parameters.
pub fn screen_design(
    spec: &Spec,
    runs: u32,
    centers: u32,
) -> Result<(Vec<String>, doe::Design), String> {
    let free = free_parameters(spec);
    let d = doe::plackett_burman(free.len(), Some(runs as usize), centers as usize)
        .map_err(|e| e.to_string())?;
    Ok((free, d))
}

/// The climbing path over `factors` (natural units), `steps` points.
/// `model` is the screening fit's intercept and slopes of `factors` (coded), for the
/// gradient method; `target` the response aimed at.
pub fn climb_points(
    spec: &Spec,
    factors: &[String],
    method: ClimbMethod,
    steps: u32,
    model: (f64, &[f64]),
    target: Option<f64>,
) -> Result<Vec<Point>, String> {
    let r = ranges(spec, factors);
    let idx: Vec<usize> = (0..factors.len()).collect();
    let path = match method {
        ClimbMethod::Path => {
            doe::equal_step_path(&r, &idx, steps as usize, None).map_err(|e| e.to_string())?
        }
        ClimbMethod::Gradient { step } => {
            let direction = match target {
                Some(t) => doe::Direction::Toward { target: t },
                None => doe::Direction::Ascent,
            };
            doe::gradient_path(model.0, model.1, step, steps as usize, direction, Some(&r))
                .map_err(|e| e.to_string())?
        }
    };
    Ok(path
        .into_iter()
        .map(|p| {
            let natural = p
                .natural
                .clone()
                .unwrap_or_else(|| doe::to_natural(&p.coded, &r));
            Point {
                factors: factors.to_vec(),
                coded: p.coded,
                natural,
            }
        })
        .collect())
}

/// The response-surface ranges around the climb's best step: coded −1 and +1 are the
/// neighbouring steps (as in the study); a best step at an end of the path is moved one
/// step inwards so both neighbours exist.
pub fn surface_ranges(path: &[Point], best: usize) -> Vec<Range> {
    let n = path.len();
    let centre = best.clamp(1, n.saturating_sub(2).max(1));
    let (lo, hi) = (&path[centre - 1], &path[(centre + 1).min(n - 1)]);
    lo.natural
        .iter()
        .zip(&hi.natural)
        .map(|(a, b)| Range {
            low: a.min(*b),
            high: a.max(*b),
        })
        .collect()
}

/// The surface design over `k` factors.
pub fn surface_design(
    design: SurfaceDesign,
    k: usize,
    centers: u32,
) -> Result<doe::Design, String> {
    match design {
        SurfaceDesign::BoxBehnken => doe::box_behnken(k, centers as usize),
        SurfaceDesign::CentralComposite { alpha } => {
            let a = match alpha {
                crate::check::CcdAlpha::Rotatable => doe::CcdAlpha::Rotatable,
                crate::check::CcdAlpha::Spherical => doe::CcdAlpha::Spherical,
                crate::check::CcdAlpha::FaceCentred => doe::CcdAlpha::FaceCentered,
                crate::check::CcdAlpha::Practical => doe::CcdAlpha::Practical,
                crate::check::CcdAlpha::Orthogonal => doe::CcdAlpha::Orthogonal,
            };
            doe::central_composite(k, a, centers as usize, 0)
        }
    }
    .map_err(|e| e.to_string())
}

/// How many runs a stage takes, if known before the campaign starts.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunCount {
    Known(usize),
    /// Decided by an earlier stage (1-based), e.g. the surface's size by the screen's
    /// significant factors; `at_most` bounds it.
    DecidedBy {
        stage: usize,
        at_most: Option<usize>,
    },
    /// Chosen as the stage goes (a calibration), at most this many.
    Adaptive {
        at_most: usize,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StagePlan {
    pub stage: String,
    pub what: String,
    /// Design points (each runs every objective's test once).
    pub points: RunCount,
}

/// Size of one simulation of a test.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TestCost {
    pub test: String,
    pub particles: usize,
    pub spheres: usize,
    /// Upper bound: the end time over the time step (settling may end a run earlier).
    pub steps: u64,
    pub timestep_s: f64,
    /// Expected particles per size class of each distributed feed: (particle, radius of
    /// the class in m, count).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub size_classes: Vec<(String, f64, usize)>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanSummary {
    pub fidelity: String,
    pub objectives: Vec<String>,
    pub stages: Vec<StagePlan>,
    pub tests: Vec<TestCost>,
}

fn bbd_runs(k: usize, centers: usize) -> Option<usize> {
    doe::box_behnken(k, centers).ok().map(|d| d.len())
}

/// The plan of a campaign: stages, their run counts, and the size of each simulation.
pub fn summary(spec: &Spec, fidelity: &str) -> PlanSummary {
    let free = free_parameters(spec);
    let mut stages = Vec::new();
    let mut screen_at: Option<usize> = None;
    let mut k_known: Option<usize> = None;
    for (i, st) in spec.design.iter().enumerate() {
        let (name, what, points) = match st {
            Stage::Screen {
                runs,
                centers,
                alpha,
            } => {
                screen_at = Some(i + 1);
                ("screen", format!("Plackett–Burman, {runs} runs + {centers} centre, {} factors, alpha {alpha}", free.len()), RunCount::Known((runs + centers) as usize))
            }
            Stage::Climb {
                method,
                steps,
                factors,
            } => {
                let what = match method {
                    ClimbMethod::Path => format!("equal-step path, {steps} steps"),
                    ClimbMethod::Gradient { step } => {
                        format!("steepest ascent, {steps} steps of {step} coded")
                    }
                };
                if !factors.is_empty() {
                    k_known = Some(factors.len());
                }
                ("climb", what, RunCount::Known(*steps as usize))
            }
            Stage::Surface {
                design,
                centers,
                factors,
            } => {
                let k = if factors.is_empty() {
                    k_known.or(if screen_at.is_none() {
                        Some(free.len())
                    } else {
                        None
                    })
                } else {
                    Some(factors.len())
                };
                let size = |k: usize| match design {
                    SurfaceDesign::BoxBehnken => bbd_runs(k, *centers as usize),
                    SurfaceDesign::CentralComposite { .. } => {
                        Some((1usize << k) + 2 * k + *centers as usize)
                    }
                };
                let points = match (k, screen_at) {
                    (Some(k), _) => RunCount::Known(size(k).unwrap_or(0)),
                    (None, Some(s)) => RunCount::DecidedBy {
                        stage: s,
                        at_most: size(free.len().min(7)),
                    },
                    (None, None) => RunCount::Known(0),
                };
                let kind = if *design == SurfaceDesign::BoxBehnken {
                    "Box–Behnken"
                } else {
                    "central composite"
                };
                ("surface", format!("{kind}, {centers} centres"), points)
            }
            Stage::Optimise { goals } => (
                "optimise",
                format!("desirability over {} goal(s), no runs", goals.len()),
                RunCount::Known(0),
            ),
            Stage::Calibrate {
                budget,
                initial,
                batch,
                ..
            } => (
                "calibrate",
                format!(
                    "Gaussian-process calibration: {} start runs, then {batch} per round, replicate verification built in",
                    if *initial == 0 { "default".to_string() } else { initial.to_string() }
                ),
                RunCount::Adaptive {
                    at_most: *budget as usize,
                },
            ),
            Stage::Verify {
                replicates,
                tolerance,
                budget,
            } => (
                "verify",
                format!(
                    "{replicates} replicates at the optimum, tolerance {} %; a failure hands over to a calibration of at most {budget} runs",
                    tolerance * 100.0
                ),
                if spec.design.iter().any(|s| matches!(s, Stage::Calibrate { .. })) {
                    RunCount::Adaptive {
                        at_most: *replicates as usize,
                    }
                } else {
                    RunCount::Adaptive {
                        at_most: (*replicates + *budget) as usize,
                    }
                },
            ),
        };
        stages.push(StagePlan {
            stage: name.into(),
            what,
            points,
        });
    }
    let objectives = objectives(spec);
    let mut tests: Vec<TestCost> = Vec::new();
    for o in &objectives {
        if tests.iter().any(|t| t.test == o.test) {
            continue;
        }
        if let Some(c) = test_cost(spec, &o.test, fidelity) {
            tests.push(c);
        }
    }
    PlanSummary {
        fidelity: fidelity.into(),
        objectives: objectives.iter().map(|o| o.label()).collect(),
        stages,
        tests,
    }
}

/// A particle shape's volume (m³; a cylinder as a capsule), its sphere count and its
/// smallest sphere radius (m).
fn shape_size(shape: &crate::check::Shape) -> (f64, usize, f64) {
    use crate::check::Shape;
    match shape {
        Shape::Sphere { radius } => (
            4.0 / 3.0 * std::f64::consts::PI * radius.powi(3),
            1,
            *radius,
        ),
        Shape::Cylinder {
            length,
            diameter,
            spheres,
        } => {
            let r = diameter / 2.0;
            (
                std::f64::consts::PI * r * r * (length - diameter).max(0.0)
                    + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3),
                *spheres as usize,
                r,
            )
        }
        Shape::Clump { spheres } => (
            spheres
                .iter()
                .map(|(_, r)| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
                .sum(),
            spheres.len(),
            spheres
                .iter()
                .map(|(_, r)| *r)
                .fold(f64::INFINITY, f64::min),
        ),
    }
}

/// The smallest step a `stable` run of `t` takes anywhere in the ranges: `dt` (its share
/// of the Rayleigh step) lowered, as the engine lowers it, to bring the worst JKR pair's
/// tangential dashpot (`contact::jkr_slip_damping`, each material's smallest fed sphere and
/// lightest particle) to its limit — at the ends of the interactions' restitution and
/// surface energy and of the other parameters, the ends W0511 looks at.
fn stable_step_at_least(
    spec: &Spec,
    t: &crate::check::Test,
    fid: &crate::check::Fidelity,
    dt: f64,
) -> f64 {
    use crate::check::Val;
    use crate::dem::contact::{jkr_slip_damping, PairLaw, JKR_SLIP_DAMPING_LIMIT};
    use crate::dem::scene as dem;
    if !(spec.contact.jkr && dt.is_finite() && dt > 0.0) {
        return dt;
    }
    let mut least = dt;
    for ends in 0..8u8 {
        let (e_high, g_high, rest_high) = (ends & 1 != 0, ends & 2 != 0, ends & 4 != 0);
        let at = |v: &Val, high: bool| {
            v.eval(
                &|p| {
                    spec.parameters
                        .get(p)
                        .map(|p| p.fixed.unwrap_or(if high { p.high } else { p.low }))
                },
                &|c| t.conditions.get(c).map(|c| c.values[0]),
            )
        };
        let rest = |v: &Val| at(v, rest_high);
        // Per material: the smallest fed sphere and the lightest fed particle.
        let mut fed: indexmap::IndexMap<&str, (f64, f64)> = indexmap::IndexMap::new();
        for feed in t.factories.values().flat_map(|f| &f.feeds) {
            let Some(p) = spec.particles.get(&feed.particle) else {
                continue;
            };
            let Some(m) = spec.materials.get(&p.material) else {
                continue;
            };
            let (Some(scale), Some(density)) = (rest(&feed.scale), rest(&m.density)) else {
                continue;
            };
            let k = scale * fid.coarse_grain_for(&feed.particle);
            let small = p.sizes.iter().map(|c| c.scale).fold(1.0f64, f64::min);
            let (volume, _, r) = shape_size(&p.shape);
            let (r, mass) = (r * k * small, volume * (k * small).powi(3) * density);
            let e = fed.entry(p.material.as_str()).or_insert((r, mass));
            *e = (e.0.min(r), e.1.min(mass));
        }
        let material = |name: &str| {
            let m = spec.materials.get(name)?;
            let poisson = rest(&m.poisson)?;
            let shear_modulus = match &m.youngs_modulus {
                Some(e) => rest(e)? / (2.0 * (1.0 + poisson)),
                None => rest(&m.shear_modulus)?,
            };
            Some(dem::Material {
                name: name.into(),
                density: rest(&m.density)?,
                poisson,
                shear_modulus,
            })
        };
        for it in &spec.interactions {
            let (Some(&a), Some(&b)) = (fed.get(it.a.as_str()), fed.get(it.b.as_str())) else {
                continue;
            };
            // Coarse-graining keeps the cohesive stress: γ × k, as the lowering does.
            let k = fid
                .coarse_grain_of_material(&spec.particles, &it.a)
                .max(fid.coarse_grain_of_material(&spec.particles, &it.b));
            let (Some(e), Some(gamma), Some(ma), Some(mb)) = (
                at(&it.restitution, e_high),
                at(&it.surface_energy, g_high).map(|g| g * k),
                material(&it.a),
                material(&it.b),
            ) else {
                continue;
            };
            let x = jkr_slip_damping(&PairLaw::cohesive(&ma, &mb, e, gamma), a, b, dt);
            if x > JKR_SLIP_DAMPING_LIMIT {
                least = least.min(dt * JKR_SLIP_DAMPING_LIMIT / x);
            }
        }
    }
    least
}

/// Particles, spheres and steps of one run of `test` at the default parameter point (a
/// `stable` step: at its lowest over the ranges, so the steps are an upper bound).
pub fn test_cost(spec: &Spec, test: &str, fidelity: &str) -> Option<TestCost> {
    use crate::check::{Timestep, Val};
    let t = spec.tests.get(test)?;
    let fid = spec.fidelities.get(fidelity)?;
    let point = default_point(spec);
    let val = |v: &Val| {
        v.eval(&|p| point.get(p).copied(), &|c| {
            t.conditions.get(c).map(|c| c.values[0])
        })
        .unwrap_or(0.0)
    };
    let (mut particles, mut spheres, mut min_tr) = (0usize, 0usize, f64::INFINITY);
    let mut size_classes = Vec::new();
    for f in t.factories.values() {
        for feed in &f.feeds {
            let p = spec.particles.get(&feed.particle)?;
            let m = spec.materials.get(&p.material)?;
            let k = val(&feed.scale) * fid.coarse_grain_for(&feed.particle);
            let (volume, n, rmin) = shape_size(&p.shape);
            let density = val(&m.density);
            // A size distribution: the mean particle volume over its classes (by number).
            let mean_cube: f64 = if p.sizes.is_empty() {
                1.0
            } else {
                p.sizes.iter().map(|c| c.number * c.scale.powi(3)).sum()
            };
            let mass = volume * k.powi(3) * density * mean_cube;
            let count = (val(&feed.mass) * fid.mass_scale / mass).round() as usize;
            for c in &p.sizes {
                size_classes.push((
                    feed.particle.clone(),
                    rmin * k * c.scale,
                    (count as f64 * c.number).round() as usize,
                ));
            }
            particles += count;
            spheres += count * n;
            let g = match &m.youngs_modulus {
                Some(e) => val(e) / (2.0 * (1.0 + val(&m.poisson))),
                None => val(&m.shear_modulus),
            };
            let nu = val(&m.poisson);
            let tr =
                std::f64::consts::PI * rmin * k * (density / g).sqrt() / (0.1631 * nu + 0.8766);
            min_tr = min_tr.min(tr);
        }
    }
    let dt = match t.run.timestep {
        Timestep::Rayleigh(f) => f * min_tr,
        // Lowered where the ranges reach sticky, heavily damped JKR pairs.
        Timestep::Stable(f) => stable_step_at_least(spec, t, fid, f * min_tr),
        Timestep::Absolute(s) => s,
    };
    let steps = if dt.is_finite() && dt > 0.0 {
        (val(&t.run.max_time) / dt).ceil() as u64
    } else {
        0
    };
    Some(TestCost {
        test: test.into(),
        particles,
        spheres,
        steps,
        timestep_s: dt,
        size_classes,
    })
}
