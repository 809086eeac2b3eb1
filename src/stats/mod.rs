//! Response-surface statistics with Design-Expert parity: least squares by QR,
//! ANOVA with partial sums of squares, curvature and lack of fit, fit
//! statistics, diagnostics, backward reduction and desirability optimisation.
//!
//! Free functions over plain, serde-serialisable data; no I/O. Undefined
//! quantities are `None` (with a reason in the result's `notes`), never NaN.

pub mod dist;
mod fit;
mod linalg;
pub mod model;
mod optimize;
mod reduce;

pub use fit::{
    fit, fit_design, leverage, predict, prediction_interval, to_natural_equation, AnovaRow,
    Coefficient, Curvature, Fit, FitOptions, FitSummary, NaturalTerm, RunDiagnostics,
};
pub use model::{Model, Order, Term};
pub use optimize::{
    desirability, optimize, Goal, Optimization, OptimizeOptions, ResponseGoal, Solution, Surface,
};
pub use reduce::{backward, Reduction, RemovedTerm};

/// Errors of the statistics layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// The input cannot be analysed (with the reason).
    #[error("{0}")]
    Invalid(String),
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
