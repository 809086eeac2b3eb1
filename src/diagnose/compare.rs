//! The model at every measured condition, with replicate seeds, against the measurements.
//!
//! Noise model (docs/diagnose.md, "Noise model and misfit"): a measurement's standard
//! uncertainty is u = sd/√n when it gives `n` (estimated on n − 1 degrees of freedom), else
//! its sd (taken as known), else 0. The simulated value is the mean of R replicate runs.
//! Its scatter s is pooled over the conditions of the same (test, response) as a
//! coefficient of variation, unless Bartlett's test says the conditions scatter unequally
//! (p < [`HETERO_ALPHA`]): then each its own sd ([`sigmas`]). The residual measured − simulated has σ = √(u² + s²/R), with effective
//! degrees of freedom by Welch–Satterthwaite; t = r/σ is referred to Student's t on them
//! and reported as the normal score z of the same two-sided tail probability, so a
//! scatter estimated from few runs does not pass for a known one. χ² = Σ z², ν = N −
//! (parameters fitted to these data), at least 1. [`compare`] adds replicates where a
//! measurement fails or is inconclusive (|t| > 2), up to [`Sim::max_replicates`]: a
//! failure from a poor estimate of the scatter goes away with more runs, a real misfit
//! stays and is confirmed.

use super::Sim;
use crate::check::Spec;
use crate::plan::run_seed;
use crate::run::execute::{through_store, Job, LocalPool};
pub use crate::stats::mean_sd;
use indexmap::IndexMap;
use serde::Serialize;

/// |z| above this fails (a 95 % two-sided band).
pub const PASS_Z: f64 = 2.0;

/// The conditions of a response scatter each their own, not with a pooled coefficient of
/// variation, when Bartlett's test of equal CVs gives p below this.
pub const HETERO_ALPHA: f64 = 0.05;

/// Simulated mean and replicate spread of one measurement.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Simulated {
    pub mean: f64,
    /// Sample standard deviation over the replicates (0 for one).
    pub sd: f64,
    pub replicates: usize,
}

/// Which replicate scatter a residual's σ uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scatter {
    /// The coefficient of variation pooled over the conditions of the same response.
    Pooled,
    /// The condition's own sample sd (it scatters significantly more than the others).
    Own,
    /// No replicate scatter (one run, or all runs equal).
    None,
}

/// The noise of one residual: its σ, the effective degrees of freedom of σ² (infinite
/// when every part of it is known), and the replicates it was estimated from.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    pub sigma: f64,
    pub df: f64,
    pub floored: bool,
    pub scatter: Scatter,
    /// Replicate runs per condition planned for this measurement.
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
    /// Standard deviation of the residual, √(u² + s²/R), SI.
    pub sigma: f64,
    /// Which simulated scatter σ uses.
    pub scatter: Scatter,
    /// Effective degrees of freedom of σ² (Welch–Satterthwaite); null when σ is known.
    pub df: Option<f64>,
    /// residual / σ, referred to Student's t on `df`.
    pub t: f64,
    /// The normal score with the two-sided tail probability of `t`: N(0, 1) under the model.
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
    /// Simulations behind this comparison (runs of every measured condition).
    pub runs: usize,
}

/// The measurements' standard uncertainties and the degrees of freedom of each (n − 1
/// when the sd is of n repeats, infinite when the sd is given alone or is 0).
pub fn measured_u(spec: &Spec) -> Vec<(f64, f64)> {
    spec.measurements
        .iter()
        .map(|m| {
            let sd = m.sd.unwrap_or(0.0);
            match m.n {
                Some(n) if n > 1 && sd > 0.0 => (sd / (n as f64).sqrt(), (n - 1) as f64),
                _ => (sd, f64::INFINITY),
            }
        })
        .collect()
}

/// A test and condition values (SI).
pub type Place = (String, Vec<(String, f64)>);

/// The distinct measured (test, conditions) and the group of each measurement.
fn groups(spec: &Spec) -> (Vec<Place>, Vec<usize>) {
    let mut groups: Vec<Place> = Vec::new();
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
    (groups, group_of)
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
    let plan = vec![sim.replicates.max(1); spec.measurements.len()];
    simulate_plan(spec, point, sim, label, &plan)
}

