//! Design-Expert's diagnostics of a fitted model, as numbers: the normal probability
//! of the externally studentized residuals, the per-run influence measures with their
//! limits, the Box–Cox search over power transforms, and the perturbation (one-factor)
//! traces. The plots draw these; report.json carries them (`diagnostics`). Pure.

use crate::run::campaign::{Campaign, DesignRow, StageResult};
use crate::stats::{self, dist::t_quantile_upper, Fit, FitOptions};
use serde::Serialize;

/// |externally studentized residual| above this flags a run (Design-Expert's default).
pub const STUDENT_LIMIT: f64 = 3.5;

/// Points of each perturbation trace over coded −1 .. 1.
const TRACE_POINTS: usize = 21;

/// One run's point on the normal probability plot.
#[derive(Clone, Debug, Serialize)]
pub struct NormalPoint {
    pub run: usize,
    pub student_ext: f64,
    /// Blom's plotting position (i − 3/8) / (n + 1/4) of the run's rank i (1-based).
    pub probability: f64,
    /// The standard normal quantile of `probability`.
    pub normal_quantile: f64,
}

/// The Box–Cox search: ln(residual SS) of the model refitted to (yᵏ − 1)/(k ẏᵏ⁻¹)
/// (ẏ ln y at k = 0; ẏ the geometric mean) for k on a grid.
#[derive(Clone, Debug, Serialize)]
pub struct BoxCox {
    /// (λ, ln SS_residual) on the grid −3 .. 3 in steps of 0.1.
    pub curve: Vec<[f64; 2]>,
    /// λ with the least residual SS (on the grid).
    pub best: f64,
    /// λ where ln SS ≤ ln SS_min + t²(α/2, df)/df: the confidence interval.
    pub ci: [f64; 2],
    /// The confidence level of `ci`.
    pub level: f64,
    /// ln SS_min + t²(α/2, df)/df: the λ below this line form `ci`.
    pub threshold: f64,
    /// ln SS of the model as fitted (λ = 1), and whether 1 is inside the interval (no
    /// transform recommended).
    pub current: f64,
    pub current_inside: bool,
}

/// One factor's trace through the reference point: the predicted response as the factor
/// moves over its coded range, the others held; with the 95 % confidence band of the
/// mean (the one-factor plot).
#[derive(Clone, Debug, Serialize)]
pub struct Trace {
    pub factor: String,
    /// (coded, natural, predicted, CI low, CI high); the band is absent without residual
    /// degrees of freedom.
    pub points: Vec<TracePoint>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TracePoint {
    pub coded: f64,
    pub natural: f64,
    pub predicted: f64,
    pub ci: Option<[f64; 2]>,
}

/// The diagnostics of one stage's model.
#[derive(Clone, Debug, Serialize)]
pub struct ModelDiagnostics {
    /// `screen` or `surface`.
    pub stage: String,
    /// `main effects` (screen) or `reduced` (surface).
    pub model: String,
    pub response: String,
    /// The per-run measures (leverage, studentized residuals, Cook's distance, DFFITS)
    /// are the fit's `runs` in the stage; the limits drawn with them:
    pub student_limit: f64,
    /// 2 p / n: a run with a larger leverage is influential (p terms, n runs).
    pub leverage_limit: f64,
    /// Cook's distance of 1 and 2 √(p / n) for |DFFITS|.
    pub cooks_limit: f64,
    pub dffits_limit: f64,
    pub normal: Vec<NormalPoint>,
    pub box_cox: Option<BoxCox>,
    /// Coded point the traces go through (the optimum when there is one, else the centre).
    pub reference: Vec<f64>,
    pub traces: Vec<Trace>,
    /// Signed t values of the terms (the Pareto chart's bars, sign kept).
    pub effects: Vec<(String, f64)>,
}

/// The standard normal quantile (Acklam's rational approximation: relative error below
/// 1.2e-9 over (0, 1)).
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383_577_518_672_69e2,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-03,
        3.224671290700398e-01,
        2.445134137142996e+00,
        3.754408661907416e+00,
    ];
    let tail = |q: f64| {
        let q = (-2.0 * q.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail(p)
    } else if p > 1.0 - 0.02425 {
        -tail(1.0 - p)
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

fn normal_points(fit: &Fit) -> Vec<NormalPoint> {
    let mut v: Vec<(usize, f64)> = fit
        .runs
        .iter()
        .filter_map(|r| r.student_ext.filter(|t| t.is_finite()).map(|t| (r.run, t)))
        .collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let n = v.len() as f64;
    v.iter()
        .enumerate()
        .map(|(i, (run, t))| {
            let p = (i as f64 + 1.0 - 0.375) / (n + 0.25);
            NormalPoint {
                run: *run,
                student_ext: *t,
                probability: p,
                normal_quantile: normal_quantile(p),
            }
        })
        .collect()
}

/// The Box–Cox search for the model of `fit` on the runs `x` (coded) and responses `y`;
/// `None` when a response is not positive or the residual has no degrees of freedom.
pub fn box_cox(fit: &Fit, x: &[Vec<f64>], y: &[f64], alpha: f64) -> Option<BoxCox> {
    if y.is_empty() || y.iter().any(|v| !(*v > 0.0 && v.is_finite())) || fit.residual_df == 0 {
        return None;
    }
    let gm = (y.iter().map(|v| v.ln()).sum::<f64>() / y.len() as f64).exp();
    let ln_ss = |lambda: f64| -> Option<f64> {
        let yt: Vec<f64> = y
            .iter()
            .map(|v| {
                if lambda.abs() < 1e-9 {
                    gm * v.ln()
                } else {
                    (v.powf(lambda) - 1.0) / (lambda * gm.powf(lambda - 1.0))
                }
            })
            .collect();
        let f = stats::fit(x, &yt, &fit.model, &FitOptions::default()).ok()?;
        let ss: f64 = f.runs.iter().map(|r| r.residual * r.residual).sum();
        (ss > 0.0).then(|| ss.ln()).filter(|v| v.is_finite())
    };
    let curve: Vec<[f64; 2]> = (-30..=30)
        .filter_map(|k| {
            let l = k as f64 / 10.0;
            ln_ss(l).map(|v| [l, v])
        })
        .collect();
    let (best, min) = curve
        .iter()
        .min_by(|a, b| a[1].total_cmp(&b[1]))
        .map(|p| (p[0], p[1]))?;
    let df = fit.residual_df as f64;
    let t = t_quantile_upper(alpha / 2.0, df)?;
    let cut = min + t * t / df;
    let inside: Vec<f64> = curve.iter().filter(|p| p[1] <= cut).map(|p| p[0]).collect();
    let ci = [
        inside.iter().copied().fold(f64::INFINITY, f64::min),
        inside.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    ];
    let current = ln_ss(1.0)?;
    Some(BoxCox {
        curve,
        best,
        ci,
        level: 1.0 - alpha,
        threshold: cut,
        current,
        current_inside: current <= cut,
    })
}

fn traces(fit: &Fit, factors: &[String], ranges: &[crate::doe::Range], at: &[f64]) -> Vec<Trace> {
    if at.len() != factors.len() || at.len() != fit.model.factors.len() {
        return Vec::new();
    }
    let df = fit.residual_df as f64;
    let t = t_quantile_upper(0.025, df).filter(|v| v.is_finite());
    factors
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let points = (0..TRACE_POINTS)
                .filter_map(|i| {
                    let c = -1.0 + 2.0 * i as f64 / (TRACE_POINTS - 1) as f64;
                    let mut x = at.to_vec();
                    x[k] = c;
                    let y = stats::predict(fit, &x);
                    let se = match (stats::leverage(fit, &x), fit.mse, t) {
                        (Some(h), Some(m), Some(t)) if h.is_finite() && h >= 0.0 => {
                            Some(t * (h * m).sqrt())
                        }
                        _ => None,
                    };
                    y.is_finite().then(|| TracePoint {
                        coded: c,
                        natural: ranges.get(k).map_or(c, |r| r.natural(c)),
                        predicted: y,
                        ci: se.map(|s| [y - s, y + s]),
                    })
                })
                .collect();
            Trace {
                factor: name.clone(),
                points,
            }
        })
        .collect()
}

