//! The campaign: the spec's design stages run in order, each stage's runs executed in
//! parallel through the store (a finished run is never computed twice), each stage's
//! analysis feeding the next (screen → significant factors → climb → best step →
//! surface around it → optimisation → verification).

use super::builtin::Meshes;
pub use super::execute::Event;
use super::execute::{self, Executor, Job, LocalPool};
use super::store::{Outcome, Store, ENGINE_VERSION};
use crate::calibrate::{self, Purpose};
use crate::check::{GoalKind, Spec, Stage};
use crate::doe::Range;
use crate::plan::{self, Objective, Point};
use crate::stats::{self, Fit};
use indexmap::IndexMap;
use serde::Serialize;
pub use stages::StageKind;
use stages::{Carried, Optimum, SurfaceFits, Walk};

mod stages;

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
    /// Standard uncertainty of each response where the response function gives one
    /// (the repose angle's), analysis units.
    pub uncertainties: IndexMap<String, f64>,
    /// Particles at the end and simulated time, s (`None` for backends that do not
    /// simulate here: recorded, external, or a failed run).
    pub particles: Option<usize>,
    pub simulated_s: Option<f64>,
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
        /// Design-Expert's adequacy warnings on the reduced model of the primary response.
        warnings: Vec<String>,
    },
    Optimise {
        factors: Vec<String>,
        goals: Vec<String>,
        solutions: Vec<SolutionOut>,
        solution_set_dimension: Option<usize>,
        notes: Vec<String>,
    },
    Calibrate(Box<CalibrateOut>),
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
        /// Standard uncertainty of the measured value (sd/√n), analysis units.
        measurement_u: f64,
        /// Run-to-run sd used in the test against the measurement, and its source.
        noise_sd: Option<f64>,
        /// Whether the mean is consistent with the measurement within its uncertainty:
        /// |mean − target| ≤ t · √(u² + s²/R).
        consistent: Option<bool>,
        /// The runs are the calibration's own last verification, not new ones.
        from_calibration: bool,
        /// The other measured targets, each tested the same way; `passed` needs all.
        #[serde(skip_serializing_if = "Vec::is_empty")]
        others: Vec<OtherTarget>,
    },
}

/// A measured target of a verification besides its first (whose test is the stage's own
/// fields).
#[derive(Clone, Debug, Serialize)]
pub struct OtherTarget {
    pub unit: String,
    #[serde(flatten)]
    pub check: calibrate::TargetCheck,
}

/// Objective k's run-to-run sd and the test's t quantile, from its runs.
type NoiseOf<'a> = dyn Fn(usize, &[f64]) -> (f64, f64) + 'a;

/// The tests of `objectives[1..]` (those with a measured value) on replicate runs `ys`
/// (one value per objective each); `noise(k, runs)` gives objective k's run-to-run sd
/// and the test's t quantile.
fn other_targets(
    spec: &Spec,
    objectives: &[Objective],
    ys: &[Vec<f64>],
    tolerance: f64,
    noise: &NoiseOf<'_>,
) -> Vec<OtherTarget> {
    objectives
        .iter()
        .enumerate()
        .skip(1)
        .filter_map(|(k, o)| {
            let value = o.target?;
            let runs: Vec<f64> = ys.iter().filter_map(|r| r.get(k).copied()).collect();
            let (sd, t) = noise(k, &runs);
            let target = calibrate::Target {
                label: o.label(),
                value,
                u: measurement_u(spec, o),
            };
            Some(OtherTarget {
                unit: o.unit.clone(),
                check: calibrate::check(&target, runs, sd, Some(tolerance), t),
            })
        })
        .collect()
}

/// A `calibrate` stage (or the classic chain's follow-up after a failed verification).
#[derive(Clone, Debug, Serialize)]
pub struct CalibrateOut {
    pub method: String,
    /// A follow-up of a failed verification (its runs start from the surface's).
    pub follow_up: bool,
    pub factors: Vec<String>,
    pub ranges: Vec<Range>,
    pub targets: Vec<calibrate::Target>,
    pub units: Vec<String>,
    pub runs_used: usize,
    pub budget: usize,
    pub verified: bool,
    pub reason: String,
    /// It stopped before its budget: no point of its box was plausible (out of reach).
    pub gave_up: bool,
    /// The verified point (else the most promising one), natural units.
    pub point: IndexMap<String, f64>,
    pub coded: Vec<f64>,
    /// Surrogate means at `point`.
    pub predicted: IndexMap<String, f64>,
    /// The surrogates' probability that replicate runs at `point` pass.
    pub probability: f64,
    pub verifications: Vec<VerificationOut>,
    /// Every run in order (natural units), prior ones included.
    pub history: Vec<CalRun>,
    pub noise_sd: IndexMap<String, f64>,
    pub pure_error: IndexMap<String, Option<(f64, usize)>>,
    /// First-order share of each factor in the surrogates' variance.
    pub importance: IndexMap<String, f64>,
    pub solution_set: SolutionSetOut,
}

