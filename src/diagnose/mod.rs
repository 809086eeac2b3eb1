//! Model against measurements: `compare` (the calibrated model at every measured
//! condition), `recalibrate` (bounded Levenberg–Marquardt on the free parameters against
//! all measurements together), `catalogue` (candidate physical effects and the probe that
//! ranks them), `history` (misfit over revisions) and `plot` (SVG). Simulations go through
//! the run store ([`crate::run::execute::through_store`]); nothing here touches files.
//! The method is described in docs/diagnose.md.

pub mod catalogue;
pub mod compare;
pub mod history;
pub mod identify;
pub mod plot;
pub mod recalibrate;
pub mod surface;
pub mod trend;

use crate::run::builtin::Meshes;
use crate::run::execute::Event;
use crate::run::store::Store;
use std::sync::atomic::AtomicUsize;

/// Where and how the simulations of a comparison run.
pub struct Sim<'a> {
    pub store: &'a dyn Store,
    pub meshes: &'a Meshes,
    /// Simulations at once.
    pub workers: usize,
    pub fidelity: String,
    /// Replicate seeds per measured condition (`plan::run_seed(study seed, r)`, r < R): the
    /// same seeds at every parameter point (common random numbers).
    pub replicates: usize,
    /// [`compare::compare`] adds replicates at failing conditions up to this many.
    pub max_replicates: usize,
    pub progress: &'a (dyn Fn(Event) + Sync),
    /// Simulations computed (not found in the store) so far, in all and per stage.
    pub computed: Computed,
}

/// Simulations computed (not found in the store): in all, and per stage label
/// (`compare`, `recalibrate`, `probe EFFECT`, `separate MODEL`), in the order first met.
#[derive(Default)]
pub struct Computed {
    total: AtomicUsize,
    stages: std::sync::Mutex<IndexMap<String, usize>>,
}

