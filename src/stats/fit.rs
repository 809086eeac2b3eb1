//! Ordinary least squares fit of a polynomial model with Design-Expert style
//! ANOVA (partial sums of squares), fit statistics, coefficients and per-run
//! diagnostics.

use super::dist::{f_upper_p, t_quantile_upper, t_two_sided_p};
use super::linalg::{last_residual_norm, lstsq};
use super::model::{Model, Term};
use super::StatsError;
use crate::doe::Range;
use serde::{Deserialize, Serialize};

const EPS_LEVEL: f64 = 1e-9;
const ALIAS_TOL: f64 = 1e-9;

/// Whether a centre-point curvature term is separated from the residual.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Curvature {
    /// On when the model has no squared terms and the design is two-level
    /// (every run at ±1) plus centre points: factorial and Plackett–Burman
    /// screening, as Design-Expert does.
    Auto,
    /// Always (requires centre points and other points).
    On,
    /// Never: centre points stay in the residual.
    Off,
}

/// Options of [`fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Factor ranges (natural units at coded ±1); gives the natural-unit equation.
    pub ranges: Option<Vec<Range>>,
    /// Curvature handling.
    pub curvature: Curvature,
    /// Confidence level of the coefficient intervals (0.95).
    pub confidence: f64,
    /// |externally studentised residual| above which a run is flagged (3.5).
    pub outlier_t: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            ranges: None,
            curvature: Curvature::Auto,
            confidence: 0.95,
            outlier_t: 3.5,
        }
    }
}

/// One coefficient (coded units) with its natural-unit counterpart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coefficient {
    /// `Intercept`, `A`, `A*B`, `A^2`, ….
    pub term: String,
    /// Estimate in coded units.
    pub coded: f64,
    /// Coefficient of the same monomial in the natural-unit equation (when ranges are known).
    pub natural: Option<f64>,
    /// Standard error (None when the residual has no degrees of freedom).
    pub se: Option<f64>,
    /// Lower end of the confidence interval.
    pub ci_low: Option<f64>,
    /// Upper end of the confidence interval.
    pub ci_high: Option<f64>,
    /// t statistic for H0: coefficient = 0.
    pub t: Option<f64>,
    /// Two-sided p-value of `t`.
    pub p: Option<f64>,
    /// Variance inflation factor (None for the intercept).
    pub vif: Option<f64>,
}

/// One row of the ANOVA table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnovaRow {
    /// `Model`, a term name, `Curvature`, `Residual`, `Lack of Fit`, `Pure Error`, `Total`.
    pub source: String,
    /// Sum of squares (partial, type III, for terms).
    pub ss: f64,
    /// Degrees of freedom.
    pub df: usize,
    /// Mean square (None for `Total`).
    pub ms: Option<f64>,
    /// F value (None where undefined or not applicable).
    pub f: Option<f64>,
    /// p-value of `f`.
    pub p: Option<f64>,
}

/// Fit statistics (Design-Expert's "Fit Statistics" panel).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitSummary {
    /// √MSE.
    pub std_dev: Option<f64>,
    /// Mean response.
    pub mean: f64,
    /// 100 · std_dev / |mean|.
    pub cv_percent: Option<f64>,
    /// R² = SS_model / (SS_model + SS_residual) (curvature, when separated, is excluded like a block).
    pub r2: Option<f64>,
    /// Adjusted R².
    pub adj_r2: Option<f64>,
    /// Predicted R² = 1 − PRESS / (SS_model + SS_residual).
    pub pred_r2: Option<f64>,
    /// Prediction error sum of squares Σ (e_i / (1 − h_i))².
    pub press: Option<f64>,
    /// (max ŷ − min ŷ) / √(p · MSE / n), ŷ at the design points, p model parameters with intercept.
    pub adeq_precision: Option<f64>,
}

/// Per-run diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunDiagnostics {
    /// 1-based run index as given.
    pub run: usize,
    /// Observed response.
    pub actual: f64,
    /// Fitted value.
    pub predicted: f64,
    /// actual − predicted.
    pub residual: f64,
    /// Diagonal of the hat matrix.
    pub leverage: f64,
    /// Internally studentised residual e / √(MSE (1 − h)).
    pub student_int: Option<f64>,
    /// Externally studentised residual (deleted-variance t).
    pub student_ext: Option<f64>,
    /// Cook's distance r² h / (p (1 − h)).
    pub cooks: Option<f64>,
    /// DFFITS = t_ext √(h / (1 − h)).
    pub dffits: Option<f64>,
    /// |student_ext| above the outlier limit, or leverage 1.
    pub outlier: bool,
}

