//! The model at every measured condition, with replicate seeds, against the measurements.
//!
//! Noise model (docs/diagnose.md): a measurement's standard uncertainty is u = sd/√n when
//! it gives `n`, else its sd, else 0; the simulated value is the mean of R replicate runs
//! with sample sd s (0 for one replicate), pooled as a coefficient of variation over the
//! conditions of the same response ([`sigmas`]). The standardised residual of measured −
//! simulated is z = r / √(u² + s²/R); when that denominator is 0 it is 1 % of |measured| (or 1e-12)
//! and the row says so. χ² = Σ z², ν = N − (parameters fitted to these data), at least 1.

use super::Sim;
use crate::check::Spec;
use crate::plan::run_seed;
use crate::run::execute::{through_store, Job, LocalPool};
use indexmap::IndexMap;
use serde::Serialize;

/// |z| above this fails (a 95 % two-sided band).
pub const PASS_Z: f64 = 2.0;

/// Simulated mean and replicate spread of one measurement.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Simulated {
    pub mean: f64,
    /// Sample standard deviation over the replicates (0 for one).
    pub sd: f64,
    pub replicates: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    pub test: String,
    pub response: String,
    /// Condition values, SI.
    pub at: Vec<(String, f64)>,
    pub measured: f64,
    /// Standard uncertainty of the measured value (sd/√n), SI.
    pub measured_u: f64,
    pub simulated: f64,
    pub simulated_sd: f64,
    pub replicates: usize,
    /// measured − simulated, SI.
    pub residual: f64,
    /// Standard deviation of the residual, √(u² + s²/R) with the pooled s, SI.
    pub sigma: f64,
    pub z: f64,
    pub pass: bool,
    /// True when neither side had an uncertainty and the 1 % floor was used.
    pub floored: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The parameter point simulated (SI).
    pub point: IndexMap<String, f64>,
    pub rows: Vec<Row>,
    pub chi2: f64,
    pub nu: usize,
    pub chi2_nu: f64,
    /// P(χ²_ν > χ²): small when the misfit is larger than the noise explains.
    pub p_value: f64,
    /// √(mean (r/measured)²) over measurements with a non-zero measured value.
    pub rms_relative: f64,
    pub failures: usize,
}

/// The measurements' standard uncertainties.
pub fn measured_u(spec: &Spec) -> Vec<f64> {
    spec.measurements
        .iter()
        .map(|m| {
            let sd = m.sd.unwrap_or(0.0);
            match m.n {
                Some(n) if n > 1 => sd / (n as f64).sqrt(),
                _ => sd,
            }
        })
        .collect()
}

/// The runs of every measured (test, condition) at `point`, R replicates each, through the
/// store; one [`Simulated`] per measurement. A measurement none of whose runs produced the
/// response is an error naming the reason.
pub fn simulate(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    label: &str,
) -> Result<Vec<Simulated>, String> {
    let set: Vec<(String, f64)> = point.iter().map(|(k, v)| (k.clone(), *v)).collect();
    // One group of R jobs per distinct (test, conditions).
    let mut groups: Vec<(String, Vec<(String, f64)>)> = Vec::new();
    let mut group_of = Vec::new();
    for m in &spec.measurements {
        let key = (m.test.clone(), m.at.clone());
        let g = match groups.iter().position(|k| *k == key) {
            Some(g) => g,
            None => {
                groups.push(key);
                groups.len() - 1
            }
        };
        group_of.push(g);
    }
    let r = sim.replicates.max(1);
    let mut jobs = Vec::new();
    for (test, at) in &groups {
        for k in 0..r {
            let req = crate::run::request(
                spec,
                test,
                &set,
                at,
                run_seed(spec.study.seed, k),
                &sim.fidelity,
            )
            .map_err(|e| e.to_string())?;
            jobs.push(Job::new(spec, req, label, k));
        }
    }
    let done = through_store(
        spec,
        sim.store,
        sim.meshes,
        &LocalPool {
            workers: sim.workers,
        },
        label,
        &jobs,
        sim.progress,
    )?;
    spec.measurements
        .iter()
        .zip(&group_of)
        .map(|(m, &g)| {
            let runs = &done[g * r..(g + 1) * r];
            let values: Vec<f64> = runs
                .iter()
                .filter_map(|d| d.record.response(&m.response))
                .filter(|v| v.is_finite())
                .collect();
            if values.is_empty() {
                let why = runs
                    .iter()
                    .find_map(|d| match &d.record.outcome {
                        crate::run::store::Outcome::Failed { reason } => Some(reason.clone()),
                        _ => None,
                    })
                    .unwrap_or_else(|| format!("no response `{}`", m.response));
                return Err(format!(
                    "{}.{} at {}: every run failed ({why})",
                    m.test,
                    m.response,
                    describe_at(&m.at)
                ));
            }
            let (mean, sd) = mean_sd(&values);
            Ok(Simulated {
                mean,
                sd,
                replicates: values.len(),
            })
        })
        .collect()
}

/// Mean and sample standard deviation (0 for fewer than two values).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n.max(1.0);
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, sd)
}

