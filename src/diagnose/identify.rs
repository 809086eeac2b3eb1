//! Identifiability, said out loud: re-calibrated parameters the measurements leave loose
//! (a flat direction of the misfit), and the measurement that would tell competing fitted
//! models apart — each model simulated at the declared conditions not yet measured (and
//! at the measured ones for responses not yet measured), and the place where their
//! predictions differ most against the noise named.

use super::compare::{self, mean_sd, Noise};
use super::recalibrate::{coded_point, Refit};
use super::Sim;
use crate::check::Spec;
use indexmap::IndexMap;
use serde::Serialize;

/// A parameter is loose when points whose χ² is within this of the best (one standard
/// error for one parameter) span at least [`FLAT_SPAN`] of its range.
pub const FLAT_CHI2: f64 = 1.0;
pub const FLAT_SPAN: f64 = 0.3;

/// Measurement points a recommendation simulates at most.
pub const MAX_POINTS: usize = 8;

#[derive(Clone, Debug, Serialize)]
pub struct Flat {
    pub parameter: String,
    /// The range of the parameter (SI) over the evaluated points within [`FLAT_CHI2`].
    pub low: f64,
    pub high: f64,
    pub sentence: String,
    /// The two points at the ends (labelled), to simulate elsewhere.
    #[serde(skip)]
    pub ends: Vec<(String, IndexMap<String, f64>)>,
}

/// Parameters of a refit whose evaluated points within [`FLAT_CHI2`] of the best span
/// [`FLAT_SPAN`] or more of the range.
pub fn flat_directions(spec: &Spec, free: &[String], re: &Refit) -> Vec<Flat> {
    let best = re
        .evaluated
        .iter()
        .map(|e| e.1)
        .fold(f64::INFINITY, f64::min);
    let near: Vec<&(Vec<f64>, f64)> = re
        .evaluated
        .iter()
        .filter(|e| e.1 <= best + FLAT_CHI2)
        .collect();
    let mut out = Vec::new();
    for (j, name) in free.iter().enumerate() {
        // a search that mapped where the measurements are met says it directly
        if let Some(Some([a, b])) = re.solution_ranges.get(j) {
            if b - a >= FLAT_SPAN {
                let mut u: Vec<f64> = free
                    .iter()
                    .map(|f| {
                        let p = &spec.parameters[f];
                        (re.best.point[f] - p.low) / (p.high - p.low)
                    })
                    .collect();
                u[j] = *a;
                let pl = coded_point(spec, &re.best.point, free, &u);
                u[j] = *b;
                let ph = coded_point(spec, &re.best.point, free, &u);
                let show = |p: &IndexMap<String, f64>| super::in_unit(spec, name, p[name]);
                out.push(Flat {
                    parameter: name.clone(),
                    low: pl[name],
                    high: ph[name],
                    sentence: format!(
                        "`{name}` is loosely determined: the calibrator's surrogates meet every measurement from {} to {}",
                        show(&pl),
                        show(&ph)
                    ),
                    ends: vec![
                        (format!("{name} = {}", show(&pl)), pl),
                        (format!("{name} = {}", show(&ph)), ph),
                    ],
                });
            }
            continue;
        }
        let lo = near.iter().min_by(|a, b| a.0[j].total_cmp(&b.0[j]));
        let hi = near.iter().max_by(|a, b| a.0[j].total_cmp(&b.0[j]));
        let (Some(lo), Some(hi)) = (lo, hi) else {
            continue;
        };
        if hi.0[j] - lo.0[j] < FLAT_SPAN {
            continue;
        }
        let base = &re.best.point;
        let pl = coded_point(spec, base, free, &lo.0);
        let ph = coded_point(spec, base, free, &hi.0);
        let show = |p: &IndexMap<String, f64>| super::in_unit(spec, name, p[name]);
        out.push(Flat {
            parameter: name.clone(),
            low: pl[name],
            high: ph[name],
            sentence: format!(
                "`{name}` is loosely determined: from {} to {} the misfit stays within Δχ² ≤ {FLAT_CHI2} of the best",
                show(&pl),
                show(&ph)
            ),
            ends: vec![
                (format!("{name} = {}", show(&pl)), pl),
                (format!("{name} = {}", show(&ph)), ph),
            ],
        });
    }
    out
}

