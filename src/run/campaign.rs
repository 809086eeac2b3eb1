//! The campaign: the spec's design stages run in order, each stage's runs executed in
//! parallel through the store (a finished run is never computed twice), each stage's
//! analysis feeding the next (screen → significant factors → climb → best step →
//! surface around it → optimisation → verification).

use super::builtin::Meshes;
pub use super::execute::Event;
use super::execute::{self, Executor, Job, LocalPool};
use super::store::{Store, ENGINE_VERSION};
use crate::check::{GoalKind, Spec, Stage};
use crate::doe::Range;
use crate::plan::{self, Objective, Point};
use crate::stats::{self, Fit, FitOptions, Model, Order};
use indexmap::IndexMap;
use serde::Serialize;

/// How to run.
#[derive(Clone, Debug)]
pub struct Options {
    pub fidelity: String,
    /// Simulations run at once (each on one thread) by [`run`]'s local pool.
    pub jobs: usize,
}

/// One run of a stage, as the report shows it.
#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    pub stage: String,
    /// 1-based within the stage.
    pub run: usize,
    pub hash: String,
    pub seed: u64,
    pub test: String,
    pub conditions: Vec<(String, f64)>,
    /// Stage factors, natural units.
    pub factors: IndexMap<String, f64>,
    /// Response values in analysis units (`None` when the run failed).
    pub responses: IndexMap<String, Option<f64>>,
    pub status: String,
    /// The run reached its maximum time with its settle criterion unmet.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub unsettled: bool,
    /// Not in report.json, which must not depend on what the store held or on timing.
    #[serde(skip)]
    pub cached: bool,
    #[serde(skip)]
    pub wall_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct DesignRow {
    pub run: usize,
    pub coded: Vec<f64>,
    pub natural: Vec<f64>,
    /// The primary response, analysis units.
    pub response: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct ClimbStep {
    pub step: usize,
    pub factors: IndexMap<String, f64>,
    pub response: f64,
    pub relative_error_percent: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SolutionOut {
    pub factors: IndexMap<String, f64>,
    pub coded: Vec<f64>,
    pub predicted: IndexMap<String, f64>,
    pub desirability: f64,
}

/// The result of one stage.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StageResult {
    Screen {
        response: String,
        unit: String,
        factors: Vec<String>,
        design: Vec<DesignRow>,
        alpha: f64,
        significant: Vec<String>,
        #[serde(flatten)]
        fit: Box<Fit>,
    },
    Climb {
        response: String,
        unit: String,
        factors: Vec<String>,
        steps: Vec<ClimbStep>,
        best_step: usize,
        target: Option<f64>,
    },
    Surface {
        response: String,
        unit: String,
        factors: Vec<String>,
        ranges: Vec<Range>,
        design: Vec<DesignRow>,
        #[serde(flatten)]
        fit: Box<Fit>,
        reduced: Box<Fit>,
        removed: Vec<String>,
        alpha: f64,
    },
    Optimise {
        factors: Vec<String>,
        goals: Vec<String>,
        solutions: Vec<SolutionOut>,
        solution_set_dimension: Option<usize>,
        notes: Vec<String>,
    },
    Verify {
        response: String,
        unit: String,
        factors: IndexMap<String, f64>,
        runs: Vec<f64>,
        mean: f64,
        predicted: Option<f64>,
        target: Option<f64>,
        relative_error_percent: Option<f64>,
        tolerance_percent: f64,
        passed: Option<bool>,
        /// Confidence level of `prediction_interval` (1 − the design's alpha).
        prediction_level: f64,
        /// The reduced surface fit's prediction interval for the mean of these runs at
        /// this setting (`None` when the fit has no residual degrees of freedom).
        prediction_interval: Option<[f64; 2]>,
        /// Whether `mean` lies inside `prediction_interval`.
        inside_prediction_interval: Option<bool>,
    },
}

/// Everything a campaign produced.
#[derive(Clone, Debug, Serialize)]
pub struct Campaign {
    pub objectives: Vec<Objective>,
    pub stages: Vec<StageResult>,
    pub runs: Vec<RunRow>,
    pub fidelity: String,
    pub engine: String,
    /// Why the campaign stopped early, if it did.
    pub stopped: Option<String>,
}

/// What the surface stage hands the optimisation: factors, ranges, coded runs, and the
/// reduced fit of each objective.
type SurfaceState = (Vec<String>, Vec<Range>, Vec<Vec<f64>>, Vec<Fit>);

struct Ctx<'a> {
    spec: &'a Spec,
    store: &'a dyn Store,
    meshes: &'a Meshes,
    executor: &'a dyn Executor,
    opts: &'a Options,
    progress: &'a (dyn Fn(Event) + Sync),
    /// Replicates seen per design point, for seeds.
    seen: IndexMap<String, usize>,
    rows: Vec<RunRow>,
}

