//! The prediction interval for the mean of m new runs,
//! ŷ ± t(α/2, ν) · √(MSE · (1/m + x₀ᵀ(XᵀX)⁻¹x₀)), against a hand computation and an
//! independent numerical reference.

mod stats_common;
use stats_common::{example_11_2, names};

use calib::stats::{self, FitOptions, Model, Order};

/// Simple linear regression, where x₀ᵀ(XᵀX)⁻¹x₀ = 1/n + (x₀ − x̄)²/Sxx (any regression
/// text, e.g. Montgomery & Runger, *Applied Statistics and Probability for Engineers*,
/// the prediction interval of section 11-7). Worked by hand: x = −1, −0.5, 0, 0.5, 1 and
/// y = 1.0, 1.9, 3.2, 3.8, 5.1 give b₁ = 2.02 (Sxy 5.05 / Sxx 2.5), b₀ = ȳ = 3.0,
/// residuals 0.02, −0.09, 0.2, −0.21, 0.08, SSE 0.099, MSE 0.033; t(0.025, 3) =
/// 3.182446305 (the t table's 3.182). Tolerance 1e-9 (the t quantile is bisected to 1e-12).
#[test]
fn simple_regression_by_hand() {
    let x: Vec<Vec<f64>> = [-1.0, -0.5, 0.0, 0.5, 1.0]
        .iter()
        .map(|v| vec![*v])
        .collect();
    let y = [1.0, 1.9, 3.2, 3.8, 5.1];
    let model = Model::standard(Order::Linear, &names(&["A"]));
    let fit = stats::fit(&x, &y, &model, &FitOptions::default()).expect("fit");
    let mse = 0.099 / 3.0;
    assert!((fit.mse.expect("mse") - mse).abs() < 1e-12);
    let t = 3.182_446_305_284_263;
    for (x0, m) in [(0.7f64, 1usize), (0.7, 4), (-1.3, 2)] {
        let yhat = 3.0 + 2.02 * x0;
        let half = t * (mse * (1.0 / m as f64 + 1.0 / 5.0 + x0 * x0 / 2.5)).sqrt();
        let [lo, hi] = stats::prediction_interval(&fit, &[x0], m, 0.95).expect("interval");
        assert!((lo - (yhat - half)).abs() < 1e-9, "x0 {x0} m {m}: {lo}");
        assert!((hi - (yhat + half)).abs() < 1e-9, "x0 {x0} m {m}: {hi}");
    }
}

/// Montgomery, *Design and Analysis of Experiments*, Example 11.2 (the yield of the
/// central composite design, α = 1.414), full quadratic. Reference computed once with
/// numpy 2.4 and scipy in a one-off python3 script (explicit X, `inv(X.T @ X)`,
/// `scipy.stats.t.ppf`), its numbers pasted below. The script:
/// X = [1, A, B, AB, A², B²], β = lstsq(X, y), MSE = SSE/7,
/// ŷ ± t.ppf(1 − (1 − level)/2, 7) · √(MSE (1/m + x₀ᵀ inv(XᵀX) x₀)). Tolerance 1e-9.
#[test]
fn central_composite_against_numpy() {
    let (x, [y, _, _]) = example_11_2();
    let model = Model::standard(Order::Quadratic, &names(&["A", "B"]));
    let fit = stats::fit(&x, &y, &model, &FitOptions::default()).expect("fit");
    assert_eq!(fit.residual_df, 7);
    for (x0, m, level, lo_ref, hi_ref) in [
        (
            [0.389, 0.306],
            1,
            0.95,
            79.52542418073627,
            80.89936168062617,
        ),
        (
            [0.389, 0.306],
            3,
            0.95,
            79.75676388760716,
            80.66802197375527,
        ),
        ([-1.2, 0.8], 2, 0.90, 75.7503332683937, 76.8398957993874),
    ] {
        let [lo, hi] = stats::prediction_interval(&fit, &x0, m, level).expect("interval");
        assert!((lo - lo_ref).abs() < 1e-9, "{x0:?} m {m}: {lo} vs {lo_ref}");
        assert!((hi - hi_ref).abs() < 1e-9, "{x0:?} m {m}: {hi} vs {hi_ref}");
    }
}

/// Undefined cases give `None`, never NaN.
#[test]
fn undefined_intervals_are_none() {
    let x: Vec<Vec<f64>> = [-1.0, 1.0].iter().map(|v| vec![*v]).collect();
    let model = Model::standard(Order::Linear, &names(&["A"]));
    let exact = stats::fit(&x, &[1.0, 2.0], &model, &FitOptions::default()).expect("fit");
    assert_eq!(exact.residual_df, 0);
    assert_eq!(stats::prediction_interval(&exact, &[0.0], 1, 0.95), None);
    // (Not −1, 0, 1: a two-level design with a centre point separates curvature.)
    let x: Vec<Vec<f64>> = [-1.0, -0.5, 0.5, 1.0].iter().map(|v| vec![*v]).collect();
    let fit = stats::fit(&x, &[1.0, 2.5, 2.0, 3.0], &model, &FitOptions::default()).expect("fit");
    assert!(stats::prediction_interval(&fit, &[0.0], 1, 0.95).is_some());
    assert_eq!(stats::prediction_interval(&fit, &[0.0], 0, 0.95), None);
    assert_eq!(stats::prediction_interval(&fit, &[0.0], 1, 1.0), None);
    assert_eq!(stats::prediction_interval(&fit, &[f64::NAN], 1, 0.95), None);
    assert_eq!(stats::prediction_interval(&fit, &[0.0, 0.0], 1, 0.95), None);
    // Read back from JSON, a fit has no (XᵀX)⁻¹.
    let back: stats::Fit =
        serde_json::from_str(&serde_json::to_string(&fit).expect("json")).expect("parse");
    assert_eq!(stats::prediction_interval(&back, &[0.0], 1, 0.95), None);
}

/// At a design run, x₀ᵀ(XᵀX)⁻¹x₀ is that run's leverage, the diagonal of the hat matrix
/// the fit reports (computed there from the QR factors, independently of (XᵀX)⁻¹);
/// tolerance 1e-9. A rotatable central composite design with five centre points has
/// nearly uniform precision out to about r = 1 (a slight dip, 0.200 at the centre, 0.198
/// at r = 0.7) and then loses it fast (0.61 at the axial distance): what ranks equally
/// desirable optima.
#[test]
fn leverage_is_the_hat_diagonal_and_grows_off_centre() {
    let (x, [y, ..]) = example_11_2();
    let model = Model::standard(Order::Quadratic, &names(&["A", "B"]));
    let fit = stats::fit(&x, &y, &model, &FitOptions::default()).expect("fit");
    for (run, xi) in fit.runs.iter().zip(&x) {
        let h = stats::leverage(&fit, xi).expect("leverage");
        assert!(
            (h - run.leverage).abs() < 1e-9,
            "{xi:?}: {h} vs {}",
            run.leverage
        );
    }
    let at = |r: f64| stats::leverage(&fit, &[r / 2f64.sqrt(), r / 2f64.sqrt()]).expect("h");
    assert!((at(0.0) - at(0.7)).abs() < 0.01, "{} {}", at(0.0), at(0.7));
    assert!(at(1.4) > 3.0 * at(0.7), "{} {}", at(0.7), at(1.4));
    assert!(stats::leverage(&fit, &[f64::NAN, 0.0]).is_none());
}
