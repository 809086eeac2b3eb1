//! Model against measurements: `compare` (the calibrated model at every measured
//! condition), `recalibrate` (bounded Levenberg–Marquardt on the free parameters against
//! all measurements together), `catalogue` (candidate physical effects and the probe that
//! ranks them), `history` (misfit over revisions) and `plot` (SVG). Simulations go through
//! the run store ([`crate::run::execute::through_store`]); nothing here touches files.
//! The method is described in docs/diagnose.md.

pub mod catalogue;
pub mod compare;
pub mod history;
pub mod plot;
pub mod recalibrate;
pub mod surface;
pub mod trend;

use crate::run::builtin::Meshes;
use crate::run::execute::Event;
use crate::run::store::Store;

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
    pub progress: &'a (dyn Fn(Event) + Sync),
}

use crate::check::{Spec, Val};
use compare::Comparison;
use indexmap::IndexMap;
use recalibrate::Refit;
use serde::Serialize;
use trend::Trend;

/// Where in its range (coded 0 … 1) a candidate's new parameter is tried before its refit.
pub const SCAN: [f64; 3] = [0.2, 0.5, 0.8];

/// The model form is wrong when the re-calibrated misfit fails the χ² test at this level…
pub const MODEL_FORM_P: f64 = 0.01;
/// …and is this many times the noise (χ²/ν).
pub const MODEL_FORM_CHI2_NU: f64 = 1.5;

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
    /// The point of the refit (SI), the candidate's parameter included.
    pub point: IndexMap<String, f64>,
    pub explanation: String,
    pub spec_lines: Vec<String>,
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
    /// Parameter points simulated in all (each R runs per measured condition).
    pub evaluations: usize,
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
/// parameters, and every applicable catalogue effect probed with a refit.
pub fn diagnose(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    iterations: usize,
) -> Result<Diagnosis, String> {
    let comparison = compare::compare(spec, point, sim, 0)?;
    let trends = trend::trends(&comparison);
    let free = crate::plan::free_parameters(spec);
    // One yardstick for every misfit of the diagnosis: the σ of the compared model (a
    // candidate that only makes the simulations noisier must not look better).
    let sigma = compare::sigmas_of(&comparison);
    let re: Refit = recalibrate::refit(
        spec,
        point,
        &free,
        sim,
        iterations,
        "recalibrate",
        Some(&sigma),
    )?;
    let mut evaluations = 1 + re.evaluations;
    let b = &re.best;
    let model_form_error = b.p_value < MODEL_FORM_P && b.chi2_nu > MODEL_FORM_CHI2_NU;
    let evidence = format!(
        "re-fitting {} against all {} measurements leaves χ² = {:.2} on ν = {} (χ²/ν = {:.2}, P(χ² ≥ this | the model is right) = {:.2e}); {}",
        if free.is_empty() { "no parameter (none free)".to_string() } else { free.join(", ") },
        b.rows.len(),
        b.chi2,
        b.nu,
        b.chi2_nu,
        b.p_value,
        if model_form_error {
            format!("the misfit stays well above the noise (p < {MODEL_FORM_P}, χ²/ν > {MODEL_FORM_CHI2_NU}): the model form is wrong, not only its parameters")
        } else {
            "the measurements are explained within their noise by re-fitted parameters".to_string()
        }
    );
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
    let reads = readings(spec, &trends);
    let size_trend = trends
        .iter()
        .any(|t| t.significant && t.slope < 0.0 && size_conditions(spec).contains(&t.condition));
    let (applied, skipped) = catalogue::candidates(spec);
    let mut candidates = Vec::new();
    for a in applied {
        let mut start = b.point.clone();
        let mut cfree = free.clone();
        let label = format!("probe {}", a.effect);
        if let Some((name, v)) = &a.new_parameter {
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
                if let Ok(sims) = compare::simulate(&a.spec, &q, sim, &label) {
                    let chi2 = compare::summarise_with(&a.spec, &q, &sims, 0, Some(&sigma)).chi2;
                    if chi2 < best.0 {
                        best = (chi2, x);
                    }
                }
            }
            if best.0 < b.chi2 {
                start.insert(name.clone(), best.1);
            }
            cfree.push(name.clone());
        }
        let fit = match recalibrate::refit(
            &a.spec,
            &start,
            &cfree,
            sim,
            iterations,
            &label,
            Some(&sigma),
        ) {
            Ok(f) => f,
            Err(e) => {
                candidates.push(Candidate {
                    effect: a.effect.into(),
                    parameter: a.parameter.clone(),
                    misfit_before: b.chi2,
                    misfit_after: b.chi2,
                    chi2_nu_after: b.chi2_nu,
                    nu_after: b.nu,
                    point: start,
                    explanation: format!("{}; the probe failed: {e}", a.physics),
                    spec_lines: a.spec_lines,
                });
                continue;
            }
        };
        evaluations += fit.evaluations;
        let after = &fit.best;
        let removed = if b.chi2 > 0.0 {
            1.0 - after.chi2 / b.chi2
        } else {
            0.0
        };
        let value = a.new_parameter.as_ref().map_or(String::new(), |(n, _)| {
            let p = &a.spec.parameters[n];
            let (unit, f) = crate::plan::parameter_unit(&a.spec, n);
            format!(
                " at {n} = {:.4} {unit} (range {} .. {})",
                after.point[n] / f,
                p.low / f,
                p.high / f
            )
        });
        let mut explanation = format!(
            "{}. Added{value} with {} re-fitted, χ² falls from {:.2} to {:.2} ({:.0} % of the misfit removed; χ²/ν = {:.2} on ν = {})",
            a.physics,
            if free.is_empty() { "nothing else".to_string() } else { free.join(", ") },
            b.chi2,
            after.chi2,
            100.0 * removed,
            after.chi2_nu,
            after.nu
        );
        if a.size_dependent && size_trend {
            explanation.push_str("; it matches the residual trend with particle size");
        }
        candidates.push(Candidate {
            effect: a.effect.into(),
            parameter: a.parameter.clone(),
            misfit_before: b.chi2,
            misfit_after: after.chi2,
            chi2_nu_after: after.chi2_nu,
            nu_after: after.nu,
            point: after.point.clone(),
            explanation,
            spec_lines: a.spec_lines,
        });
    }
    candidates.sort_by(|x, y| x.misfit_after.total_cmp(&y.misfit_after));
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
        evaluations,
    })
}