/// Run the spec's design sequence on this machine, `opts.jobs` simulations at once.
pub fn run(
    spec: &Spec,
    opts: &Options,
    store: &dyn Store,
    meshes: &Meshes,
    progress: &(dyn Fn(Event) + Sync),
) -> Result<Campaign, String> {
    let pool = LocalPool { workers: opts.jobs };
    run_on(spec, opts, store, meshes, &pool, progress)
}

/// Run the spec's design sequence, each stage's missing runs computed by `executor`.
/// The report does not depend on the executor.
pub fn run_on(
    spec: &Spec,
    opts: &Options,
    store: &dyn Store,
    meshes: &Meshes,
    executor: &dyn Executor,
    progress: &(dyn Fn(Event) + Sync),
) -> Result<Campaign, String> {
    let objectives = plan::objectives(spec);
    if objectives.is_empty() {
        return Err("the spec has nothing to fit: no optimisation goal and no measurement".into());
    }
    let mut ctx = Ctx {
        spec,
        store,
        meshes,
        executor,
        opts,
        progress,
        seen: IndexMap::new(),
        rows: Vec::new(),
    };
    let mut stages: Vec<StageResult> = Vec::new();
    let mut stopped = None;
    // State carried between stages.
    let mut significant: Option<Vec<String>> = None;
    let mut screen_model: Option<(f64, Vec<f64>)> = None;
    let mut climb: Option<(Vec<String>, Vec<Point>, usize)> = None;
    let mut surface: Option<SurfaceState> = None;
    let mut optimum: Option<(Vec<String>, Vec<f64>, Vec<f64>)> = None;
    let primary = objectives[0].clone();
    let alpha_default = spec.design.iter().find_map(|s| match s {
        Stage::Screen { alpha, .. } => Some(*alpha),
        _ => None,
    });
    for stage in &spec.design {
        // A stage that cannot proceed (a failed run, nothing significant) stops the
        // campaign with its reason; the reports still show every stage before it.
        let mut one_stage = || -> Result<StageResult, String> {
            match stage {
                Stage::Screen {
                    runs,
                    centers,
                    alpha,
                } => {
                    let (factors, design) = plan::screen_design(spec, *runs, *centers)?;
                    let ranges = plan::ranges(spec, &factors);
                    let points = plan::points(&design, &factors, &ranges);
                    let ys = ctx.evaluate("screen", &points, &objectives)?;
                    let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
                    let model = Model::standard(Order::Linear, &factors);
                    let fit = stats::fit(
                        &design.runs,
                        &y,
                        &model,
                        &FitOptions {
                            ranges: Some(ranges),
                            ..FitOptions::default()
                        },
                    )
                    .map_err(|e| format!("screen: {e}"))?;
                    let sig: Vec<String> = fit
                        .coefficients
                        .iter()
                        .skip(1)
                        .filter(|c| c.p.is_some_and(|p| p < *alpha))
                        .map(|c| c.term.clone())
                        .collect();
                    let slopes = factors
                        .iter()
                        .map(|f| {
                            fit.coefficients
                                .iter()
                                .find(|c| &c.term == f)
                                .map_or(0.0, |c| c.coded)
                        })
                        .collect();
                    screen_model = Some((fit.coefficients[0].coded, slopes));
                    significant = Some(sig.clone());
                    Ok(StageResult::Screen {
                        response: primary.label(),
                        unit: primary.unit.clone(),
                        design: design_rows(&points, &y),
                        factors,
                        alpha: *alpha,
                        significant: sig,
                        fit: Box::new(fit),
                    })
                }
                Stage::Climb {
                    method,
                    steps,
                    factors,
                } => {
                    let factors = if factors.is_empty() {
                        significant.clone().unwrap_or_default()
                    } else {
                        factors.clone()
                    };
                    if factors.is_empty() {
                        Err("the screen found no significant factor, so there is nothing to climb: widen the ranges, add runs, or raise alpha".to_string())
                    } else {
                        let (intercept, slopes) = screen_model.clone().unwrap_or((0.0, Vec::new()));
                        let free = plan::free_parameters(spec);
                        let slopes: Vec<f64> = factors
                            .iter()
                            .map(|f| {
                                free.iter()
                                    .position(|g| g == f)
                                    .and_then(|i| slopes.get(i))
                                    .copied()
                                    .unwrap_or(0.0)
                            })
                            .collect();
                        let points = plan::climb_points(
                            spec,
                            &factors,
                            *method,
                            *steps,
                            (intercept, &slopes),
                            primary.target,
                        )?;
                        let ys = ctx.evaluate("climb", &points, &objectives)?;
                        let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
                        let rel: Vec<Option<f64>> = y
                            .iter()
                            .map(|v| primary.target.map(|t| 100.0 * (v - t).abs() / t.abs()))
                            .collect();
                        let best = best_step(&y, &rel, primary.kind);
                        let steps_out = points
                            .iter()
                            .zip(&y)
                            .zip(&rel)
                            .enumerate()
                            .map(|(i, ((p, v), r))| ClimbStep {
                                step: i + 1,
                                factors: named(&factors, &p.natural),
                                response: *v,
                                relative_error_percent: *r,
                            })
                            .collect();
                        climb = Some((factors.clone(), points, best));
                        Ok(StageResult::Climb {
                            response: primary.label(),
                            unit: primary.unit.clone(),
                            factors,
                            steps: steps_out,
                            best_step: best + 1,
                            target: primary.target,
                        })
                    }
                }
                Stage::Surface {
                    design,
                    centers,
                    factors,
                } => {
                    let (factors, ranges) = match (&climb, factors.is_empty()) {
                        (_, false) => (factors.clone(), plan::ranges(spec, factors)),
                        (Some((f, path, best)), true) => {
                            (f.clone(), plan::surface_ranges(path, *best))
                        }
                        (None, true) => {
                            let f = significant
                                .clone()
                                .filter(|s| !s.is_empty())
                                .unwrap_or_else(|| plan::free_parameters(spec));
                            let r = plan::ranges(spec, &f);
                            (f, r)
                        }
                    };
                    let d = plan::surface_design(*design, factors.len(), *centers)?;
                    let points = plan::points(&d, &factors, &ranges);
                    let ys = ctx.evaluate("surface", &points, &objectives)?;
                    let alpha = alpha_default.unwrap_or(0.05);
                    let mut fits = Vec::new();
                    let mut first = None;
                    for (k, o) in objectives.iter().enumerate() {
                        let y: Vec<f64> = ys.iter().map(|r| r[k]).collect();
                        let model = Model::standard(Order::Quadratic, &factors);
                        let opts = FitOptions {
                            ranges: Some(ranges.clone()),
                            ..FitOptions::default()
                        };
                        let full = stats::fit(&d.runs, &y, &model, &opts)
                            .map_err(|e| format!("surface ({}): {e}", o.label()))?;
                        let red = stats::backward(&d.runs, &y, &model, &opts, alpha)
                            .map_err(|e| format!("surface reduction ({}): {e}", o.label()))?;
                        if k == 0 {
                            first = Some((y.clone(), full.clone(), red.clone()));
                        }
                        fits.push(red.fit);
                    }
                    let (y, full, red) = first.ok_or("no objective")?;
                    surface = Some((factors.clone(), ranges.clone(), d.runs.clone(), fits));
                    Ok(StageResult::Surface {
                        response: primary.label(),
                        unit: primary.unit.clone(),
                        design: design_rows(&points, &y),
                        factors,
                        ranges,
                        fit: Box::new(full),
                        reduced: Box::new(red.fit),
                        removed: red.removed.iter().map(|r| r.term.clone()).collect(),
                        alpha,
                    })
                }
                Stage::Optimise { .. } => match &surface {
                    None => Err("there is no response surface to optimise".to_string()),
                    Some((factors, ranges, runs, fits)) => {
                        let mut goals = Vec::new();
                        for (o, f) in objectives.iter().zip(fits) {
                            let fitted: Vec<f64> = f.runs.iter().map(|r| r.actual).collect();
                            let (lo, hi) = fitted
                                .iter()
                                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                                    (a.min(*v), b.max(*v))
                                });
                            let goal = match (o.kind, o.target) {
                                (GoalKind::Target, Some(t)) => stats::Goal::Target(t),
                                (GoalKind::Maximise, _) => stats::Goal::Maximize,
                                (GoalKind::Minimise, _) => stats::Goal::Minimize,
                                (GoalKind::Target, None) => {
                                    return Err(format!("{} has no measured target", o.label()))
                                }
                            };
                            goals.push(stats::ResponseGoal::new(
                                &o.label(),
                                stats::Surface::of(f),
                                goal,
                                lo,
                                hi,
                            ));
                        }
                        let oo = stats::OptimizeOptions {
                            starts: runs.clone(),
                            seed: spec.study.seed,
                            ranges: Some(ranges.clone()),
                            ..stats::OptimizeOptions::default()
                        };
                        let mut opt = stats::optimize(&goals, factors.len(), &oo)
                            .map_err(|e| format!("optimise: {e}"))?;
                        // Equally desirable solutions (a target met on a whole set of
                        // points) are ranked by how well the primary surface predicts
                        // there: smallest x₀ᵀ(XᵀX)⁻¹x₀ first, the point a verification is
                        // most likely to confirm, rather than wherever a start landed.
                        let lev = |c: &[f64]| stats::leverage(&fits[0], c).unwrap_or(f64::MAX);
                        let tier = |d: f64| (d * 1e6).round() as i64;
                        opt.solutions.sort_by(|a, b| {
                            tier(b.desirability)
                                .cmp(&tier(a.desirability))
                                .then(lev(&a.coded).total_cmp(&lev(&b.coded)))
                        });
                        let solutions: Vec<SolutionOut> = opt
                            .solutions
                            .iter()
                            .map(|s| SolutionOut {
                                factors: named(
                                    factors,
                                    s.natural
                                        .as_deref()
                                        .unwrap_or(&crate::doe::to_natural(&s.coded, ranges)),
                                ),
                                coded: s.coded.clone(),
                                predicted: objectives
                                    .iter()
                                    .zip(&s.predicted)
                                    .map(|(o, v)| (o.label(), *v))
                                    .collect(),
                                desirability: s.desirability,
                            })
                            .collect();
                        if let Some(best) = opt.solutions.first() {
                            optimum = Some((
                                factors.clone(),
                                crate::doe::to_natural(&best.coded, ranges),
                                best.predicted.clone(),
                            ));
                        }
                        Ok(StageResult::Optimise {
                            factors: factors.clone(),
                            goals: objectives.iter().map(|o| o.label()).collect(),
                            solutions,
                            solution_set_dimension: opt.solution_set_dimension,
                            notes: opt.notes,
                        })
                    }
                },
                Stage::Verify {
                    replicates,
                    tolerance,
                } => match &optimum {
                    None => Err("the optimisation found no solution to verify".to_string()),
                    Some((factors, natural, predicted)) => {
                        let point = Point {
                            factors: factors.clone(),
                            coded: Vec::new(),
                            natural: natural.clone(),
                        };
                        let points = vec![point; *replicates as usize];
                        let ys = ctx.evaluate("verify", &points, &objectives)?;
                        let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
                        let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
                        let rel = primary.target.map(|t| 100.0 * (mean - t).abs() / t.abs());
                        // The primary objective's reduced fit, at the verified setting.
                        let level = 1.0 - alpha_default.unwrap_or(0.05);
                        let interval = surface.as_ref().and_then(|(_, ranges, _, fits)| {
                            let coded = crate::doe::to_coded(natural, ranges);
                            stats::prediction_interval(fits.first()?, &coded, y.len(), level)
                        });
                        Ok(StageResult::Verify {
                            response: primary.label(),
                            unit: primary.unit.clone(),
                            factors: named(factors, natural),
                            runs: y,
                            mean,
                            predicted: predicted.first().copied(),
                            target: primary.target,
                            relative_error_percent: rel,
                            tolerance_percent: tolerance * 100.0,
                            passed: rel.map(|r| r <= tolerance * 100.0),
                            prediction_level: level,
                            prediction_interval: interval,
                            inside_prediction_interval: interval
                                .map(|[lo, hi]| (lo..=hi).contains(&mean)),
                        })
                    }
                },
            }
        };
        let outcome = one_stage();
        match outcome {
            Ok(r) => {
                (ctx.progress)(Event::StageFinished {
                    stage: stage_name(stage).into(),
                });
                stages.push(r);
            }
            Err(e) => {
                stopped = Some(format!("{}: {e}", stage_name(stage)));
                break;
            }
        }
    }
    Ok(Campaign {
        objectives,
        stages,
        runs: ctx.rows,
        fidelity: opts.fidelity.clone(),
        engine: ENGINE_VERSION.into(),
        stopped,
    })
}