impl Computed {
    pub fn add(&self, stage: &str, n: usize) {
        self.total
            .fetch_add(n, std::sync::atomic::Ordering::Relaxed);
        if let Ok(mut m) = self.stages.lock() {
            *m.entry(stage.to_string()).or_insert(0) += n;
        }
    }
    pub fn total(&self) -> usize {
        self.total.load(std::sync::atomic::Ordering::Relaxed)
    }
    /// Per stage, in the order first met.
    pub fn by_stage(&self) -> IndexMap<String, usize> {
        self.stages.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

use crate::check::{Spec, Val};
use compare::Comparison;
use identify::{Flat, Recommendation};
use indexmap::IndexMap;
use recalibrate::{Lm, Refit, Search};
use serde::Serialize;
use trend::Trend;

/// Where in its range (coded 0 … 1) a candidate's new parameter or knob is tried before
/// its refit.
pub const SCAN: [f64; 3] = [0.2, 0.5, 0.8];

/// The re-calibrated misfit is significant below this χ² p-value when a candidate removes
/// it…
pub const MISFIT_P: f64 = 0.05;
/// …and, with no candidate removing it, below this one and above this χ²/ν.
pub const MODEL_FORM_P: f64 = 0.01;
pub const MODEL_FORM_CHI2_NU: f64 = 1.5;

/// Two fitted models explain the data equally well when their χ² differ by less than
/// this: the 95 % point of χ² on one degree of freedom (a likelihood-ratio test that
/// could not prefer either).
pub const SAME_CHI2: f64 = 3.841;

#[derive(Clone, Debug, Serialize)]
pub struct ModelForm {
    pub model_form_error: bool,
    /// The free parameters re-fitted against all measurements together.
    pub refitted: Vec<String>,
    pub misfit_start: f64,
    /// χ² after re-calibration.
    pub misfit: f64,
    pub nu: usize,
    pub chi2_nu: f64,
    pub p_value: f64,
    pub point: IndexMap<String, f64>,
    pub evidence: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub effect: String,
    pub parameter: String,
    /// χ² of the re-calibrated model without the effect.
    pub misfit_before: f64,
    /// χ² with the effect, the existing parameters re-fitted too (simulated, not predicted).
    pub misfit_after: f64,
    pub chi2_nu_after: f64,
    pub nu_after: usize,
    pub p_value_after: f64,
    /// The misfit is significant before and not after, and the fall exceeds [`SAME_CHI2`].
    pub removes_misfit: bool,
    /// The refit settled the question (verified, decided, or a local search); when not,
    /// `misfit_after` is an upper bound of what the effect can do.
    pub converged: bool,
    /// The refit stopped early: its surrogates predicted a misfit well above the best
    /// converged candidate's ([`recalibrate::Convergence::Outclassed`]); not undecided,
    /// since it cannot rank with that one.
    pub outclassed: bool,
    /// How the refit ended, one sentence.
    pub refit: String,
    /// The point of the refit (SI), the candidate's parameter included.
    pub point: IndexMap<String, f64>,
    /// The fitted size of a shape or size effect (aspect ratio, size spread), when it has one.
    pub knob: Option<(String, f64)>,
    pub explanation: String,
    pub spec_lines: Vec<String>,
    #[serde(skip)]
    pub spec: Option<Spec>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Diagnosis {
    pub comparison: Comparison,
    pub failures: Vec<compare::Row>,
    pub trends: Vec<Trend>,
    pub readings: Vec<String>,
    pub model_form: ModelForm,
    /// The comparison at the re-calibrated point.
    pub recalibrated: Comparison,
    /// Best first.
    pub candidates: Vec<Candidate>,
    pub skipped: Vec<catalogue::Skipped>,
    /// One sentence: what the numbers say.
    pub verdict: String,
    /// Effects whose refits explain the data equally well (within [`SAME_CHI2`] of the
    /// best), when there are two or more.
    pub indistinguishable: Vec<String>,
    /// Candidates whose refit did not converge (and did not fail) and did not remove the
    /// misfit: not excluded by the data.
    pub undecided: Vec<String>,
    /// Re-calibrated parameters the measurements leave loose.
    pub flat: Vec<Flat>,
    /// The measurement that would tell the indistinguishable effects (or the ends of a
    /// flat direction) apart.
    pub recommendation: Option<Recommendation>,
    /// Parameter points simulated in all (each R runs per measured condition).
    pub evaluations: usize,
    /// Simulations asked for (store hits included) and computed.
    pub runs: usize,
    pub simulations: usize,
    /// Simulations computed per stage (`compare`, `recalibrate`, `probe EFFECT`,
    /// `separate MODEL`).
    pub simulations_by_stage: IndexMap<String, usize>,
}

/// Conditions used as a feed's size scale: particle-size variables.
pub fn size_conditions(spec: &Spec) -> Vec<String> {
    let mut out = Vec::new();
    for t in spec.tests.values() {
        for f in t.factories.values() {
            for feed in &f.feeds {
                if let Val::Condition(c) = &feed.scale {
                    if !out.contains(c) {
                        out.push(c.clone());
                    }
                }
            }
        }
    }
    out
}

/// Physical readings of the significant trends.
fn readings(spec: &Spec, trends: &[Trend]) -> Vec<String> {
    let sizes = size_conditions(spec);
    trends
        .iter()
        .filter(|t| t.significant)
        .map(|t| {
            let dir = if t.slope < 0.0 { "smaller" } else { "larger" };
            let mut s = format!(
                "{}.{}: the measured value exceeds the model more as `{}` gets {dir} (dz/d{} = {:.3}, p = {:.2e})",
                t.test, t.response, t.condition, t.condition, t.slope, t.p_value
            );
            if sizes.contains(&t.condition) {
                if t.slope < 0.0 {
                    s.push_str(": the missing effect grows as particles get smaller, a size-dependent force such as cohesion");
                } else {
                    s.push_str(": the missing effect grows with particle size (inertia, wall effects)");
                }
            }
            s
        })
        .collect()
}

/// The whole diagnosis at `point`: comparison, trends, re-calibration of the free
/// parameters, every applicable catalogue effect probed with a refit, the verdict, and
/// what to measure when the data cannot tell the explanations apart.
pub fn diagnose(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    method: recalibrate::Method,
    iterations: usize,
) -> Result<Diagnosis, String> {
    let comparison = compare::compare(spec, point, sim, 0)?;
    let trends = trend::trends(&comparison);
    let free = crate::plan::free_parameters(spec);
    // One yardstick for every misfit of the diagnosis: the noise (σ, degrees of freedom,
    // replicates) of the compared model; a candidate that only makes the simulations
    // noisier must not look better.
    let noise = compare::noise_of(&comparison);
    let mut runs = comparison.runs;
    // the re-calibration: scan + Levenberg–Marquardt at the replicate plan (the
    // calibrator's single runs stopped at a compromise no better than the start in a
    // model-form case, and its candidates then warm-started from them did worse)
    let global = Lm {
        iterations,
        scan: true,
    };
    let re: Refit = recalibrate::refit(
        spec,
        point,
        &free,
        sim,
        &global,
        "recalibrate",
        Some(&noise),
        Default::default(),
    )?;
    let mut evaluations = 1 + re.evaluations;
    let b = &re.best;
    let reads = readings(spec, &trends);
    let size_trend = trends
        .iter()
        .any(|t| t.significant && t.slope < 0.0 && size_conditions(spec).contains(&t.condition));
    let (mut applied, mut skipped) = catalogue::candidates(spec);
    if b.p_value >= MISFIT_P {
        // The re-fitted model explains the measurements: no candidate could remove a
        // misfit or change the verdict, so none is simulated.
        for a in applied.drain(..) {
            skipped.push(catalogue::Skipped {
                effect: a.effect,
                reason: format!(
                    "not probed: the re-fitted model explains the measurements (χ² p = {:.2} ≥ {MISFIT_P})",
                    b.p_value
                ),
            });
        }
    }
    let mut candidates = Vec::new();
    let mut refit_runs = re.runs;
    for a in applied {
        let label = format!("probe {}", a.effect);
        let p = free.len() + usize::from(a.new_parameter.is_some());
        let search: Box<dyn Search> = match method {
            recalibrate::Method::Lm => Box::new(Lm {
                iterations,
                scan: false,
            }),
            // the χ² to beat: the best converged candidate's so far
            m => m.search(
                p,
                iterations,
                sim,
                spec.study.seed,
                candidates
                    .iter()
                    .filter(|c: &&Candidate| c.spec.is_some() && c.converged)
                    .map(|c| c.misfit_after)
                    .reduce(f64::min),
                Some(recalibrate::DECIDED_P),
            ),
        };
        let run = |a: &catalogue::Applied| {
            probe(
                spec,
                a,
                &re,
                &free,
                sim,
                search.as_ref(),
                &label,
                &noise,
                size_trend,
            )
        };
        let (mut c, evals, r) = run(&a);
        evaluations += evals;
        refit_runs += r;
        // A probe whose runs failed (an unstable simulation at an extreme of the new
        // parameter's range) is tried again over a range halved towards its start, at
        // most PROBE_RETRIES times; the failures are said either way.
        let mut tried = a;
        let mut failures: Vec<String> = Vec::new();
        while c.spec.is_none() && failures.len() < PROBE_RETRIES {
            let Some(n) = catalogue::narrowed(&tried) else {
                break;
            };
            failures.push(format!(
                "over {}: {}",
                range_of(&tried),
                failure_reason(&c.explanation)
            ));
            let (c2, e2, r2) = run(&n);
            evaluations += e2;
            refit_runs += r2;
            c = c2;
            tried = n;
        }
        if !failures.is_empty() {
            c.explanation = if c.spec.is_some() {
                format!(
                    "{}; refitted over {} after the refit failed {}",
                    c.explanation,
                    range_of(&tried),
                    failures.join("; then ")
                )
            } else {
                failures.push(format!(
                    "over {}: {}",
                    range_of(&tried),
                    failure_reason(&c.explanation)
                ));
                format!(
                    "{}; excluded: the probe failed at every range tried ({})",
                    tried.physics,
                    failures.join("; ")
                )
            };
        }
        candidates.push(c);
    }
    candidates.sort_by(|x, y| x.misfit_after.total_cmp(&y.misfit_after));
    let significant = b.p_value < MISFIT_P;
    let removing: Vec<&Candidate> = candidates.iter().filter(|c| c.removes_misfit).collect();
    let large = b.p_value < MODEL_FORM_P && b.chi2_nu > MODEL_FORM_CHI2_NU;
    let model_form_error = (significant && !removing.is_empty()) || large;
    let best = candidates.first();
    let indistinguishable: Vec<String> = match best {
        Some(top) if model_form_error => candidates
            .iter()
            .filter(|c| {
                c.misfit_after - top.misfit_after < SAME_CHI2 && c.misfit_after < b.chi2 - SAME_CHI2
            })
            .map(|c| c.effect.clone())
            .collect(),
        _ => Vec::new(),
    };
    let indistinguishable = if indistinguishable.len() >= 2 {
        indistinguishable
    } else {
        Vec::new()
    };
    // Unconverged refits that did not remove the misfit: their misfit is an upper bound,
    // so the effect is not excluded.
    let undecided: Vec<String> = candidates
        .iter()
        .filter(|c| {
            c.spec.is_some()
                && !c.converged
                && !c.outclassed
                && !c.removes_misfit
                && !indistinguishable.contains(&c.effect)
        })
        .map(|c| c.effect.clone())
        .collect();
    let evidence = format!(
        "re-fitting {} against all {} measurements leaves χ² = {:.2} on ν = {} (χ²/ν = {:.2}, P(χ² ≥ this | the model is right) = {:.2e}); {}",
        if free.is_empty() { "no parameter (none free)".to_string() } else { free.join(", ") },
        b.rows.len(),
        b.chi2,
        b.nu,
        b.chi2_nu,
        b.p_value,
        if !significant {
            "the measurements are explained within their noise by re-fitted parameters".to_string()
        } else if model_form_error {
            format!("the misfit is significant (p < {MISFIT_P}{}): the model form is wrong, not only its parameters",
                if removing.is_empty() { format!(", χ²/ν > {MODEL_FORM_CHI2_NU}") } else { ", and a catalogue effect removes it".into() })
        } else {
            format!("the misfit is marginal (p < {MISFIT_P}, but not below {MODEL_FORM_P} with χ²/ν > {MODEL_FORM_CHI2_NU}) and no catalogue effect removes it: no model-form error is claimed")
        }
    );
    let verdict = if !model_form_error {
        if significant {
            "no model-form error shown: the misfit left after re-fitting is marginal and no catalogue effect removes it".to_string()
        } else {
            format!(
                "no model-form error: re-fitted {} explain the measurements within their noise",
                if free.is_empty() {
                    "parameters (none free)".to_string()
                } else {
                    free.join(", ")
                }
            )
        }
    } else if removing.is_empty() {
        "model-form error, and no catalogue effect explains the misfit: the missing physics is outside the catalogue (or the measurements have an error the noise model does not know)".to_string()
    } else if indistinguishable.len() >= 2 {
        format!("model-form error; the data cannot tell apart {} (their refits lie within Δχ² < {SAME_CHI2} of each other)", indistinguishable.join(", "))
    } else {
        format!(
            "model-form error; {} explains it (χ² {:.2} → {:.2})",
            removing[0].effect, b.chi2, removing[0].misfit_after
        )
    };
    let verdict = if undecided.is_empty() {
        verdict
    } else {
        format!(
            "{verdict}; not excluded: {} (the refit did not converge, its misfit is an upper bound)",
            undecided.join(", ")
        )
    };
    let model_form = ModelForm {
        model_form_error,
        refitted: free.clone(),
        misfit_start: re.start.chi2,
        misfit: b.chi2,
        nu: b.nu,
        chi2_nu: b.chi2_nu,
        p_value: b.p_value,
        point: b.point.clone(),
        evidence,
    };
    let flat = identify::flat_directions(spec, &free, &re);
    let recommendation = if indistinguishable.len() >= 2 {
        let models: Vec<identify::Model> = candidates
            .iter()
            .filter(|c| indistinguishable.contains(&c.effect))
            .filter_map(|c| {
                c.spec.as_ref().map(|s| identify::Model {
                    label: c.effect.clone(),
                    spec: s.clone(),
                    point: c.point.clone(),
                })
            })
            .collect();
        identify::recommend(spec, &models, sim, &noise)?
    } else if let Some(f) = flat.first() {
        let models: Vec<identify::Model> = f
            .ends
            .iter()
            .map(|(label, p)| identify::Model {
                label: label.clone(),
                spec: spec.clone(),
                point: p.clone(),
            })
            .collect();
        identify::recommend(spec, &models, sim, &noise)?
    } else {
        None
    };
    if let Some(r) = &recommendation {
        evaluations += r.models;
        runs += r.runs;
    }
    runs += refit_runs;
    Ok(Diagnosis {
        failures: comparison
            .rows
            .iter()
            .filter(|r| !r.pass)
            .cloned()
            .collect(),
        comparison,
        trends,
        readings: reads,
        model_form,
        recalibrated: re.best.clone(),
        candidates,
        skipped,
        verdict,
        indistinguishable,
        undecided,
        flat,
        recommendation,
        evaluations,
        runs,
        simulations: sim.computed.total(),
        simulations_by_stage: sim.computed.by_stage(),
    })
}

/// A failed probe is retried over a narrower range at most this many times.
pub const PROBE_RETRIES: usize = 2;

/// The new parameter's range of a candidate, in its unit ("0.05 .. 0.95").
fn range_of(a: &catalogue::Applied) -> String {
    match &a.new_parameter {
        Some((n, _)) => {
            let p = &a.spec.parameters[n];
            format!(
                "{n} {} .. {}",
                in_unit(&a.spec, n, p.low),
                in_unit(&a.spec, n, p.high)
            )
        }
        None => "its range".into(),
    }
}

/// What made a probe fail, from its explanation.
fn failure_reason(explanation: &str) -> &str {
    explanation
        .split_once("the probe failed: ")
        .map_or(explanation, |x| x.1)
}

/// `x` in the unit of parameter `name`'s range, with the unit.
pub fn in_unit(spec: &Spec, name: &str, x: f64) -> String {
    let (unit, f) = crate::plan::parameter_unit(spec, name);
    if unit.is_empty() {
        format!("{:.4}", x / f)
    } else {
        format!("{:.4} {unit}", x / f)
    }
}

/// One candidate. With the calibrator (a global search): its new parameter, or its knob
/// as one more coded dimension, fitted with the existing free parameters, warm-started
/// from the re-calibration's runs when the effect has an "off" value (at it the candidate
/// *is* the re-calibrated model, so those runs are its runs too). With a local search:
/// its size scanned first (the spec rebuilt at each knob value), then the local refit
/// from the best scanned point. Returns the candidate, the parameter points simulated and
/// the runs asked for.
#[allow(clippy::too_many_arguments)]
fn probe(
    spec: &Spec,
    a: &catalogue::Applied,
    re: &Refit,
    free: &[String],
    sim: &Sim,
    search: &dyn Search,
    label: &str,
    noise: &[compare::Noise],
    size_trend: bool,
) -> (Candidate, usize, usize) {
    let b = &re.best;
    let mut evaluations = 0;
    let per_point = compare::plan_runs(
        spec,
        &noise.iter().map(|n| n.replicates).collect::<Vec<_>>(),
    );
    let mut start = b.point.clone();
    let mut cfree = free.to_vec();
    let mut cspec = a.spec.clone();
    let mut lines = a.spec_lines.clone();
    let mut knob = None;
    let chi2_at = |s: &Spec, q: &IndexMap<String, f64>| -> Option<f64> {
        let plan: Vec<usize> = noise.iter().map(|n| n.replicates).collect();
        compare::simulate_plan(s, q, sim, label, &plan)
            .ok()
            .map(|sims| compare::summarise_with(s, q, &sims, 0, Some(noise)).chi2)
    };
    let global = search.global();
    if let Some((name, v)) = a.new_parameter.as_ref().filter(|_| !global) {
        // The effect's size is unknown and its response may be far from linear: scan
        // its range before the local refit, and start from the best scanned value.
        start.insert(name.clone(), *v);
        let p = &a.spec.parameters[name];
        let mut best = (f64::INFINITY, *v);
        for u in SCAN {
            let x = p.low + u * (p.high - p.low);
            let mut q = start.clone();
            q.insert(name.clone(), x);
            evaluations += 1;
            if let Some(chi2) = chi2_at(&a.spec, &q) {
                if chi2 < best.0 {
                    best = (chi2, x);
                }
            }
        }
        if best.0 < b.chi2 {
            start.insert(name.clone(), best.1);
        }
    }
    // the coded position of the effect's "off" value in its new dimension, when it has one
    let mut off: Option<f64> = None;
    if let Some((name, v)) = &a.new_parameter {
        start.entry(name.clone()).or_insert(*v);
        cfree.push(name.clone());
        let p = &a.spec.parameters[name];
        off = Some(((v - p.low) / (p.high - p.low)).clamp(0.0, 1.0));
    }
    if let (Some(k), false) = (&a.knob, global) {
        // Scan the knob (the spec rebuilt at each value), then one parabolic step
        // through the three best values.
        let mut tried: Vec<(f64, f64, Spec, Vec<String>)> = Vec::new();
        let at = |x: f64, tried: &mut Vec<(f64, f64, Spec, Vec<String>)>, evals: &mut usize| {
            if let Ok((s, l)) = (k.build)(spec, x) {
                *evals += 1;
                let chi2 = chi2_at(&s, &start).unwrap_or(f64::INFINITY);
                tried.push((x, chi2, s, l));
            }
        };
        for u in SCAN {
            at(k.low + u * (k.high - k.low), &mut tried, &mut evaluations);
        }
        if tried.len() == 3 {
            if let Some(x) = parabola_min(
                [tried[0].0, tried[1].0, tried[2].0],
                [tried[0].1, tried[1].1, tried[2].1],
            ) {
                let x = x.clamp(k.low, k.high);
                if tried
                    .iter()
                    .all(|t| (t.0 - x).abs() > 0.02 * (k.high - k.low))
                {
                    at(x, &mut tried, &mut evaluations);
                }
            }
        }
        if let Some(t) = tried.into_iter().min_by(|x, y| x.1.total_cmp(&y.1)) {
            knob = Some((k.name.to_string(), t.0));
            cspec = t.2;
            lines = t.3;
        }
    }
    let failed = |e: String, start: IndexMap<String, f64>| Candidate {
        effect: a.effect.into(),
        parameter: a.parameter.clone(),
        misfit_before: b.chi2,
        misfit_after: b.chi2,
        chi2_nu_after: b.chi2_nu,
        nu_after: b.nu,
        p_value_after: b.p_value,
        removes_misfit: false,
        converged: false,
        outclassed: false,
        refit: "failed".into(),
        point: start,
        knob: None,
        explanation: format!("{}; the probe failed: {e}", a.physics),
        spec_lines: a.spec_lines.clone(),
        spec: None,
    };
    let fitted_knob = a.knob.as_ref().filter(|_| global);
    if let Some(k) = fitted_knob {
        off = k
            .off
            .map(|x| ((x - k.low) / (k.high - k.low)).clamp(0.0, 1.0));
    }
    // The warm start: the re-calibration's runs (and its plan means at its best point)
    // are the candidate's at its off value. So are the re-calibrated model's replicate
    // runs at its best point (store hits: its plan ran seeds 0 … R − 1 there), the runs a
    // cold calibration makes first at its start; a failure to read them only loses the
    // saving.
    let start_runs: Vec<Vec<f64>> = match off.filter(|_| global) {
        Some(_) => {
            let pts: Vec<(IndexMap<String, f64>, usize)> =
                (0..sim.replicates).map(|k| (b.point.clone(), k)).collect();
            compare::run_points(spec, &pts, sim, label).unwrap_or_default()
        }
        None => Vec::new(),
    };
    let warm = off.filter(|_| global).map(|c| recalibrate::Warm {
        runs: re
            .singles
            .iter()
            .map(|(u, v)| {
                let mut w = u.clone();
                w.push(c);
                (w, v.clone())
            })
            .collect(),
        start: Some(
            b.rows
                .iter()
                .map(|r| compare::Simulated {
                    mean: r.simulated,
                    sd: r.simulated_sd,
                    replicates: r.replicates,
                })
                .collect(),
        ),
        start_runs,
    });
    // a knob's fit rebuilds the spec the probe was made from
    let fit_spec = if fitted_knob.is_some() { spec } else { &cspec };
    let extra = recalibrate::Extra {
        knob: fitted_knob,
        warm: warm.as_ref(),
    };
    let fit = match recalibrate::refit(
        fit_spec,
        &start,
        &cfree,
        sim,
        search,
        label,
        Some(noise),
        extra,
    ) {
        Ok(f) => f,
        Err(e) => return (failed(e, start), evaluations, evaluations * per_point),
    };
    if let (Some(k), Some(x)) = (fitted_knob, fit.knob) {
        match (k.build)(spec, x) {
            Ok((s, l)) => {
                cspec = s;
                lines = l;
                knob = Some((k.name.to_string(), x));
            }
            Err(e) => return (failed(e, start), evaluations, evaluations * per_point),
        }
    }
    let runs = evaluations * per_point + fit.runs;
    evaluations += fit.evaluations;
    let after = &fit.best;
    // a knob scanned outside the fit is fitted too: one more parameter against the data
    let (nu_after, p_after) = if knob.is_some() && fitted_knob.is_none() {
        let nu = after.nu.saturating_sub(1).max(1);
        (nu, compare::chi2_upper_p(after.chi2, nu as f64))
    } else {
        (after.nu, after.p_value)
    };
    let removes_misfit =
        b.p_value < MISFIT_P && p_after >= MISFIT_P && b.chi2 - after.chi2 > SAME_CHI2;
    let value = match (&a.new_parameter, &knob) {
        (Some((n, _)), _) => {
            let p = &cspec.parameters[n];
            format!(
                " at {n} = {} (range {} .. {})",
                in_unit(&cspec, n, after.point[n]),
                in_unit(&cspec, n, p.low),
                in_unit(&cspec, n, p.high)
            )
        }
        (None, Some((name, x))) => {
            let k = a.knob.as_ref();
            format!(
                " at {name} {x:.3} (fitted over {} .. {})",
                k.map_or(0.0, |k| k.low),
                k.map_or(0.0, |k| k.high)
            )
        }
        _ => String::new(),
    };
    let converged = fit.convergence.settled();
    let outclassed = matches!(fit.convergence, recalibrate::Convergence::Outclassed { .. });
    let change = if after.chi2 < b.chi2 - SAME_CHI2 {
        format!(
            "χ² falls from {:.2} to {:.2} ({:.0} % of the misfit removed)",
            b.chi2,
            after.chi2,
            100.0 * (1.0 - after.chi2 / b.chi2.max(1e-300))
        )
    } else if outclassed {
        format!(
            "χ² {:.2} → {:.2} before the refit stopped: it cannot rank with the best candidate",
            b.chi2, after.chi2
        )
    } else if !converged {
        format!(
            "χ² {:.2} → {:.2}: no significant change yet, and the refit did not converge: undecided",
            b.chi2, after.chi2
        )
    } else {
        format!(
            "χ² {:.2} → {:.2}: no significant change (less than {SAME_CHI2}); the data give no evidence for this effect at the sizes tried, which does not show it is absent",
            b.chi2, after.chi2
        )
    };
    let mut explanation =
        format!(
        "{}. Added{value} with {} re-fitted: {change}; χ²/ν = {:.2} on ν = {nu_after}, p = {:.2e}; refit {}",
        a.physics,
        if free.is_empty() { "nothing else".to_string() } else { free.join(", ") },
        after.chi2 / nu_after as f64,
        p_after,
        fit.convergence.sentence()
    );
    if a.size_dependent && size_trend {
        explanation.push_str("; it matches the residual trend with particle size");
    }
    (
        Candidate {
            effect: a.effect.into(),
            parameter: a.parameter.clone(),
            misfit_before: b.chi2,
            misfit_after: after.chi2,
            chi2_nu_after: after.chi2 / nu_after as f64,
            nu_after,
            p_value_after: p_after,
            removes_misfit,
            converged,
            outclassed,
            refit: fit.convergence.sentence(),
            point: after.point.clone(),
            knob,
            explanation,
            spec_lines: lines,
            spec: Some(cspec),
        },
        evaluations,
        runs,
    )
}

/// The minimum of the parabola through three points, when it opens upwards.
fn parabola_min(x: [f64; 3], y: [f64; 3]) -> Option<f64> {
    if !y.iter().all(|v| v.is_finite()) {
        return None;
    }
    let d = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2]);
    if d == 0.0 {
        return None;
    }
    let a = (x[2] * (y[1] - y[0]) + x[1] * (y[0] - y[2]) + x[0] * (y[2] - y[1])) / d;
    let b =
        (x[2] * x[2] * (y[0] - y[1]) + x[1] * x[1] * (y[2] - y[0]) + x[0] * x[0] * (y[1] - y[2]))
            / d;
    (a > 0.0).then(|| -b / (2.0 * a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parabola_through_a_square() {
        // y = (x − 0.3)² + 1 through x = 0, 0.5, 1: minimum at 0.3 (exact for a parabola)
        let f = |x: f64| (x - 0.3) * (x - 0.3) + 1.0;
        let m = parabola_min([0.0, 0.5, 1.0], [f(0.0), f(0.5), f(1.0)]).unwrap();
        assert!((m - 0.3).abs() < 1e-12, "{m}");
        assert!(parabola_min([0.0, 0.5, 1.0], [0.0, 1.0, 0.0]).is_none());
    }
}
