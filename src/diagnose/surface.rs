//! The missing term of a response-surface regression: when a fit shows lack of fit or
//! patterned residuals, try each hierarchical term one degree above the model (a square
//! for curvature in a factor, a two-factor interaction, a cube) and rank them by the
//! partial F-test of adding it: F = (RSS₀ − RSS₁) / (RSS₁ / df₁), p = P(F₁,df₁ > F).

use crate::stats::dist::f_upper_p;
use crate::stats::{fit, Fit, FitOptions, Model};
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermProbe {
    pub term: String,
    pub rss_before: f64,
    pub rss_after: f64,
    pub f: f64,
    pub p_value: f64,
    pub adj_r2_before: Option<f64>,
    pub adj_r2_after: Option<f64>,
}

fn residual(f: &Fit) -> Option<(f64, usize)> {
    f.anova
        .iter()
        .find(|r| r.source == "Residual")
        .map(|r| (r.ss, r.df))
}

/// Terms of degree ≤ 3 not in `model` whose every divisor is (hierarchy), best first.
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
    let all = Model::standard(crate::stats::Order::Cubic, &model.factors);
    let mut out = Vec::new();
    for t in all.terms.iter().filter(|t| !model.terms.contains(t)) {
        let divisors_in = all
            .terms
            .iter()
            .filter(|d| t.contains(d))
            .all(|d| model.terms.contains(d));
        if !divisors_in {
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
        let f = if rss1 > 0.0 {
            (rss0 - rss1).max(0.0) / (rss1 / df1 as f64)
        } else {
            f64::INFINITY
        };
        let p = if f.is_finite() {
            f_upper_p(f, 1.0, df1 as f64).unwrap_or(1.0)
        } else {
            0.0
        };
        out.push(TermProbe {
            term: t.name(&model.factors),
            rss_before: rss0,
            rss_after: rss1,
            f: if f.is_finite() { f } else { f64::MAX },
            p_value: p,
            adj_r2_before: base.fit.adj_r2,
            adj_r2_after: f1.fit.adj_r2,
        });
    }
    out.sort_by(|a, b| a.p_value.total_cmp(&b.p_value));
    Ok(out)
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
