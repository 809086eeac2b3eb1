//! The missing term of a response-surface regression: when a fit shows lack of fit or
//! patterned residuals, try each hierarchical term one degree above the model (a square
//! for curvature in a factor, a two-factor interaction, a cube) and rank them by the
//! partial F-test of adding it: F = (RSS₀ − RSS₁) / (RSS₁ / df₁), p = P(F₁,df₁ > F).

use crate::stats::dist::f_upper_p;
use crate::stats::{fit, Fit, FitOptions, Model, Term};
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermProbe {
    pub term: String,
    /// Candidates the runs cannot tell apart from `term` given the model (adding any of
    /// them gives the same fit): one alias set, tested once.
    pub aliases: Vec<String>,
    pub rss_before: f64,
    pub rss_after: f64,
    /// `None` when the term leaves no residual at all (F would be infinite).
    pub f: Option<f64>,
    pub p_value: f64,
    /// Holm's step-down adjustment of `p_value` over every alias set tested: the chance
    /// that any of the candidates looks this significant when none is missing.
    pub p_adjusted: f64,
    pub adj_r2_before: Option<f64>,
    pub adj_r2_after: Option<f64>,
}

fn residual(f: &Fit) -> Option<(f64, usize)> {
    f.anova
        .iter()
        .find(|r| r.source == "Residual")
        .map(|r| (r.ss, r.df))
}

/// A residual sum of squares that is round-off of an exact fit (relative to the spread of
/// the response).
fn negligible(rss: f64, y: &[f64]) -> bool {
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    let total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    rss <= 1e-20 * total.max(f64::MIN_POSITIVE)
}

/// Does the fit go through every run (residual sum of squares zero up to round-off)?
/// Nothing can then be missing from it, and no F-test can say so.
pub fn is_exact(f: &Fit, y: &[f64]) -> bool {
    residual(f).is_some_and(|(rss, _)| negligible(rss, y))
}

/// The column of `t` at the runs, with the model's part projected out (its residuals on
/// the model); `None` when the model already spans it.
fn beyond_model(x: &[Vec<f64>], t: &Term, model: &Model, opts: &FitOptions) -> Option<Vec<f64>> {
    let c: Vec<f64> = x.iter().map(|r| t.eval(r)).collect();
    let f = fit(x, &c, model, opts).ok()?;
    let e: Vec<f64> = f.runs.iter().map(|r| r.residual).collect();
    let norm = e.iter().map(|v| v * v).sum::<f64>().sqrt();
    let scale = c.iter().map(|v| v * v).sum::<f64>().sqrt();
    (norm > 1e-9 * scale.max(f64::MIN_POSITIVE)).then_some(e)
}

/// Two projected columns that are proportional: the same direction beyond the model.
fn aliased(a: &[f64], b: &[f64]) -> bool {
    let dot: f64 = a.iter().zip(b).map(|(u, v)| u * v).sum();
    let na: f64 = a.iter().map(|v| v * v).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    dot.abs() >= (1.0 - 1e-9) * na * nb
}

/// Terms of degree ≤ 3 not in `model` whose every divisor is (hierarchy), best first.
/// Candidates the runs cannot tell apart are one alias set; the p-values are adjusted for
/// testing every set (Holm). Empty when the model fits the runs exactly.
pub fn missing_terms(
    x: &[Vec<f64>],
    y: &[f64],
    model: &Model,
    opts: &FitOptions,
) -> Result<Vec<TermProbe>, crate::stats::StatsError> {
    let base = fit(x, y, model, opts)?;
    let Some((rss0, _)) = residual(&base) else {
        return Ok(Vec::new());
    };
    if negligible(rss0, y) {
        return Ok(Vec::new());
    }
    let all = Model::standard(crate::stats::Order::Cubic, &model.factors);
    let mut out: Vec<TermProbe> = Vec::new();
    // The projected column of each alias set's first term, beside `out`.
    let mut directions: Vec<Vec<f64>> = Vec::new();
    for t in all.terms.iter().filter(|t| !model.terms.contains(t)) {
        let divisors_in = all
            .terms
            .iter()
            .filter(|d| t.contains(d))
            .all(|d| model.terms.contains(d));
        if !divisors_in {
            continue;
        }
        let name = t.name(&model.factors);
        // Aliased with the model: the data cannot tell it apart.
        let Some(dir) = beyond_model(x, t, &base.model, opts) else {
            continue;
        };
        if let Some(k) = directions.iter().position(|d| aliased(d, &dir)) {
            out[k].aliases.push(name);
            continue;
        }
        let mut m = model.clone();
        m.terms.push(t.clone());
        m.sort_terms();
        let Ok(f1) = fit(x, y, &m, opts) else {
            continue;
        };
        if f1.model.terms.len() != m.terms.len() {
            continue; // aliased with the model: the data cannot tell it apart
        }
        let Some((rss1, df1)) = residual(&f1) else {
            continue;
        };
        if df1 == 0 {
            continue;
        }
        let (f, p) = if negligible(rss1, y) {
            (None, 0.0)
        } else {
            let f = (rss0 - rss1).max(0.0) / (rss1 / df1 as f64);
            (Some(f), f_upper_p(f, 1.0, df1 as f64).unwrap_or(1.0))
        };
        out.push(TermProbe {
            term: name,
            aliases: Vec::new(),
            rss_before: rss0,
            rss_after: rss1,
            f,
            p_value: p,
            p_adjusted: p,
            adj_r2_before: base.fit.adj_r2,
            adj_r2_after: f1.fit.adj_r2,
        });
        directions.push(dir);
    }
    out.sort_by(|a, b| a.p_value.total_cmp(&b.p_value));
    holm(&mut out);
    Ok(out)
}

/// Holm's step-down adjustment, on probes sorted by p: p(i) · (m − i), made monotone.
fn holm(sorted: &mut [TermProbe]) {
    let m = sorted.len();
    let mut running: f64 = 0.0;
    for (i, t) in sorted.iter_mut().enumerate() {
        running = running.max((t.p_value * (m - i) as f64).min(1.0));
        t.p_adjusted = running;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::Order;

    /// A 3² factorial (coded −1, 0, 1) of y = 10 + 2A − 3B + 4AB + ε with small fixed
    /// ε: the linear model misses AB; adding it must remove nearly all of the residual.
    #[test]
    fn names_the_hidden_interaction() {
        let eps = [0.05, -0.03, 0.02, -0.04, 0.01, 0.03, -0.02, 0.04, -0.01];
        let mut x = Vec::new();
        let mut y = Vec::new();
        let mut k = 0;
        for a in [-1.0, 0.0, 1.0] {
            for b in [-1.0, 0.0, 1.0] {
                x.push(vec![a, b]);
                y.push(10.0 + 2.0 * a - 3.0 * b + 4.0 * a * b + eps[k]);
                k += 1;
            }
        }
        let names = vec!["A".to_string(), "B".to_string()];
        let m = Model::standard(Order::Linear, &names);
        let probes = missing_terms(&x, &y, &m, &FitOptions::default()).unwrap();
        assert_eq!(probes[0].term, "A*B", "{probes:?}");
        assert!(probes[0].p_value < 1e-4, "{probes:?}");
        assert!(probes[0].rss_after < 0.01 * probes[0].rss_before);
        // A^2 and B^2 explain nothing here
        assert!(probes
            .iter()
            .filter(|p| p.term.contains('^'))
            .all(|p| p.p_value > 0.05));
    }
}