/// A term of the natural-unit equation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NaturalTerm {
    /// Monomial name (`Intercept` for the constant).
    pub term: String,
    /// Coefficient in natural units.
    pub coefficient: f64,
}

/// Result of [`fit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fit {
    /// The model actually fitted (aliased terms removed).
    pub model: Model,
    /// Terms removed because they are aliased with earlier terms.
    pub aliased: Vec<String>,
    /// Intercept first, then the terms of `model`, coded units.
    pub coefficients: Vec<Coefficient>,
    /// Natural-unit equation (when ranges were given).
    pub natural_equation: Option<Vec<NaturalTerm>>,
    /// ANOVA rows: Model, terms, Curvature, Residual, Lack of Fit, Pure Error, Total.
    pub anova: Vec<AnovaRow>,
    /// Fit statistics.
    pub fit: FitSummary,
    /// Per-run diagnostics.
    pub runs: Vec<RunDiagnostics>,
    /// Residual degrees of freedom.
    pub residual_df: usize,
    /// Residual mean square (None with 0 residual df).
    pub mse: Option<f64>,
    /// Whether a curvature term was separated.
    pub curvature: bool,
    /// Why quantities are missing, and other remarks.
    pub notes: Vec<String>,
    /// (XᵀX)⁻¹ over the fitted columns (intercept, the model's terms, then the curvature
    /// indicator when separated), for prediction intervals. Not serialised: a fit read
    /// back from JSON has it empty and gives no interval.
    #[serde(skip)]
    pub xtx_inv: Vec<Vec<f64>>,
}

fn is_center(r: &[f64]) -> bool {
    r.iter().all(|v| v.abs() < EPS_LEVEL)
}

fn is_two_level(r: &[f64]) -> bool {
    r.iter().all(|v| (v.abs() - 1.0).abs() < EPS_LEVEL)
}

fn same_point(a: &[f64], b: &[f64]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() < EPS_LEVEL * (1.0 + x.abs()))
}

fn validate(x: &[Vec<f64>], y: &[f64], model: &Model) -> Result<(), StatsError> {
    let k = model.factors.len();
    if x.len() != y.len() {
        return Err(StatsError::Invalid(format!(
            "{} design rows but {} responses",
            x.len(),
            y.len()
        )));
    }
    if y.len() < 2 {
        return Err(StatsError::Invalid("at least 2 runs are needed".into()));
    }
    for (i, r) in x.iter().enumerate() {
        if r.len() != k {
            return Err(StatsError::Invalid(format!(
                "run {} has {} factor values, expected {}",
                i + 1,
                r.len(),
                k
            )));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(StatsError::Invalid(format!(
                "run {}: factor {} is not finite",
                i + 1,
                model.factors[j]
            )));
        }
        if !y[i].is_finite() {
            return Err(StatsError::Invalid(format!(
                "run {}: response is not finite",
                i + 1
            )));
        }
    }
    for t in &model.terms {
        if t.powers.len() != k {
            return Err(StatsError::Invalid(
                "a model term does not match the number of factors".into(),
            ));
        }
    }
    Ok(())
}

/// Decides whether a curvature term applies.
fn wants_curvature(x: &[Vec<f64>], model: &Model, mode: Curvature) -> Result<bool, StatsError> {
    let centers = x.iter().filter(|r| is_center(r)).count();
    let others = x.len() - centers;
    match mode {
        Curvature::Off => Ok(false),
        Curvature::On => {
            if centers == 0 || others == 0 {
                Err(StatsError::Invalid(
                    "a curvature term needs centre points and non-centre points".into(),
                ))
            } else {
                Ok(true)
            }
        }
        Curvature::Auto => Ok(centers > 0
            && others > 0
            && model.terms.iter().all(|t| t.powers.iter().all(|&p| p <= 1))
            && x.iter().all(|r| is_center(r) || is_two_level(r))),
    }
}

fn opt_ratio(a: f64, b: Option<f64>) -> Option<f64> {
    match b {
        Some(b) if b > 0.0 => {
            let v = a / b;
            v.is_finite().then_some(v)
        }
        _ => None,
    }
}