pub fn stage_name(s: &Stage) -> &'static str {
    match s {
        Stage::Screen { .. } => "screen",
        Stage::Climb { .. } => "climb",
        Stage::Surface { .. } => "surface",
        Stage::Optimise { .. } => "optimise",
        Stage::Verify { .. } => "verify",
    }
}

fn named(names: &[String], values: &[f64]) -> IndexMap<String, f64> {
    names.iter().cloned().zip(values.iter().copied()).collect()
}

fn design_rows(points: &[Point], y: &[f64]) -> Vec<DesignRow> {
    points
        .iter()
        .zip(y)
        .enumerate()
        .map(|(i, (p, v))| DesignRow {
            run: i + 1,
            coded: p.coded.clone(),
            natural: p.natural.clone(),
            response: *v,
        })
        .collect()
}

/// The step closest to the target (or the extreme the goal asks for); 0-based.
fn best_step(y: &[f64], rel: &[Option<f64>], kind: GoalKind) -> usize {
    let key = |i: usize| match (rel[i], kind) {
        (Some(r), _) => r,
        (None, GoalKind::Maximise) => -y[i],
        (None, _) => y[i],
    };
    (0..y.len())
        .min_by(|a, b| key(*a).total_cmp(&key(*b)))
        .unwrap_or(0)
}