/// Which stage and model, of what response.
struct Named<'a> {
    stage: &'a str,
    model: &'a str,
    response: &'a str,
}

fn of_model(
    name: Named,
    fit: &Fit,
    design: &[DesignRow],
    factors: &[String],
    ranges: &[crate::doe::Range],
    at: &[f64],
    alpha: f64,
) -> ModelDiagnostics {
    let n = fit.runs.len().max(1) as f64;
    let p = fit.coefficients.len() as f64;
    let x: Vec<Vec<f64>> = design.iter().map(|d| d.coded.clone()).collect();
    let y: Vec<f64> = design.iter().map(|d| d.response).collect();
    ModelDiagnostics {
        stage: name.stage.into(),
        model: name.model.into(),
        response: name.response.into(),
        student_limit: STUDENT_LIMIT,
        leverage_limit: 2.0 * p / n,
        cooks_limit: 1.0,
        dffits_limit: 2.0 * (p / n).sqrt(),
        normal: normal_points(fit),
        box_cox: box_cox(fit, &x, &y, alpha),
        reference: at.to_vec(),
        traces: traces(fit, factors, ranges, at),
        effects: fit.coefficients[1..]
            .iter()
            .filter_map(|c| c.t.filter(|t| t.is_finite()).map(|t| (c.term.clone(), t)))
            .collect(),
    }
}

/// The coded optimum of the campaign when its factors are `factors`.
pub(crate) fn optimum(c: &Campaign, factors: &[String]) -> Option<Vec<f64>> {
    c.stages.iter().find_map(|s| match s {
        StageResult::Optimise {
            factors: f,
            solutions,
            ..
        } if f == factors => solutions
            .first()
            .map(|s| s.coded.clone())
            .filter(|c| c.len() == factors.len()),
        _ => None,
    })
}

/// The diagnostics of the screen's and the surface's models.
pub fn diagnostics(c: &Campaign) -> Vec<ModelDiagnostics> {
    let mut out = Vec::new();
    for st in &c.stages {
        match st {
            StageResult::Screen {
                response,
                factors,
                design,
                alpha,
                fit,
                ..
            } => out.push(of_model(
                Named {
                    stage: "screen",
                    model: "main effects",
                    response,
                },
                fit,
                design,
                factors,
                &[],
                &[],
                *alpha,
            )),
            StageResult::Surface {
                response,
                factors,
                ranges,
                design,
                reduced,
                alpha,
                ..
            } => {
                let at = optimum(c, factors).unwrap_or_else(|| vec![0.0; factors.len()]);
                let name = Named {
                    stage: "surface",
                    model: "reduced",
                    response,
                };
                out.push(of_model(
                    name, reduced, design, factors, ranges, &at, *alpha,
                ))
            }
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference: standard normal quantiles (Abramowitz & Stegun table 26.1, to 1e-9).
    #[test]
    fn normal_quantiles() {
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959963985),
            (0.95, 1.644853627),
            (0.01, -2.326347874),
            (0.001, -3.090232306),
        ] {
            assert!(
                (normal_quantile(p) - z).abs() < 1e-8,
                "{p}: {}",
                normal_quantile(p)
            );
        }
        assert!(normal_quantile(0.0).is_nan());
    }
}
