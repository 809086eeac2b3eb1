//! Residual trends: for each (test, response) and each condition variable with at least
//! three distinct values, the least-squares line of the standardised residuals z on the
//! condition value. z has unit variance under the noise model, so the slope's standard
//! error is the ordinary one and its t-test (n − 2 degrees of freedom) says whether the
//! trend is real given the noise; the residual spread about the line is used, so a trend
//! that is large against the noise but also against its scatter is not overstated.

use super::compare::Comparison;
use crate::stats::dist::t_two_sided_p;
use serde::Serialize;

/// A trend is reported as real below this p-value.
pub const TREND_ALPHA: f64 = 0.05;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Trend {
    pub test: String,
    pub response: String,
    pub condition: String,
    pub points: usize,
    /// dz / d(condition), per SI unit of the condition.
    pub slope: f64,
    pub slope_se: f64,
    pub t: f64,
    pub p_value: f64,
    pub significant: bool,
    /// Mean z (the offset of the whole series).
    pub mean_z: f64,
}

pub fn trends(c: &Comparison) -> Vec<Trend> {
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &c.rows {
        let k = (r.test.clone(), r.response.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let mut out = Vec::new();
    for (test, response) in keys {
        let rows: Vec<_> = c
            .rows
            .iter()
            .filter(|r| r.test == test && r.response == response)
            .collect();
        let Some(first) = rows.first() else { continue };
        for (ci, (cond, _)) in first.at.iter().enumerate() {
            let xs: Vec<f64> = rows.iter().map(|r| r.at[ci].1).collect();
            let zs: Vec<f64> = rows.iter().map(|r| r.z).collect();
            let mut distinct = xs.clone();
            distinct.sort_by(f64::total_cmp);
            distinct.dedup();
            if distinct.len() < 3 {
                continue;
            }
            if let Some(t) = line(&xs, &zs) {
                out.push(Trend {
                    test: test.clone(),
                    response: response.clone(),
                    condition: cond.clone(),
                    points: xs.len(),
                    slope: t.0,
                    slope_se: t.1,
                    t: t.2,
                    p_value: t.3,
                    significant: t.3 < TREND_ALPHA,
                    mean_z: zs.iter().sum::<f64>() / zs.len() as f64,
                });
            }
        }
    }
    out
}

/// Slope, its standard error, t and two-sided p of the line y = a + b x. The residual
/// variance is at least 1 (the noise model's variance of z), so a series that sits exactly
/// on a line is not declared infinitely significant.
fn line(x: &[f64], y: &[f64]) -> Option<(f64, f64, f64, f64)> {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let b = sxy / sxx;
    let a = my - b * mx;
    let rss: f64 = x.iter().zip(y).map(|(u, v)| (v - a - b * u).powi(2)).sum();
    let s2 = (rss / (n - 2.0)).max(1.0);
    let se = (s2 / sxx).sqrt();
    let t = b / se;
    let p = t_two_sided_p(t, n - 2.0)?;
    Some((b, se, t, p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_noisy_line() {
        // y = 1 + 2x plus ±0.5 alternating: slope 2 within the exact OLS answer
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let y: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| 1.0 + 2.0 * v + if i % 2 == 0 { 0.5 } else { -0.5 })
            .collect();
        let (b, _, t, p) = line(&x, &y).unwrap();
        // exact OLS slope of these points: 2 - 3/17.5 * 0.5 * ... computed: 1.9142857
        assert!((b - 1.914_285_714).abs() < 1e-6, "{b}");
        assert!(t > 5.0 && p < 0.01);
        // a flat series has p = 1
        let (b0, _, _, p0) = line(&x, &[1.0; 6]).unwrap();
        assert_eq!(b0, 0.0);
        assert!((p0 - 1.0).abs() < 1e-12);
    }
}