impl Ctx<'_> {
    /// Responses (analysis units, one per objective) at each point; runs through the
    /// store, missing ones computed in parallel. Any failed run stops the stage: a fit
    /// never sees a missing or non-finite value.
    fn evaluate(
        &mut self,
        stage: &str,
        points: &[Point],
        objectives: &[Objective],
    ) -> Result<Vec<Vec<f64>>, String> {
        let mut jobs: Vec<Job> = Vec::new();
        // For each point, the index of its job for each objective.
        let mut index: Vec<Vec<usize>> = Vec::new();
        for p in points {
            let key = format!(
                "{:?}",
                p.natural
                    .iter()
                    .map(|v| format!("{v:.12e}"))
                    .collect::<Vec<_>>()
            );
            let rep = {
                let k = self.seen.entry(format!("{stage}|{key}")).or_insert(0);
                *k += 1;
                *k - 1
            };
            // Seeds depend on the replicate index of the point within the stage, not on
            // the stage: the same point in two stages (a climb step that is the surface's
            // centre) is one run, and replicated centre points are independent.
            let seed = plan::run_seed(self.spec.study.seed, rep);
            let reqs = plan::requests(self.spec, objectives, p, seed, &self.opts.fidelity);
            let mut idx = Vec::new();
            for o in objectives {
                let req = reqs
                    .iter()
                    .find(|r| r.test == o.test && r.conditions == o.conditions)
                    .cloned()
                    .ok_or("no request for an objective")?;
                let job = Job::new(self.spec, req, stage, rep);
                let j = match jobs.iter().position(|j| j.hash == job.hash) {
                    Some(j) => j,
                    None => {
                        jobs.push(job);
                        jobs.len() - 1
                    }
                };
                idx.push(j);
            }
            index.push(idx);
        }
        let records = execute::through_store(
            self.spec,
            self.store,
            self.meshes,
            self.executor,
            stage,
            &jobs,
            self.progress,
        )?;
        let mut failures = Vec::new();
        for (pi, idx) in index.iter().enumerate() {
            for (&j, o) in idx.iter().zip(objectives) {
                let (rec, cached) = (&records[j].record, records[j].cached);
                let retried = &records[j].retried;
                let earlier = if retried.is_empty() {
                    String::new()
                } else {
                    format!(
                        " (after {} failed attempt(s): {})",
                        retried.len(),
                        retried.join("; ")
                    )
                };
                // A missing response fails its design point, whatever else the run measured.
                let missing = rec.missing(&o.response);
                if let Some(reason) = &missing {
                    failures.push(format!("run {} ({}): {reason}{earlier}", pi + 1, o.label()));
                }
                let value = rec.response(&o.response).map(|v| v / o.si_per_unit);
                if !self
                    .rows
                    .iter()
                    .any(|r| r.hash == rec.hash && r.stage == stage)
                {
                    self.rows.push(RunRow {
                        stage: stage.into(),
                        run: pi + 1,
                        hash: rec.hash.clone(),
                        seed: rec.request.seed,
                        test: rec.request.test.clone(),
                        conditions: rec.request.conditions.clone(),
                        factors: named(&points[pi].factors, &points[pi].natural),
                        responses: std::iter::once((o.response.clone(), value)).collect(),
                        status: match (&missing, retried.first()) {
                            (Some(reason), _) => format!("failed: {reason}{earlier}"),
                            (None, None) => "ok".into(),
                            (None, Some(first)) => format!("retried: {first}"),
                        },
                        unsettled: rec.unsettled(),
                        cached,
                        wall_s: rec.wall_s,
                    });
                }
            }
        }
        if !failures.is_empty() {
            return Err(format!(
                "{} run(s) failed: {}",
                failures.len(),
                failures.join("; ")
            ));
        }
        let mut out = Vec::new();
        for idx in &index {
            let mut row = Vec::new();
            for (&j, o) in idx.iter().zip(objectives) {
                let v = records[j]
                    .record
                    .response(&o.response)
                    .map(|v| v / o.si_per_unit);
                match v {
                    Some(v) if v.is_finite() => row.push(v),
                    _ => {
                        return Err(format!(
                            "a {stage} run has no finite value for {}",
                            o.label()
                        ))
                    }
                }
            }
            out.push(row);
        }
        (self.progress)(Event::StageFinished {
            stage: format!("{stage} runs"),
        });
        Ok(out)
    }
}