#[derive(Clone, Debug, Serialize)]
pub struct VerificationOut {
    pub factors: IndexMap<String, f64>,
    pub predicted_probability: f64,
    pub targets: Vec<calibrate::TargetCheck>,
    pub passed: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct CalRun {
    pub round: usize,
    pub purpose: Purpose,
    pub factors: IndexMap<String, f64>,
    pub values: Vec<f64>,
}

/// Where every target is met according to the surrogates, natural units.
#[derive(Clone, Debug, Serialize)]
pub struct SolutionSetOut {
    /// Share of the factor box.
    pub fraction: f64,
    /// [min, max] of each factor over the set (`None`: no sampled point meets them).
    pub ranges: IndexMap<String, Option<[f64; 2]>>,
    pub slices: Vec<SliceOut>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SliceOut {
    pub factors: [String; 2],
    /// Grid values of each factor (natural units).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// probability[i][j] at (x[i], y[j]).
    pub probability: Vec<Vec<f64>>,
}

/// How the campaign ended.
#[derive(Clone, Debug, Serialize)]
pub struct Verdict {
    /// `verified`, `failed` (a verification failed and nothing recovered it),
    /// `unverified` (a calibration's budget ran out), `stopped` (a stage could not
    /// proceed), or `no verification` (the design has none).
    pub status: String,
    pub message: String,
}

impl Verdict {
    pub fn ok(&self) -> bool {
        self.status == "verified" || self.status == "no verification"
    }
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
    pub verdict: Verdict,
}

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
    let pool = LocalPool::new(opts.jobs);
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
    let mut walk = Walk {
        objectives: &objectives,
        alpha: spec.design.iter().find_map(|s| match s {
            Stage::Screen { alpha, .. } => Some(*alpha),
            _ => None,
        }),
        carried: Carried::default(),
    };
    let mut stages: Vec<StageResult> = Vec::new();
    let mut stopped = None;
    for stage in &spec.design {
        // A stage that cannot proceed (a failed run, nothing significant) stops the
        // campaign with its reason; the reports still show every stage before it.
        let kind = StageKind::of(stage);
        match walk.stage(&mut ctx, stage) {
            Ok(mut results) => {
                (ctx.progress)(Event::StageFinished {
                    stage: kind.name().into(),
                });
                stages.append(&mut results);
            }
            Err(e) => {
                stopped = Some(format!("{}: {e}", kind.name()));
                break;
            }
        }
    }
    let verdict = verdict(&stages, stopped.as_deref());
    Ok(Campaign {
        objectives,
        stages,
        runs: ctx.rows,
        fidelity: opts.fidelity.clone(),
        engine: ENGINE_VERSION.into(),
        stopped,
        verdict,
    })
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
        kind: StageKind,
        points: &[Point],
        objectives: &[Objective],
    ) -> Result<Vec<Vec<f64>>, String> {
        let stage = kind.name();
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
                let (particles, simulated_s, uncertainties) = match &rec.outcome {
                    Outcome::Ok {
                        particles,
                        steps,
                        simulated_s,
                        uncertainties,
                        ..
                    } => (
                        (*steps > 0).then_some(*particles),
                        (*steps > 0).then_some(*simulated_s),
                        uncertainties
                            .iter()
                            .filter(|(n, _)| *n == o.response)
                            .map(|(n, u)| (n.clone(), u / o.si_per_unit))
                            .collect(),
                    ),
                    Outcome::Failed { .. } => (None, None, IndexMap::new()),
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
                        uncertainties,
                        particles,
                        simulated_s,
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

/// A number as the reports write it: four significant digits, no float noise.
fn fmt_num(v: f64) -> String {
    crate::units::sig(v, 4)
}

/// Design-Expert's warnings on a reduced response-surface fit: the model is not
/// significant, the predicted R² is negative or far from the adjusted R², the adequate
/// precision (signal to noise) is below 4.
pub fn adequacy(fit: &Fit, alpha: f64) -> Vec<String> {
    let mut out = Vec::new();
    let model_p = fit
        .anova
        .iter()
        .find(|r| r.source == "Model")
        .and_then(|r| r.p);
    if let Some(p) = model_p.filter(|p| *p > alpha) {
        out.push(format!(
            "the model is not significant (p = {} > {alpha}): its optimum is little better than a guess",
            fmt_num(p)
        ));
    }
    let s = &fit.fit;
    if let Some(pr) = s.pred_r2.filter(|v| *v < 0.0) {
        out.push(format!(
            "the predicted R² is negative ({}): the overall mean predicts new runs better than the model",
            fmt_num(pr)
        ));
    }
    if let (Some(adj), Some(pr)) = (s.adj_r2, s.pred_r2) {
        if (adj - pr).abs() > 0.2 {
            out.push(format!(
                "the adjusted R² ({}) and the predicted R² ({}) differ by more than 0.2: a large block effect, an outlier, or a model that does not fit",
                fmt_num(adj),
                fmt_num(pr)
            ));
        }
    }
    if let Some(ap) = s.adeq_precision.filter(|v| *v < 4.0) {
        out.push(format!(
            "the adequate precision is {} < 4: the signal is too weak against the noise to navigate the design space",
            fmt_num(ap)
        ));
    }
    out
}

/// The surface's runs as a calibration's prior data: coded points, one value per
/// objective (the fits' observed responses).
fn surface_prior(runs: &[Vec<f64>], fits: &[Fit]) -> Vec<(Vec<f64>, Vec<f64>)> {
    runs.iter()
        .enumerate()
        .map(|(i, c)| (c.clone(), fits.iter().map(|f| f.runs[i].actual).collect()))
        .collect()
}

/// The replicates and tolerance of the design's `verify` stage (3 and 5 % without one).
fn verify_settings(spec: &Spec) -> (usize, f64) {
    spec.design
        .iter()
        .find_map(|s| match s {
            Stage::Verify {
                replicates,
                tolerance,
                ..
            } => Some((*replicates as usize, *tolerance)),
            _ => None,
        })
        .unwrap_or((3, 0.05))
}

/// Standard uncertainty of an objective's measured value (sd/√n, or sd without n), in
/// the objective's analysis unit; 0 when no sd was given.
fn measurement_u(spec: &Spec, o: &Objective) -> f64 {
    spec.measurements
        .iter()
        .find(|m| m.test == o.test && m.response == o.response && m.at == o.conditions)
        .map_or(0.0, |m| match (m.sd, m.n) {
            (Some(sd), Some(n)) if n > 0 => sd / (n as f64).sqrt() / o.si_per_unit,
            (Some(sd), _) => sd / o.si_per_unit,
            _ => 0.0,
        })
}

/// The calibration targets of the objectives (each must have a measured value).
fn targets(spec: &Spec, objectives: &[Objective]) -> Result<Vec<calibrate::Target>, String> {
    objectives
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let value = o
                .target
                .ok_or_else(|| format!("{} has no measured value to calibrate to", o.label()))?;
            let label = if objectives.iter().filter(|p| p.label() == o.label()).count() > 1 {
                format!("{} #{}", o.label(), k + 1)
            } else {
                o.label()
            };
            Ok(calibrate::Target {
                label,
                value,
                u: measurement_u(spec, o),
            })
        })
        .collect()
}

/// How the campaign ended, from its last verifying stage.
fn verdict(stages: &[StageResult], stopped: Option<&str>) -> Verdict {
    if let Some(why) = stopped {
        return Verdict {
            status: "stopped".into(),
            message: format!("the campaign stopped early: {why}"),
        };
    }
    let last = stages
        .iter()
        .rev()
        .find(|s| matches!(s, StageResult::Verify { .. } | StageResult::Calibrate(_)));
    match last {
        Some(StageResult::Calibrate(c)) => {
            let at = describe_point(&c.point);
            match (c.verified, c.verifications.last()) {
                (true, Some(v)) => Verdict {
                    status: "verified".into(),
                    message: format!(
                        "at {at} after {} runs: {}",
                        c.runs_used,
                        describe_checks(&v.targets, &c.units)
                    ),
                },
                (_, last) => Verdict {
                    status: "unverified".into(),
                    message: format!(
                        "{}; best point {at}{}",
                        c.reason,
                        last.map_or(String::new(), |v| format!(
                            "; last verification: {}",
                            describe_checks(&v.targets, &c.units)
                        ))
                    ),
                },
            }
        }
        Some(StageResult::Verify {
            response,
            unit,
            factors,
            runs,
            mean,
            target,
            relative_error_percent,
            tolerance_percent,
            passed,
            measurement_u,
            consistent,
            others,
            ..
        }) => {
            let mut numbers = format!(
                "{response} mean of {} runs {} {unit} against the measured {}{} {unit} ({} % off, tolerance {} %{}) at {}",
                runs.len(),
                fmt_num(*mean),
                target.map_or("—".into(), fmt_num),
                if *measurement_u > 0.0 {
                    format!(" ± {}", fmt_num(*measurement_u))
                } else {
                    String::new()
                },
                relative_error_percent.map_or("—".into(), fmt_num),
                fmt_num(*tolerance_percent),
                match consistent {
                    Some(false) => "; outside the measurement's uncertainty",
                    _ => "",
                },
                describe_point(factors)
            );
            if !others.is_empty() {
                let checks: Vec<calibrate::TargetCheck> =
                    others.iter().map(|o| o.check.clone()).collect();
                let units: Vec<String> = others.iter().map(|o| o.unit.clone()).collect();
                numbers.push_str(&format!("; {}", describe_checks(&checks, &units)));
            }
            // after a calibration that spent its budget, this verification is its last word
            let unverified = stages.iter().find_map(|s| match s {
                StageResult::Calibrate(c) if !c.follow_up && !c.verified => Some(c.reason.clone()),
                _ => None,
            });
            match (passed, unverified) {
                (Some(true), _) => Verdict {
                    status: "verified".into(),
                    message: numbers,
                },
                (_, Some(reason)) => Verdict {
                    status: "unverified".into(),
                    message: format!("{reason}; at its best point, {numbers}"),
                },
                _ => Verdict {
                    status: "failed".into(),
                    message: numbers,
                },
            }
        }
        _ => Verdict {
            status: "no verification".into(),
            message: "the design has no verification stage".into(),
        },
    }
}

fn describe_point(p: &IndexMap<String, f64>) -> String {
    p.iter()
        .map(|(k, v)| format!("{k} = {}", fmt_num(*v)))
        .collect::<Vec<_>>()
        .join(", ")
}

fn describe_checks(checks: &[calibrate::TargetCheck], units: &[String]) -> String {
    checks
        .iter()
        .zip(units)
        .map(|(t, u)| {
            format!(
                "{} mean {} {u} against {} {u} ({} % off, band ± {} {u}){}",
                t.label,
                fmt_num(t.mean),
                fmt_num(t.target),
                fmt_num(t.relative_error_percent),
                fmt_num(t.band),
                if t.passed { "" } else { ": failed" }
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

impl Ctx<'_> {
    /// Run the calibrator over `factors` (coded to `ranges`), its runs through the store
    /// under `stage`.
    fn calibrate(
        &mut self,
        kind: StageKind,
        objectives: &[Objective],
        factors: &[String],
        ranges: &[Range],
        o: &calibrate::Options,
        follow_up: bool,
    ) -> Result<(CalibrateOut, calibrate::Calibration), String> {
        let targets = targets(self.spec, objectives)?;
        let problem = calibrate::Problem {
            factors: factors.to_vec(),
            targets: targets.clone(),
        };
        let mut eval = |batch: &[calibrate::Proposal]| -> Result<Vec<Vec<f64>>, String> {
            let points: Vec<Point> = batch
                .iter()
                .map(|p| Point {
                    factors: factors.to_vec(),
                    coded: p.coded.clone(),
                    natural: crate::doe::to_natural(&p.coded, ranges),
                })
                .collect();
            self.evaluate(kind, &points, objectives)
        };
        let cal = calibrate::calibrate(&problem, &mut eval, o)?;
        let nat = |c: &[f64]| named(factors, &crate::doe::to_natural(c, ranges));
        let labels: Vec<String> = targets.iter().map(|t| t.label.clone()).collect();
        let per_target = |v: &[f64]| -> IndexMap<String, f64> {
            labels.iter().cloned().zip(v.iter().copied()).collect()
        };
        let ss = &cal.solution_set;
        let out = CalibrateOut {
            method: "bayesian".into(),
            follow_up,
            factors: factors.to_vec(),
            ranges: ranges.to_vec(),
            targets,
            units: objectives.iter().map(|o| o.unit.clone()).collect(),
            runs_used: cal.runs_used,
            budget: cal.budget,
            verified: cal.verified,
            reason: cal.reason.clone(),
            gave_up: cal.gave_up,
            point: nat(&cal.point),
            coded: cal.point.clone(),
            predicted: per_target(&cal.predicted),
            probability: cal.probability,
            verifications: cal
                .verifications
                .iter()
                .map(|v| VerificationOut {
                    factors: nat(&v.coded),
                    predicted_probability: v.predicted_probability,
                    targets: v.targets.clone(),
                    passed: v.passed,
                })
                .collect(),
            history: cal
                .runs
                .iter()
                .map(|r| CalRun {
                    round: r.round,
                    purpose: r.purpose,
                    factors: nat(&r.coded),
                    values: r.values.clone(),
                })
                .collect(),
            noise_sd: per_target(&cal.noise_sd),
            pure_error: labels
                .iter()
                .cloned()
                .zip(cal.pure_error.iter().copied())
                .collect(),
            importance: named(factors, &cal.importance),
            solution_set: SolutionSetOut {
                fraction: ss.fraction,
                ranges: factors
                    .iter()
                    .zip(&ss.ranges)
                    .zip(ranges)
                    .map(|((f, r), range)| {
                        (
                            f.clone(),
                            r.map(|[lo, hi]| {
                                [
                                    crate::doe::to_natural(&[lo], std::slice::from_ref(range))[0],
                                    crate::doe::to_natural(&[hi], std::slice::from_ref(range))[0],
                                ]
                            }),
                        )
                    })
                    .collect(),
                slices: ss
                    .slices
                    .iter()
                    .map(|sl| {
                        let axis = |i: usize| -> Vec<f64> {
                            sl.grid
                                .iter()
                                .map(|g| {
                                    crate::doe::to_natural(&[*g], std::slice::from_ref(&ranges[i]))
                                        [0]
                                })
                                .collect()
                        };
                        SliceOut {
                            factors: [
                                factors[sl.factors[0]].clone(),
                                factors[sl.factors[1]].clone(),
                            ],
                            x: axis(sl.factors[0]),
                            y: axis(sl.factors[1]),
                            probability: sl.probability.clone(),
                        }
                    })
                    .collect(),
            },
        };
        Ok((out, cal))
    }

    /// The `verify` stage after a calibration: its own last verification when it passed
    /// (no new runs), else `replicates` new runs at its best point.
    fn verify_calibrated(
        &mut self,
        out: &CalibrateOut,
        cal: &calibrate::Calibration,
        objectives: &[Objective],
        replicates: usize,
        tolerance: f64,
    ) -> Result<StageResult, String> {
        let primary = &objectives[0];
        let (runs, noise, from_calibration, others) = match cal.verifications.last() {
            Some(v) if v.passed => {
                let others = v.targets.iter().zip(&out.units).skip(1);
                let others = others
                    .map(|(t, unit)| OtherTarget {
                        unit: unit.clone(),
                        check: t.clone(),
                    })
                    .collect();
                (
                    v.targets[0].runs.clone(),
                    v.targets[0].noise_sd,
                    true,
                    others,
                )
            }
            _ => {
                let point = Point {
                    factors: out.factors.clone(),
                    coded: out.coded.clone(),
                    natural: out.point.values().copied().collect(),
                };
                let ys = self.evaluate(StageKind::Verify, &vec![point; replicates], objectives)?;
                let sd = |k: usize, _: &[f64]| (cal.noise_sd.get(k).copied().unwrap_or(0.0), Z95);
                let others = other_targets(self.spec, objectives, &ys, tolerance, &sd);
                (
                    ys.iter().map(|r| r[0]).collect(),
                    cal.noise_sd[0],
                    false,
                    others,
                )
            }
        };
        let mut r = verify_result(
            self.spec,
            primary,
            out.point.clone(),
            runs,
            out.predicted.values().next().copied(),
            tolerance,
            Some((noise, usize::MAX)),
            None,
            from_calibration,
            others,
        );
        // The calibration's own verification decided with every target and its own t;
        // the stage reports that decision rather than re-deciding on the primary alone.
        if let (
            StageResult::Verify {
                passed, consistent, ..
            },
            Some(v),
        ) = (&mut r, cal.verifications.last().filter(|v| v.passed))
        {
            *passed = Some(v.passed);
            *consistent = Some(v.targets.iter().all(|t| t.consistent));
        }
        Ok(r)
    }

    /// The classic chain's verification at the optimisation's optimum; also returns the
    /// runs (one value per objective each).
    fn verify_optimum(
        &mut self,
        objectives: &[Objective],
        optimum: &Optimum,
        surface: Option<&SurfaceFits>,
        replicates: usize,
        tolerance: f64,
        alpha: f64,
    ) -> Result<(StageResult, Vec<Vec<f64>>), String> {
        let Optimum {
            factors,
            natural,
            predicted,
        } = optimum;
        let point = Point {
            factors: factors.to_vec(),
            coded: Vec::new(),
            natural: natural.to_vec(),
        };
        let ys = self.evaluate(StageKind::Verify, &vec![point; replicates], objectives)?;
        let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
        // The primary objective's reduced fit, at the verified setting.
        let level = 1.0 - alpha;
        let interval = surface.and_then(|s| {
            let coded = crate::doe::to_coded(natural, &s.ranges);
            stats::prediction_interval(s.fits.first()?, &coded, y.len(), level)
        });
        // The run-to-run sd: the fit's √MSE (its residual df), else the runs' own.
        let noise_of = |k: usize, runs: &[f64]| {
            surface
                .and_then(|s| s.fits.get(k))
                .and_then(|f| f.mse.map(|m| (m.sqrt(), f.residual_df)))
                .or_else(|| (runs.len() > 1).then(|| (stats::mean_sd(runs).1, runs.len() - 1)))
        };
        let noise = noise_of(0, &y);
        let sd =
            |k: usize, runs: &[f64]| noise_of(k, runs).map_or((0.0, Z95), |(s, df)| (s, t95(df)));
        let others = other_targets(self.spec, objectives, &ys, tolerance, &sd);
        let r = verify_result(
            self.spec,
            &objectives[0],
            named(factors, natural),
            y,
            predicted.first().copied(),
            tolerance,
            noise,
            interval.map(|i| (level, i)),
            false,
            others,
        );
        Ok((r, ys))
    }
}

/// A verification's verdict: the mean within `tolerance` of the target and, when the
/// run-to-run sd is known, consistent with the measurement: |mean − y| ≤ t · √(u² + s²/R)
/// (t at 95 % two-sided with the sd's degrees of freedom; usize::MAX: normal).
#[allow(clippy::too_many_arguments)]
fn verify_result(
    spec: &Spec,
    o: &Objective,
    factors: IndexMap<String, f64>,
    runs: Vec<f64>,
    predicted: Option<f64>,
    tolerance: f64,
    noise: Option<(f64, usize)>,
    interval: Option<(f64, [f64; 2])>,
    from_calibration: bool,
    others: Vec<OtherTarget>,
) -> StageResult {
    let n = runs.len().max(1) as f64;
    let mean = runs.iter().sum::<f64>() / n;
    let rel = o.target.map(|t| 100.0 * (mean - t).abs() / t.abs());
    let u = measurement_u(spec, o);
    let consistent = match (o.target, noise) {
        (Some(t), Some((s, df))) if df > 0 => {
            Some((mean - t).abs() <= t95(df) * (u * u + s * s / n).sqrt())
        }
        _ => None,
    };
    let within = rel.map(|r| r <= tolerance * 100.0);
    StageResult::Verify {
        response: o.label(),
        unit: o.unit.clone(),
        factors,
        runs,
        mean,
        predicted,
        target: o.target,
        relative_error_percent: rel,
        tolerance_percent: tolerance * 100.0,
        passed: within
            .map(|w| w && consistent != Some(false) && others.iter().all(|o| o.check.passed)),
        prediction_level: interval.map_or(0.95, |(l, _)| l),
        prediction_interval: interval.map(|(_, i)| i),
        inside_prediction_interval: interval.map(|(_, [lo, hi])| (lo..=hi).contains(&mean)),
        measurement_u: u,
        noise_sd: noise.map(|(s, _)| s),
        consistent,
        from_calibration,
        others,
    }
}

/// The normal 97.5 % quantile: a two-sided 95 % test with a known sd.
const Z95: f64 = 1.959_964;

/// The two-sided 95 % t quantile with `df` degrees of freedom (usize::MAX: normal).
fn t95(df: usize) -> f64 {
    if df == usize::MAX {
        Z95
    } else {
        stats::dist::t_quantile_upper(0.025, df as f64).unwrap_or(Z95)
    }
}
