//! The campaign: the spec's design stages run in order, each stage's runs executed in
//! parallel through the store (a finished run is never computed twice), each stage's
//! analysis feeding the next (screen → significant factors → climb → best step →
//! surface around it → optimisation → verification).

use super::builtin::{self, Meshes};
use super::store::{run_hash, Outcome, RunRecord, Store, ENGINE_VERSION};
use super::{external, recorded, RunRequest};
use crate::check::{Backend, GoalKind, Spec, Stage};
use crate::doe::Range;
use crate::plan::{self, Objective, Point};
use crate::stats::{self, Fit, FitOptions, Model, Order};
use indexmap::IndexMap;
use serde::Serialize;
use std::time::Instant;

/// How to run.
#[derive(Clone, Debug)]
pub struct Options {
    pub fidelity: String,
    /// Simulations run at once (each on one thread).
    pub jobs: usize,
}

/// Progress events, for the CLI to show.
#[derive(Clone, Debug)]
pub enum Event {
    StageStarted {
        stage: String,
        runs: usize,
        cached: usize,
    },
    RunFinished {
        stage: String,
        done: usize,
        total: usize,
        wall_s: f64,
        failed: bool,
    },
    StageFinished {
        stage: String,
    },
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
    opts: &'a Options,
    progress: &'a (dyn Fn(Event) + Sync),
    /// Replicates seen per design point, for seeds.
    seen: IndexMap<String, usize>,
    rows: Vec<RunRow>,
}

/// One simulation the stage needs.
struct Job {
    req: RunRequest,
    hash: String,
    /// Recorded backends: the stage's table and the replicate index at this point.
    stage: String,
    occurrence: usize,
}