/// Fits `model` to responses `y` at the coded design points `x` (runs × factors).
///
/// Aliased terms (columns in the span of earlier columns, terms taken in model
/// order) are removed and named in [`Fit::aliased`]. Every sum of squares of a
/// term is its partial (type III) sum of squares b²/[(XᵀX)⁻¹]_jj. Lack of fit
/// is tested against pure error from replicated design points.
pub fn fit(x: &[Vec<f64>], y: &[f64], model: &Model, opts: &FitOptions) -> Result<Fit, StatsError> {
    validate(x, y, model)?;
    let n = y.len();
    let mut notes = Vec::new();
    let curvature = wants_curvature(x, model, opts.curvature)?;

    // candidate columns: intercept, terms, curvature indicator
    let mut cols: Vec<Vec<f64>> = vec![vec![1.0; n]];
    let mut kept_terms: Vec<Term> = Vec::new();
    let mut aliased = Vec::new();
    for t in &model.terms {
        let c: Vec<f64> = x.iter().map(|r| t.eval(r)).collect();
        let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
        cols.push(c);
        let r = last_residual_norm(&cols, n);
        if norm == 0.0 || r <= ALIAS_TOL * norm.max(1.0) {
            cols.pop();
            aliased.push(t.name(&model.factors));
        } else {
            kept_terms.push(t.clone());
        }
    }
    if !aliased.is_empty() {
        notes.push(format!("aliased terms removed: {}", aliased.join(", ")));
    }
    let mut curvature = curvature;
    if curvature {
        let c: Vec<f64> = x
            .iter()
            .map(|r| if is_center(r) { 1.0 } else { 0.0 })
            .collect();
        cols.push(c);
        let r = last_residual_norm(&cols, n);
        if r <= ALIAS_TOL * (n as f64).sqrt() {
            cols.pop();
            curvature = false;
            notes.push("curvature is aliased with the model and was not separated".into());
        }
    }
    let fitted_model = Model {
        factors: model.factors.clone(),
        terms: kept_terms,
    };
    let p_all = cols.len();
    let p_model = 1 + fitted_model.terms.len(); // parameters without the curvature column
    let mut ls = lstsq(&cols, y);
    // sums of squares below rounding level (relative to Σ y²) are exactly zero, so that
    // a perfect fit or a constant response gives undefined ratios rather than noise
    let tiny = 1e-24 * y.iter().map(|v| v * v).sum::<f64>();
    let zap = |v: f64| if v.abs() <= tiny { 0.0 } else { v };
    ls.rss = zap(ls.rss);
    let df_res = n - p_all;
    let mse = if df_res > 0 {
        Some(ls.rss / df_res as f64)
    } else {
        None
    };
    if df_res > 0 && ls.rss == 0.0 {
        notes.push("the model fits exactly (residual sum of squares 0): F, t and studentised values are undefined".into());
    }
    if df_res == 0 {
        notes.push("the residual has 0 degrees of freedom: F, p, standard errors and diagnostics are undefined".into());
    }

    let mean = y.iter().sum::<f64>() / n as f64;
    let ss_tot: f64 = zap(y.iter().map(|v| (v - mean).powi(2)).sum());
    let fitted: Vec<f64> = (0..n)
        .map(|i| (0..p_all).map(|j| cols[j][i] * ls.beta[j]).sum())
        .collect();
    let resid: Vec<f64> = y.iter().zip(&fitted).map(|(a, b)| a - b).collect();

    // partial sums of squares
    let partial = |j: usize| zap(ls.beta[j].powi(2) / ls.cov_unscaled[j][j]);
    let f_test = |ms: f64, df: usize| -> (Option<f64>, Option<f64>) {
        let f = opt_ratio(ms, mse);
        let p = f.and_then(|f| f_upper_p(f, df as f64, df_res as f64));
        (f, p)
    };

    // model SS = RSS(intercept [+ curvature]) − RSS(full)
    let mut base = vec![cols[0].clone()];
    if curvature {
        base.push(cols[p_all - 1].clone());
    }
    let rss_base = lstsq(&base, y).rss;
    let ss_model = zap((rss_base - ls.rss).max(0.0));
    let df_model = fitted_model.terms.len();
    let mut anova = Vec::new();
    {
        let ms = (df_model > 0).then(|| ss_model / df_model as f64);
        let (f, p) = match ms {
            Some(ms) => f_test(ms, df_model),
            None => (None, None),
        };
        anova.push(AnovaRow {
            source: "Model".into(),
            ss: ss_model,
            df: df_model,
            ms,
            f,
            p,
        });
    }
    for (m, t) in fitted_model.terms.iter().enumerate() {
        let ss = partial(m + 1);
        let (f, p) = f_test(ss, 1);
        anova.push(AnovaRow {
            source: t.name(&model.factors),
            ss,
            df: 1,
            ms: Some(ss),
            f,
            p,
        });
    }
    let ss_curv = if curvature { partial(p_all - 1) } else { 0.0 };
    if curvature {
        let (f, p) = f_test(ss_curv, 1);
        anova.push(AnovaRow {
            source: "Curvature".into(),
            ss: ss_curv,
            df: 1,
            ms: Some(ss_curv),
            f,
            p,
        });
    }
    anova.push(AnovaRow {
        source: "Residual".into(),
        ss: ls.rss,
        df: df_res,
        ms: mse,
        f: None,
        p: None,
    });

    // pure error from replicated points
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for i in 0..n {
        match groups.iter_mut().find(|g| same_point(&x[g[0]], &x[i])) {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    let mut ss_pe: f64 = 0.0;
    let mut df_pe = 0usize;
    for g in &groups {
        if g.len() > 1 {
            let m = g.iter().map(|&i| y[i]).sum::<f64>() / g.len() as f64;
            ss_pe += g.iter().map(|&i| (y[i] - m).powi(2)).sum::<f64>();
            df_pe += g.len() - 1;
        }
    }
    let ss_pe = zap(ss_pe);
    if df_pe > 0 && df_pe <= df_res {
        let df_lof = df_res - df_pe;
        let ms_pe = ss_pe / df_pe as f64;
        if df_lof > 0 {
            let ss_lof = zap((ls.rss - ss_pe).max(0.0));
            let ms_lof = ss_lof / df_lof as f64;
            let f = opt_ratio(ms_lof, Some(ms_pe));
            let p = f.and_then(|f| f_upper_p(f, df_lof as f64, df_pe as f64));
            anova.push(AnovaRow {
                source: "Lack of Fit".into(),
                ss: ss_lof,
                df: df_lof,
                ms: Some(ms_lof),
                f,
                p,
            });
        } else {
            notes.push(
                "no degrees of freedom for lack of fit: the residual is all pure error".into(),
            );
        }
        anova.push(AnovaRow {
            source: "Pure Error".into(),
            ss: ss_pe,
            df: df_pe,
            ms: Some(ms_pe),
            f: None,
            p: None,
        });
    } else {
        notes.push("no replicated points: lack of fit cannot be tested".into());
    }
    anova.push(AnovaRow {
        source: "Total".into(),
        ss: ss_tot,
        df: n - 1,
        ms: None,
        f: None,
        p: None,
    });

    // fit statistics; the curvature SS is removed from the total like a block
    let ss_eff = ss_model + ls.rss;
    let df_eff = df_model + df_res;
    let std_dev = mse.map(f64::sqrt);
    let cv_percent = std_dev.and_then(|s| opt_ratio(100.0 * s, Some(mean.abs())));
    let r2 = (ss_eff > 0.0).then(|| 1.0 - ls.rss / ss_eff);
    let adj_r2 = match mse {
        Some(m) if ss_eff > 0.0 && df_eff > 0 => Some(1.0 - m / (ss_eff / df_eff as f64)),
        _ => None,
    };
    let press = if ls.leverage.iter().all(|&h| h < 1.0 - 1e-10) {
        Some(
            resid
                .iter()
                .zip(&ls.leverage)
                .map(|(e, h)| (e / (1.0 - h)).powi(2))
                .sum::<f64>(),
        )
    } else {
        notes.push("a run has leverage 1: PRESS and predicted R² are undefined".into());
        None
    };
    let pred_r2 = press.and_then(|pr| (ss_eff > 0.0).then(|| 1.0 - pr / ss_eff));
    let adeq_precision = mse.and_then(|m| {
        let (lo, hi) = fitted
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        opt_ratio(hi - lo, Some((p_model as f64 * m / n as f64).sqrt()))
    });

    // coefficients
    let tq = if df_res > 0 {
        t_quantile_upper((1.0 - opts.confidence) / 2.0, df_res as f64)
    } else {
        None
    };
    let names: Vec<String> = std::iter::once("Intercept".to_string())
        .chain(fitted_model.terms.iter().map(|t| t.name(&model.factors)))
        .collect();
    let natural = match &opts.ranges {
        Some(r) => {
            crate::doe::check_ranges(r, model.factors.len())
                .map_err(|e| StatsError::Invalid(e.to_string()))?;
            Some(to_natural_equation(&fitted_model, &ls.beta[..p_model], r))
        }
        None => None,
    };
    let mut coefficients = Vec::new();
    for (j, name) in names.iter().enumerate() {
        let b = ls.beta[j];
        let se = mse.map(|m| (m * ls.cov_unscaled[j][j]).sqrt());
        let t = se.and_then(|s| opt_ratio(b, Some(s)));
        let p = t.and_then(|t| t_two_sided_p(t, df_res as f64));
        let (ci_low, ci_high) = match (se, tq) {
            (Some(s), Some(q)) => (Some(b - q * s), Some(b + q * s)),
            _ => (None, None),
        };
        let vif = (j > 0).then(|| {
            let c = &cols[j];
            let m = c.iter().sum::<f64>() / n as f64;
            let ssx: f64 = c.iter().map(|v| (v - m).powi(2)).sum();
            ls.cov_unscaled[j][j] * ssx
        });
        let nat = natural.as_ref().map(|eq: &Vec<NaturalTerm>| {
            let key = if j == 0 {
                "Intercept".to_string()
            } else {
                name.clone()
            };
            eq.iter()
                .find(|t| t.term == key)
                .map_or(0.0, |t| t.coefficient)
        });
        coefficients.push(Coefficient {
            term: name.clone(),
            coded: b,
            natural: nat,
            se,
            ci_low,
            ci_high,
            t,
            p,
            vif,
        });
    }

    // per-run diagnostics
    let p_f = p_all as f64;
    let runs = (0..n)
        .map(|i| {
            let h = ls.leverage[i];
            let e = resid[i];
            let free = 1.0 - h;
            let r_int =
                mse.and_then(|m| opt_ratio(e, Some((m * free).sqrt())).filter(|_| free > 1e-10));
            let r_ext = r_int.and_then(|r| {
                let d = df_res as f64 - 1.0;
                let den = df_res as f64 - r * r;
                (d > 0.0 && den > 0.0).then(|| r * (d / den).sqrt())
            });
            let cooks = r_int.map(|r| r * r * h / (p_f * free));
            let dffits = r_ext.map(|t| t * (h / free).sqrt());
            let outlier = free <= 1e-10 || r_ext.is_some_and(|t| t.abs() > opts.outlier_t);
            RunDiagnostics {
                run: i + 1,
                actual: y[i],
                predicted: fitted[i],
                residual: e,
                leverage: h,
                student_int: r_int,
                student_ext: r_ext,
                cooks,
                dffits,
                outlier,
            }
        })
        .collect();

    Ok(Fit {
        model: fitted_model,
        aliased,
        coefficients,
        natural_equation: natural,
        anova,
        fit: FitSummary {
            std_dev,
            mean,
            cv_percent,
            r2,
            adj_r2,
            pred_r2,
            press,
            adeq_precision,
        },
        runs,
        residual_df: df_res,
        mse,
        curvature,
        notes,
        xtx_inv: ls.cov_unscaled,
    })
}

/// [`fit`] on the runs of a generated design (coded units).
pub fn fit_design(
    design: &crate::doe::Design,
    y: &[f64],
    model: &Model,
    opts: &FitOptions,
) -> Result<Fit, StatsError> {
    fit(&design.runs, y, model, opts)
}

/// The fitted response at a coded point (curvature, if separated, is not part of the surface).
pub fn predict(fit: &Fit, coded: &[f64]) -> f64 {
    fit.coefficients[0].coded
        + fit
            .model
            .terms
            .iter()
            .zip(&fit.coefficients[1..])
            .map(|(t, c)| c.coded * t.eval(coded))
            .sum::<f64>()
}

/// The prediction interval, at `level` (0.95 for 95 %), for the mean of `m` new runs at a
/// coded point: ŷ ± t(α/2, ν) · √(MSE · (1/m + x₀ᵀ(XᵀX)⁻¹x₀)), α = 1 − level, ν the
/// residual degrees of freedom, x₀ the model's columns at the point (the curvature
/// indicator, when separated, 0 like [`predict`]). `None` when it is undefined: no
/// residual degrees of freedom, `m` = 0, a level outside (0, 1), a point of the wrong
/// length or not finite, or a fit without (XᵀX)⁻¹ (read back from JSON).
pub fn prediction_interval(fit: &Fit, coded: &[f64], m: usize, level: f64) -> Option<[f64; 2]> {
    if m == 0 || !(level > 0.0 && level < 1.0) {
        return None;
    }
    let quad = leverage(fit, coded)?;
    let mse = fit.mse?;
    let t = t_quantile_upper((1.0 - level) / 2.0, fit.residual_df as f64)?;
    let y = predict(fit, coded);
    let half = t * (mse * (1.0 / m as f64 + quad)).sqrt();
    (y.is_finite() && half.is_finite()).then_some([y - half, y + half])
}

/// x₀ᵀ(XᵀX)⁻¹x₀ at a coded point: the variance of the fitted mean there in units of the
/// error variance (at a design run, its leverage). Small near the design's centre, large
/// in its corners and outside it. `None` for a point of the wrong length or not finite,
/// or a fit without (XᵀX)⁻¹ (read back from JSON).
pub fn leverage(fit: &Fit, coded: &[f64]) -> Option<f64> {
    let p = fit.xtx_inv.len();
    if coded.len() != fit.model.factors.len()
        || coded.iter().any(|v| !v.is_finite())
        || p != 1 + fit.model.terms.len() + usize::from(fit.curvature)
        || fit.xtx_inv.iter().any(|r| r.len() != p)
    {
        return None;
    }
    let mut x0: Vec<f64> = std::iter::once(1.0)
        .chain(fit.model.terms.iter().map(|t| t.eval(coded)))
        .collect();
    x0.resize(p, 0.0);
    let quad: f64 = (0..p)
        .map(|i| x0[i] * (0..p).map(|j| fit.xtx_inv[i][j] * x0[j]).sum::<f64>())
        .sum();
    quad.is_finite().then_some(quad.max(0.0))
}

fn binom(n: u32, k: u32) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// Expands the coded polynomial into natural units: x_c = (x − centre) / half-range.
/// Monomials of the model come first in model order, then any extra monomials a
/// non-hierarchical model produces.
pub fn to_natural_equation(model: &Model, beta: &[f64], ranges: &[Range]) -> Vec<NaturalTerm> {
    let k = model.factors.len();
    let mut poly: indexmap::IndexMap<Vec<u32>, f64> = indexmap::IndexMap::new();
    poly.insert(vec![0; k], 0.0);
    for t in &model.terms {
        poly.insert(t.powers.clone(), 0.0);
    }
    let mut add = |powers: &[u32], b: f64| {
        // expand ∏_i ((x_i − c_i)/h_i)^{p_i}
        let mut acc: Vec<(Vec<u32>, f64)> = vec![(vec![0; k], b)];
        for (i, &p) in powers.iter().enumerate() {
            if p == 0 {
                continue;
            }
            let (c, h) = (ranges[i].center(), ranges[i].half());
            let mut next = Vec::new();
            for (mono, coef) in &acc {
                for q in 0..=p {
                    let mut m = mono.clone();
                    m[i] += q;
                    let v = coef * binom(p, q) * (-c).powi((p - q) as i32) / h.powi(p as i32);
                    next.push((m, v));
                }
            }
            acc = next;
        }
        for (m, v) in acc {
            *poly.entry(m).or_insert(0.0) += v;
        }
    };
    add(&vec![0; k], beta[0]);
    for (t, &b) in model.terms.iter().zip(&beta[1..]) {
        add(&t.powers, b);
    }
    poly.into_iter()
        .map(|(m, v)| {
            let term = if m.iter().all(|&p| p == 0) {
                "Intercept".to_string()
            } else {
                Term { powers: m }.name(&model.factors)
            };
            NaturalTerm {
                term,
                coefficient: v,
            }
        })
        .collect()
}