/// [`simulate`] with `plan[i]` replicates for measurement i (a condition measured by
/// several responses runs the most any of them asks for), seeds `run_seed(seed, 0..R)`.
pub fn simulate_plan(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    label: &str,
    plan: &[usize],
) -> Result<Vec<Simulated>, String> {
    let (groups, group_of) = groups(spec);
    let mut reps = vec![1usize; groups.len()];
    for (&g, &r) in group_of.iter().zip(plan) {
        reps[g] = reps[g].max(r);
    }
    let runs = run_groups(spec, point, sim, label, &groups, &reps)?;
    spec.measurements
        .iter()
        .zip(&group_of)
        .map(|(m, &g)| {
            let runs = &runs[g];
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

/// `jobs` through the store on the local pool; counts the computed ones in `sim.computed`.
fn run_jobs(
    spec: &Spec,
    sim: &Sim,
    label: &str,
    jobs: &[Job],
) -> Result<Vec<crate::run::execute::Done>, String> {
    let done = through_store(
        spec,
        sim.store,
        sim.meshes,
        &LocalPool::new(sim.workers),
        label,
        jobs,
        sim.progress,
    )?;
    sim.computed
        .add(label, done.iter().filter(|d| !d.cached).count());
    Ok(done)
}

/// The runs of `groups` (test, condition values) at `point`, `reps[g]` replicates of
/// group g with seeds `run_seed(seed, 0..R)`, through the store; counts the computed ones
/// in `sim.computed`.
pub fn run_groups(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    label: &str,
    groups: &[Place],
    reps: &[usize],
) -> Result<Vec<Vec<crate::run::execute::Done>>, String> {
    let set: Vec<(String, f64)> = point.iter().map(|(k, v)| (k.clone(), *v)).collect();
    let mut jobs = Vec::new();
    for ((test, at), &r) in groups.iter().zip(reps) {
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
    let done = run_jobs(spec, sim, label, &jobs)?;
    let mut it = done.into_iter();
    Ok(reps
        .iter()
        .map(|&r| it.by_ref().take(r).collect())
        .collect())
}

/// One run of every measured condition at each of `points` (a parameter point and the
/// replicate index r of its seed `run_seed(seed, r)`), all in one batch through the
/// store: per point, the value of each measurement. A failed run is an error.
pub fn run_points(
    spec: &Spec,
    points: &[(IndexMap<String, f64>, usize)],
    sim: &Sim,
    label: &str,
) -> Result<Vec<Vec<f64>>, String> {
    let (groups, group_of) = groups(spec);
    let mut jobs = Vec::new();
    for (point, k) in points {
        let set: Vec<(String, f64)> = point.iter().map(|(a, v)| (a.clone(), *v)).collect();
        for (test, at) in &groups {
            let req = crate::run::request(
                spec,
                test,
                &set,
                at,
                run_seed(spec.study.seed, *k),
                &sim.fidelity,
            )
            .map_err(|e| e.to_string())?;
            jobs.push(Job::new(spec, req, label, *k));
        }
    }
    let done = run_jobs(spec, sim, label, &jobs)?;
    let g = groups.len();
    (0..points.len())
        .map(|p| {
            spec.measurements
                .iter()
                .zip(&group_of)
                .map(|(m, &k)| {
                    let d = &done[p * g + k];
                    d.record
                        .response(&m.response)
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            let why = match &d.record.outcome {
                                crate::run::store::Outcome::Failed { reason } => reason.clone(),
                                _ => format!("no response `{}`", m.response),
                            };
                            format!(
                                "{}.{} at {}: a run failed ({why})",
                                m.test,
                                m.response,
                                describe_at(&m.at)
                            )
                        })
                })
                .collect()
        })
        .collect()
}

/// Runs a plan costs: the most replicates asked for at each distinct measured condition.
pub fn plan_runs(spec: &Spec, plan: &[usize]) -> usize {
    let (groups, group_of) = groups(spec);
    let mut reps = vec![0usize; groups.len()];
    for (&g, &r) in group_of.iter().zip(plan) {
        reps[g] = reps[g].max(r);
    }
    reps.iter().sum()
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

/// Bartlett's test of equal variances: `parts` are (degrees of freedom, variance) of k ≥ 2
/// groups; T = (Σν) ln s_p² − Σ νᵢ ln sᵢ², divided by C = 1 + (Σ 1/νᵢ − 1/Σν)/(3(k − 1)),
/// is χ² on k − 1 under equal variances. The p-value; 0 when a variance is 0.
pub fn bartlett_p(parts: &[(f64, f64)]) -> f64 {
    let k = parts.len();
    if k < 2 {
        return 1.0;
    }
    if parts.iter().any(|p| p.1 <= 0.0) {
        return 0.0;
    }
    let n: f64 = parts.iter().map(|p| p.0).sum();
    let sp = parts.iter().map(|p| p.0 * p.1).sum::<f64>() / n;
    let t = n * sp.ln() - parts.iter().map(|p| p.0 * p.1.ln()).sum::<f64>();
    let c = 1.0 + (parts.iter().map(|p| 1.0 / p.0).sum::<f64>() - 1.0 / n) / (3.0 * (k - 1) as f64);
    chi2_upper_p((t / c).max(0.0), (k - 1) as f64)
}

/// The noise of each residual (see the module doc). The simulated scatter of measurement
/// i is the coefficient of variation pooled over the conditions of the same (test,
/// response), CV² = Σ (Rⱼ − 1)(sⱼ/mⱼ)² / Σ (Rⱼ − 1), s = CV·|m|, on Σ (Rⱼ − 1) degrees of
/// freedom, when Bartlett's test does not reject equal CVs at [`HETERO_ALPHA`]; else each
/// condition's own sample sd on Rᵢ − 1 (a condition without replicates takes the pool of
/// the others). σ² = u² + s²/R and its effective degrees of freedom
/// ν = σ⁴ / (u⁴/ν_u + (s²/R)²/ν_s) (Welch–Satterthwaite).
pub fn sigmas(spec: &Spec, sims: &[Simulated]) -> Vec<Noise> {
    let ms = &spec.measurements;
    let part = |j: usize| -> Option<(f64, f64)> {
        let s = &sims[j];
        (s.replicates > 1 && s.mean != 0.0)
            .then(|| ((s.replicates - 1) as f64, (s.sd / s.mean).powi(2)))
    };
    measured_u(spec)
        .iter()
        .enumerate()
        .map(|(i, &(u, df_u))| {
            let m = &ms[i];
            let s = &sims[i];
            let parts: Vec<(f64, f64)> = ms
                .iter()
                .enumerate()
                .filter(|(_, o)| o.test == m.test && o.response == m.response)
                .filter_map(|(j, _)| part(j))
                .collect();
            let df: f64 = parts.iter().map(|p| p.0).sum();
            let pooled_cv2 = if df > 0.0 {
                parts.iter().map(|p| p.0 * p.1).sum::<f64>() / df
            } else {
                0.0
            };
            let equal = parts.len() >= 2 && bartlett_p(&parts) >= HETERO_ALPHA;
            let own_var = s.sd * s.sd;
            let (scatter, var_s, df_s) = match part(i) {
                Some(_) if equal => (Scatter::Pooled, pooled_cv2 * s.mean * s.mean, df),
                Some((d, _)) => (Scatter::Own, own_var, d),
                None if df > 0.0 && s.mean != 0.0 => {
                    (Scatter::Pooled, pooled_cv2 * s.mean * s.mean, df)
                }
                None if s.replicates > 1 && own_var > 0.0 => {
                    (Scatter::Own, own_var, (s.replicates - 1) as f64)
                }
                None => (Scatter::None, 0.0, f64::INFINITY),
            };
            let (scatter, var_s) = if var_s > 0.0 {
                (scatter, var_s)
            } else {
                (Scatter::None, 0.0)
            };
            let a = u * u;
            let b = var_s / s.replicates.max(1) as f64;
            let var = a + b;
            let replicates = s.replicates.max(1);
            if var > 0.0 && var.is_finite() {
                let den = a * a / df_u + b * b / df_s;
                let df = if den > 0.0 {
                    var * var / den
                } else {
                    f64::INFINITY
                };
                Noise {
                    sigma: var.sqrt(),
                    df,
                    floored: false,
                    scatter,
                    replicates,
                }
            } else {
                Noise {
                    sigma: (0.01 * m.value.abs()).max(1e-12),
                    df: f64::INFINITY,
                    floored: true,
                    scatter: Scatter::None,
                    replicates,
                }
            }
        })
        .collect()
}

/// The normal score with the two-sided tail probability of `t` under Student's t on `df`
/// (`t` itself when `df` is infinite or the tail underflows).
pub fn normal_score(t: f64, df: f64) -> f64 {
    if !df.is_finite() || df > 1e7 || !t.is_finite() {
        return t;
    }
    match crate::stats::dist::t_two_sided_p(t, df) {
        Some(p) if p > 1e-300 => {
            let n = statrs::distribution::Normal::standard();
            let z = -statrs::distribution::ContinuousCDF::inverse_cdf(&n, p / 2.0);
            if z.is_finite() {
                z.max(0.0).copysign(t)
            } else {
                t
            }
        }
        _ => t,
    }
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

/// [`summarise`] with the residuals' noise given (one per measurement) instead of taken
/// from `sims`: a fit or a diagnosis holds one yardstick throughout.
pub fn summarise_with(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sims: &[Simulated],
    fitted: usize,
    noise: Option<&[Noise]>,
) -> Comparison {
    let sig = noise.map_or_else(|| sigmas(spec, sims), <[_]>::to_vec);
    let u = measured_u(spec);
    let rows: Vec<Row> = spec
        .measurements
        .iter()
        .zip(sims)
        .zip(sig.iter().zip(&u))
        .map(|((m, s), (n, &(u, _)))| {
            let residual = m.value - s.mean;
            let t = residual / n.sigma;
            let z = normal_score(t, n.df);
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
                sigma: n.sigma,
                scatter: n.scatter,
                df: n.df.is_finite().then_some(n.df),
                t,
                z,
                pass: z.abs() <= PASS_Z,
                floored: n.floored,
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
    let plan: Vec<usize> = sig.iter().map(|n| n.replicates).collect();
    Comparison {
        point: point.clone(),
        failures: rows.iter().filter(|r| !r.pass).count(),
        rows,
        chi2,
        nu,
        chi2_nu: chi2 / nu as f64,
        p_value: chi2_upper_p(chi2, nu as f64),
        rms_relative,
        runs: plan_runs(spec, &plan),
    }
}

/// The noise (σ, degrees of freedom, replicate plan) a comparison used.
pub fn noise_of(c: &Comparison) -> Vec<Noise> {
    c.rows
        .iter()
        .map(|r| Noise {
            sigma: r.sigma,
            df: r.df.unwrap_or(f64::INFINITY),
            floored: r.floored,
            scatter: r.scatter,
            replicates: r.replicates.max(1),
        })
        .collect()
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

/// The χ² test fails at this level ([`compare`] adds replicates while it does).
pub const CHI2_ALPHA: f64 = 0.05;

/// The next replicate plan, or `None` when nothing is left to add: the conditions of the
/// measurements whose |t| exceeds [`PASS_Z`] (they fail, or pass only because their
/// scatter is estimated from few runs) double their replicates, up to `max`; when none
/// does but the χ² test fails (p < [`CHI2_ALPHA`]), the one with the largest |z|.
pub fn extend_plan(spec: &Spec, c: &Comparison, plan: &[usize], max: usize) -> Option<Vec<usize>> {
    let (_, group_of) = groups(spec);
    let mut grow: Vec<usize> = c
        .rows
        .iter()
        .enumerate()
        .filter(|(i, r)| r.t.abs() > PASS_Z && plan[*i] < max)
        .map(|(i, _)| group_of[i])
        .collect();
    if grow.is_empty() && c.p_value < CHI2_ALPHA {
        if let Some((i, _)) = c
            .rows
            .iter()
            .enumerate()
            .filter(|(i, _)| plan[*i] < max)
            .max_by(|a, b| a.1.z.abs().total_cmp(&b.1.z.abs()))
        {
            grow.push(group_of[i]);
        }
    }
    if grow.is_empty() {
        return None;
    }
    Some(
        plan.iter()
            .zip(&group_of)
            .map(|(&r, g)| {
                if grow.contains(g) {
                    (2 * r).min(max).max(r)
                } else {
                    r
                }
            })
            .collect(),
    )
}

/// Run the model at `point` and compare, adding replicates where a measurement fails
/// (up to `sim.max_replicates` per condition, [`extend_plan`]).
pub fn compare(
    spec: &Spec,
    point: &IndexMap<String, f64>,
    sim: &Sim,
    fitted: usize,
) -> Result<Comparison, String> {
    if spec.measurements.is_empty() {
        return Err("the spec has no measurements (`measure TEST.RESPONSE ...`)".into());
    }
    let mut plan = vec![sim.replicates.max(1); spec.measurements.len()];
    loop {
        let sims = simulate_plan(spec, point, sim, "compare", &plan)?;
        let c = summarise(spec, point, &sims, fitted);
        match extend_plan(spec, &c, &plan, sim.max_replicates.max(sim.replicates)) {
            Some(next) => plan = next,
            None => return Ok(c),
        }
    }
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