/// Run the spec's design sequence.
pub fn run(
    spec: &Spec,
    opts: &Options,
    store: &dyn Store,
    meshes: &Meshes,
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
                        let opt = stats::optimize(&goals, factors.len(), &oo)
                            .map_err(|e| format!("optimise: {e}"))?;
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
                let recorded =
                    matches!(self.spec.tests[&req.test].backend, Backend::Recorded { .. });
                let extra = if recorded {
                    format!("{stage}#{rep}")
                } else {
                    String::new()
                };
                let hash = run_hash(self.spec, &req, &extra);
                let j = match jobs.iter().position(|j| j.hash == hash) {
                    Some(j) => j,
                    None => {
                        jobs.push(Job {
                            req,
                            hash,
                            stage: stage.to_string(),
                            occurrence: rep,
                        });
                        jobs.len() - 1
                    }
                };
                idx.push(j);
            }
            index.push(idx);
        }
        // A failed run is recorded with its reason but computed again on the next attempt:
        // the failure may have been the environment's (an external command, a full disk).
        let cached: Vec<Option<RunRecord>> = jobs
            .iter()
            .map(|j| {
                self.store
                    .get(&j.hash)
                    .filter(|r| matches!(r.outcome, Outcome::Ok { .. }))
            })
            .collect();
        let n_cached = cached.iter().filter(|c| c.is_some()).count();
        (self.progress)(Event::StageStarted {
            stage: stage.into(),
            runs: jobs.len(),
            cached: n_cached,
        });
        let todo: Vec<usize> = (0..jobs.len()).filter(|i| cached[*i].is_none()).collect();
        let done = std::sync::atomic::AtomicUsize::new(n_cached);
        let total = jobs.len();
        let (spec, store, meshes, progress) = (self.spec, self.store, self.meshes, self.progress);
        // `jobs` plain worker threads pull runs from a shared counter. (Not a rayon pool:
        // a rayon worker waiting on the engine's own pool would start further runs on
        // its stack, running far more simulations at once than `--jobs` allows.)
        let next = std::sync::atomic::AtomicUsize::new(0);
        let workers = self.opts.jobs.max(1).min(todo.len().max(1));
        let mut computed: Vec<(usize, Result<RunRecord, String>)> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    scope.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                            let Some(&i) = todo.get(k) else { break };
                            let rec = execute(spec, &jobs[i], meshes);
                            let stored = store.put(&rec).map(|_| rec);
                            let d = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                            if let Ok(r) = &stored {
                                progress(Event::RunFinished {
                                    stage: jobs[i].stage.clone(),
                                    done: d,
                                    total,
                                    wall_s: r.wall_s,
                                    failed: matches!(r.outcome, Outcome::Failed { .. }),
                                });
                            }
                            out.push((i, stored));
                        }
                        out
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_default())
                .collect()
        });
        computed.sort_by_key(|(i, _)| *i);
        let mut records: Vec<Option<(RunRecord, bool)>> =
            cached.into_iter().map(|c| c.map(|r| (r, true))).collect();
        for (i, r) in computed {
            records[i] = Some((r?, false));
        }
        let mut failures = Vec::new();
        for (pi, idx) in index.iter().enumerate() {
            for (&j, o) in idx.iter().zip(objectives) {
                let Some((rec, cached)) = &records[j] else {
                    continue;
                };
                let value = match &rec.outcome {
                    Outcome::Ok { responses, .. } => responses
                        .iter()
                        .find(|(n, _)| n == &o.response)
                        .map(|(_, v)| v / o.si_per_unit),
                    Outcome::Failed { reason } => {
                        failures.push(format!("run {} ({}): {reason}", pi + 1, o.label()));
                        None
                    }
                };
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
                        status: match &rec.outcome {
                            Outcome::Ok { .. } => "ok".into(),
                            Outcome::Failed { reason } => format!("failed: {reason}"),
                        },
                        cached: *cached,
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
                let v = records[j].as_ref().and_then(|(rec, _)| match &rec.outcome {
                    Outcome::Ok { responses, .. } => responses
                        .iter()
                        .find(|(n, _)| n == &o.response)
                        .map(|(_, v)| v / o.si_per_unit),
                    Outcome::Failed { .. } => None,
                });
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

/// Compute one run on its test's backend.
fn execute(spec: &Spec, job: &Job, meshes: &Meshes) -> RunRecord {
    let start = Instant::now();
    let test = &spec.tests[&job.req.test];
    let names: Vec<String> = test.responses.keys().cloned().collect();
    let outcome = match &test.backend {
        Backend::Builtin => match builtin::run(spec, &job.req, meshes, 1) {
            Ok(o) => Outcome::Ok {
                responses: o.responses.into_iter().collect(),
                particles: o.particles,
                steps: o.steps,
                simulated_s: o.simulated_s,
            },
            Err(e) => Outcome::Failed {
                reason: e.to_string(),
            },
        },
        Backend::Recorded { tables, column } => match tables.get(&job.stage) {
            None => Outcome::Failed {
                reason: format!("the recorded backend has no `{}` table", job.stage),
            },
            Some(t) => {
                let mut responses = Vec::new();
                let mut err = None;
                for n in &names {
                    match recorded::lookup(
                        spec,
                        t,
                        column.as_deref().unwrap_or(n),
                        &job.req,
                        n,
                        job.occurrence,
                    ) {
                        Ok(v) => responses.push((n.clone(), v)),
                        Err(e) => err = Some(e),
                    }
                }
                match err {
                    Some(reason) => Outcome::Failed { reason },
                    None => Outcome::Ok {
                        responses,
                        particles: 0,
                        steps: 0,
                        simulated_s: 0.0,
                    },
                }
            }
        },
        Backend::Liggghts(cfg) => match super::liggghts::run(spec, &job.req, meshes, cfg) {
            Ok(o) => Outcome::Ok {
                responses: o.responses.into_iter().collect(),
                particles: o.particles,
                steps: o.steps,
                simulated_s: o.simulated_s,
            },
            Err(e) => Outcome::Failed {
                reason: e.to_string(),
            },
        },
        Backend::External { command } => match external::run(command, &job.req, &names) {
            Ok(v) => Outcome::Ok {
                responses: v.into_iter().collect(),
                particles: 0,
                steps: 0,
                simulated_s: 0.0,
            },
            Err(reason) => Outcome::Failed { reason },
        },
    };
    RunRecord {
        hash: job.hash.clone(),
        request: (&job.req).into(),
        outcome,
        wall_s: start.elapsed().as_secs_f64(),
        engine: ENGINE_VERSION.into(),
    }
}