/// `size = 0.5, fill = 0.0005` (SI).
pub fn describe_at(at: &[(String, f64)]) -> String {
    if at.is_empty() {
        return "its only condition".into();
    }
    at.iter()
        .map(|(n, v)| format!("{n} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The standard deviation of each residual: √(u² + s²/R), floored (see the module doc).
/// s is pooled over the measured conditions of the same (test, response) as a coefficient
/// of variation, CV² = Σ (Rᵢ − 1)(sᵢ/mᵢ)² / Σ (Rᵢ − 1), s = CV·|m|: a replicate sd from
/// R = 3 runs has 2 degrees of freedom and alone would make z, and χ², erratic.
pub fn sigmas(spec: &Spec, sims: &[Simulated]) -> Vec<(f64, bool)> {
    let ms = &spec.measurements;
    let cv2: Vec<f64> = ms
        .iter()
        .map(|m| {
            let (mut num, mut df) = (0.0, 0.0);
            for (o, s) in ms.iter().zip(sims) {
                if o.test == m.test && o.response == m.response && s.replicates > 1 && s.mean != 0.0
                {
                    let d = (s.replicates - 1) as f64;
                    num += d * (s.sd / s.mean).powi(2);
                    df += d;
                }
            }
            if df > 0.0 {
                num / df
            } else {
                0.0
            }
        })
        .collect();
    measured_u(spec)
        .iter()
        .zip(ms)
        .zip(sims.iter().zip(&cv2))
        .map(|((u, m), (s, cv2))| {
            let var = u * u + cv2 * s.mean * s.mean / s.replicates.max(1) as f64;
            if var > 0.0 && var.is_finite() {
                (var.sqrt(), false)
            } else {
                ((0.01 * m.value.abs()).max(1e-12), true)
            }
        })
        .collect()
}

/// The comparison of `sims` with the measurements; `fitted` parameters were fitted to them.
pub fn summarise(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sims: &[Simulated],
    fitted: usize,
) -> Comparison {
    summarise_with(spec, point, sims, fitted, None)
}

/// [`summarise`] with the residuals' σ given (one per measurement, with its floored flag)
/// instead of taken from `sims`: a fit or a diagnosis holds one yardstick throughout.
pub fn summarise_with(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sims: &[Simulated],
    fitted: usize,
    sigma: Option<&[(f64, bool)]>,
) -> Comparison {
    let sig = sigma.map_or_else(|| sigmas(spec, sims), <[_]>::to_vec);
    let u = measured_u(spec);
    let rows: Vec<Row> = spec
        .measurements
        .iter()
        .zip(sims)
        .zip(sig.iter().zip(&u))
        .map(|((m, s), (&(sigma, floored), &u))| {
            let residual = m.value - s.mean;
            let z = residual / sigma;
            Row {
                test: m.test.clone(),
                response: m.response.clone(),
                at: m.at.clone(),
                measured: m.value,
                measured_u: u,
                simulated: s.mean,
                simulated_sd: s.sd,
                replicates: s.replicates,
                residual,
                sigma,
                z,
                pass: z.abs() <= PASS_Z,
                floored,
            }
        })
        .collect();
    let chi2: f64 = rows.iter().map(|r| r.z * r.z).sum();
    let nu = rows.len().saturating_sub(fitted).max(1);
    let rel: Vec<f64> = rows
        .iter()
        .filter(|r| r.measured != 0.0)
        .map(|r| (r.residual / r.measured).powi(2))
        .collect();
    let rms_relative = if rel.is_empty() {
        0.0
    } else {
        (rel.iter().sum::<f64>() / rel.len() as f64).sqrt()
    };
    Comparison {
        point: point.clone(),
        failures: rows.iter().filter(|r| !r.pass).count(),
        rows,
        chi2,
        nu,
        chi2_nu: chi2 / nu as f64,
        p_value: chi2_upper_p(chi2, nu as f64),
        rms_relative,
    }
}

/// The σ (and floored flags) a comparison used.
pub fn sigmas_of(c: &Comparison) -> Vec<(f64, bool)> {
    c.rows.iter().map(|r| (r.sigma, r.floored)).collect()
}

/// Upper tail P(χ²_ν > x) (the regularised upper incomplete gamma Q(ν/2, x/2)).
pub fn chi2_upper_p(x: f64, nu: f64) -> f64 {
    if !(x.is_finite() && nu > 0.0) {
        return 0.0;
    }
    if x <= 0.0 {
        return 1.0;
    }
    statrs::function::gamma::gamma_ur(nu / 2.0, x / 2.0).clamp(0.0, 1.0)
}

/// Run the model at `point` and compare.
pub fn compare(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    fitted: usize,
) -> Result<Comparison, String> {
    if spec.measurements.is_empty() {
        return Err("the spec has no measurements (`measure TEST.RESPONSE ...`)".into());
    }
    let sims = simulate(spec, point, sim, "compare")?;
    Ok(summarise(spec, point, &sims, fitted))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_tail_matches_tables() {
        // χ²_{0.95}(ν = 3) = 7.815 and χ²_{0.99}(ν = 10) = 23.209 (NIST/SEMATECH table)
        assert!((chi2_upper_p(7.815, 3.0) - 0.05).abs() < 1e-4);
        assert!((chi2_upper_p(23.209, 10.0) - 0.01).abs() < 1e-4);
        assert_eq!(chi2_upper_p(0.0, 4.0), 1.0);
    }

    #[test]
    fn one_value_has_zero_sd() {
        assert_eq!(mean_sd(&[2.0]), (2.0, 0.0));
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((s - 1.0).abs() < 1e-15);
    }
}