/// A fitted model to simulate elsewhere.
pub struct Model {
    pub label: String,
    pub spec: Spec,
    pub point: IndexMap<String, f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Prediction {
    pub model: String,
    /// SI.
    pub mean: f64,
    pub sd: f64,
    pub replicates: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct Recommendation {
    pub test: String,
    pub response: String,
    /// Condition values, SI.
    pub at: Vec<(String, f64)>,
    pub predictions: Vec<Prediction>,
    /// The largest |difference| of two predictions over its σ (simulated scatter of both
    /// means and the measurement's expected uncertainty).
    pub separation: f64,
    pub sentence: String,
    /// Parameter points simulated for it, and their runs.
    pub models: usize,
    pub runs: usize,
}

/// A place a new measurement could go: test, condition values (SI), responses.
pub type Probe = (String, Vec<(String, f64)>, Vec<String>);

/// Per model, per place, per response: simulated mean, sd and runs.
type Predictions = Vec<Vec<IndexMap<String, (f64, f64, usize)>>>;

/// (test, condition values, responses) where a new measurement could go: for each test,
/// each value of each many-valued condition put in place of the first measured condition
/// set (or the first values), unless measured; and every measured condition set for the
/// responses not measured there; then each such value put in place of the other measured
/// condition sets (an effect may show at a new value of one condition only where another
/// condition lets it: a finer grain on a wide pedestal, not on a narrow one). At most
/// [`MAX_POINTS`], the first kinds first.
pub fn probe_points(spec: &Spec) -> Vec<Probe> {
    let mut first: Vec<Probe> = Vec::new();
    let mut more: Vec<Probe> = Vec::new();
    for (tname, t) in &spec.tests {
        let measured: Vec<(&Vec<(String, f64)>, &str)> = spec
            .measurements
            .iter()
            .filter(|m| &m.test == tname)
            .map(|m| (&m.at, m.response.as_str()))
            .collect();
        let is_measured = |at: &[(String, f64)], r: &str| {
            measured.iter().any(|(a, mr)| *mr == r && same_at(a, at))
        };
        let value_of = |a: &[(String, f64)], n: &str, c: &crate::check::Condition| {
            a.iter()
                .find(|(k, _)| k == n)
                .map(|x| x.1)
                .unwrap_or(c.values.first().copied().unwrap_or(0.0))
        };
        let complete = |a: &[(String, f64)]| -> Vec<(String, f64)> {
            t.conditions
                .iter()
                .map(|(n, c)| (n.clone(), value_of(a, n, c)))
                .collect()
        };
        let base = complete(measured.first().map_or(&[][..], |(a, _)| a.as_slice()));
        let push = |at: Vec<(String, f64)>, out: &mut Vec<Probe>, others: &[Probe]| {
            let rs: Vec<String> = t
                .responses
                .keys()
                .filter(|r| !is_measured(&at, r))
                .cloned()
                .collect();
            let known = |p: &Probe| &p.0 == tname && same_at(&p.1, &at);
            if !rs.is_empty() && !out.iter().any(known) && !others.iter().any(known) {
                out.push((tname.clone(), at, rs));
            }
        };
        let mut seen: Vec<Vec<(String, f64)>> = Vec::new();
        for (a, _) in &measured {
            let a = complete(a);
            if !seen.iter().any(|s| same_at(s, &a)) {
                seen.push(a);
            }
        }
        let with = |a: &[(String, f64)], n: &str, v: f64| -> Vec<(String, f64)> {
            a.iter()
                .map(|(k, x)| (k.clone(), if k == n { v } else { *x }))
                .collect()
        };
        for (n, c) in &t.conditions {
            for &v in &c.values {
                push(with(&base, n, v), &mut first, &more);
            }
        }
        if t.conditions.is_empty() {
            push(Vec::new(), &mut first, &more);
        }
        for a in &seen {
            push(a.clone(), &mut first, &more);
        }
        // (not where conditions vary together or follow from others: a value put in one
        // place would break the pairing)
        let free_combinations =
            t.zip.is_empty() && t.conditions.values().all(|c| c.derived.is_none());
        for (n, c) in t.conditions.iter().filter(|_| free_combinations) {
            for &v in &c.values {
                for a in &seen {
                    push(with(a, n, v), &mut more, &first);
                }
            }
        }
    }
    first.extend(more);
    first.truncate(MAX_POINTS);
    first
}

/// The same condition values: equal to 1e-9 relative (a measured 13 mm, read as
/// 13 × 0.001, is the declared 13 mm whatever the rounding of either).
fn same_at(a: &[(String, f64)], b: &[(String, f64)]) -> bool {
    let eq = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs());
    b.iter().all(|(k, v)| {
        a.iter()
            .find(|(n, _)| n == k)
            .is_none_or(|(_, x)| eq(*x, *v))
    }) && a.iter().all(|(k, v)| {
        b.iter()
            .find(|(n, _)| n == k)
            .is_none_or(|(_, x)| eq(*x, *v))
    })
}

/// `size = 1.5, drop = 30 mm`: condition values in their analysis unit.
pub fn describe(spec: &Spec, test: &str, at: &[(String, f64)]) -> String {
    if at.is_empty() {
        return "its only condition".into();
    }
    at.iter()
        .map(|(n, v)| {
            let dim = spec.tests[test].conditions.get(n).map(|c| c.dim);
            match dim.map(crate::plan::analysis_unit) {
                Some((u, f)) if !u.is_empty() => format!("{n} = {} {u}", round(v / f)),
                _ => format!("{n} = {}", round(*v)),
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn round(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// Mean, sd and count of each response over runs (those with at least two values).
fn summarise(
    runs: &[crate::run::execute::Done],
    responses: &[String],
) -> IndexMap<String, (f64, f64, usize)> {
    responses
        .iter()
        .filter_map(|resp| {
            let v: Vec<f64> = runs
                .iter()
                .filter_map(|d| d.record.response(resp))
                .filter(|x| x.is_finite())
                .collect();
            (v.len() >= 2).then(|| {
                let (m, s) = mean_sd(&v);
                (resp.clone(), (m, s, v.len()))
            })
        })
        .collect()
}

/// The largest |difference| of two models' predictions of `resp` at place `k` over its σ.
fn separation(preds: &Predictions, k: usize, resp: &str, u: f64) -> f64 {
    let mut sep: f64 = 0.0;
    for a in 0..preds.len() {
        for b in a + 1..preds.len() {
            let (Some(pa), Some(pb)) = (preds[a][k].get(resp), preds[b][k].get(resp)) else {
                continue;
            };
            let var = pa.1 * pa.1 / pa.2 as f64 + pb.1 * pb.1 / pb.2 as f64 + u * u;
            let d = (pa.0 - pb.0).abs();
            let s = if var > 0.0 {
                d / var.sqrt()
            } else if d > 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            sep = sep.max(s);
        }
    }
    sep
}

/// The measurement that separates `models` most (two or more), or `None` with fewer.
pub fn recommend(
    spec: &Spec,
    models: &[Model],
    sim: &Sim,
    noise: &[Noise],
) -> Result<Option<Recommendation>, String> {
    if models.len() < 2 {
        return Ok(None);
    }
    let points = probe_points(spec);
    if points.is_empty() {
        return Ok(None);
    }
    let r = sim.replicates.max(2);
    let groups: Vec<compare::Place> = points
        .iter()
        .map(|(t, a, _)| (t.clone(), a.clone()))
        .collect();
    let mut reps = vec![r; groups.len()];
    // model → point → response → (mean, sd, n)
    let mut preds: Predictions = Vec::new();
    for m in models {
        let done = compare::run_groups(
            &m.spec,
            &m.point,
            sim,
            &format!("separate {}", m.label),
            &groups,
            &reps,
        )?;
        preds.push(
            done.iter()
                .zip(&points)
                .map(|(runs, (_, _, rs))| summarise(runs, rs))
                .collect(),
        );
    }
    let mut runs = models.len() * r * groups.len();
    // the expected uncertainty of a new measurement of a response: the mean u of its
    // measurements, else nothing beyond the simulated scatter
    let u_of = |test: &str, resp: &str| -> f64 {
        let us: Vec<f64> = spec
            .measurements
            .iter()
            .zip(compare::measured_u(spec))
            .filter(|(m, _)| m.test == test && m.response == resp)
            .map(|(_, u)| u.0)
            .collect();
        if us.is_empty() {
            0.0
        } else {
            us.iter().sum::<f64>() / us.len() as f64
        }
    };
    let _ = noise;
    let best_of = |preds: &Predictions| -> Option<(f64, usize, String)> {
        let mut best: Option<(f64, usize, String)> = None;
        for (k, (test, _, rs)) in points.iter().enumerate() {
            for resp in rs {
                let sep = separation(preds, k, resp, u_of(test, resp));
                if sep.is_finite() && best.as_ref().is_none_or(|b| sep > b.0) {
                    best = Some((sep, k, resp.clone()));
                }
            }
        }
        best
    };
    let mut best = best_of(&preds);
    // Adaptive replicates: while the most separating place is short of 2 σ, and its
    // predictions rest on fewer runs than `max_replicates`, double its runs (for every
    // model) and look again — a separation hidden by the scatter of three runs shows,
    // and one that is not there stays below 2 σ with more runs.
    while let Some((sep, k, _)) = &best {
        let k = *k;
        if *sep >= 2.0 || reps[k] >= sim.max_replicates {
            break;
        }
        let more = (2 * reps[k]).min(sim.max_replicates);
        for (m, p) in models.iter().zip(preds.iter_mut()) {
            let done = compare::run_groups(
                &m.spec,
                &m.point,
                sim,
                &format!("separate {}", m.label),
                &groups[k..=k],
                &[more],
            )?;
            p[k] = summarise(&done[0], &points[k].2);
        }
        runs += models.len() * (more - reps[k]);
        reps[k] = more;
        best = best_of(&preds);
    }
    let Some((separation, k, resp)) = best else {
        return Ok(None);
    };
    let (test, at, _) = &points[k];
    let dim = spec.tests[test].responses.get(&resp).map(|r| r.dim());
    let (unit, f) = dim.map_or(("", 1.0), crate::plan::analysis_unit);
    let predictions: Vec<Prediction> = models
        .iter()
        .zip(&preds)
        .filter_map(|(m, p)| {
            p[k].get(&resp).map(|&(mean, sd, n)| Prediction {
                model: m.label.clone(),
                mean,
                sd,
                replicates: n,
            })
        })
        .collect();
    let said: Vec<String> = predictions
        .iter()
        .map(|p| {
            format!(
                "{} predicts {:.3} ± {:.3}{}{unit}",
                p.model,
                p.mean / f,
                p.sd / f,
                if unit.is_empty() { "" } else { " " }
            )
        })
        .collect();
    let sentence = if separation >= 2.0 {
        format!(
            "measure {test}.{resp} at {}: {} ({separation:.1} σ apart, σ from the simulated scatter and the measurements' uncertainty)",
            describe(spec, test, at),
            said.join(", ")
        )
    } else {
        format!(
            "no declared condition separates them by 2 σ (best: {test}.{resp} at {}, {separation:.1} σ: {}); declare a condition value or a test further from the measured ones",
            describe(spec, test, at),
            said.join(", ")
        )
    };
    Ok(Some(Recommendation {
        test: test.clone(),
        response: resp,
        at: at.clone(),
        predictions,
        separation,
        sentence,
        models: models.len(),
        runs,
    }))
}
