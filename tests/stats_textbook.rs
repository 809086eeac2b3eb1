//! Published textbook response-surface examples.
//!
//! Source: D. C. Montgomery, *Design and Analysis of Experiments*, 8th ed., Wiley
//! (2013), chapter 11 (Response Surface Methods and Designs): Example 11.1 (first-
//! order model with centre points, steepest ascent) and Example 11.2 (chemical
//! process central composite design, Table 11.6 data). Page numbers are not cited
//! because they could not be checked here; the data and the printed model
//! coefficients are those of the examples. Where the book's printed ANOVA figures
//! were not recalled with certainty, the expected value was derived by hand from the
//! data instead (the derivation is written next to the assertion).

mod stats_common;
use stats_common::{example_11_2, names};

use calib::doe::{self, Range};
use calib::stats::{
    self, Curvature, FitOptions, Goal, Model, OptimizeOptions, ResponseGoal, Surface,
};

fn row<'a>(f: &'a stats::Fit, src: &str) -> &'a stats::AnovaRow {
    f.anova
        .iter()
        .find(|r| r.source == src)
        .unwrap_or_else(|| panic!("no ANOVA row {src}"))
}

/// Example 11.1: 2² factorial in time (30–40 min) and temperature (150–160 °F) plus 5 centre points.
fn example_11_1() -> (Vec<Vec<f64>>, Vec<f64>) {
    let x = vec![
        vec![-1.0, -1.0],
        vec![-1.0, 1.0],
        vec![1.0, -1.0],
        vec![1.0, 1.0],
        vec![0.0, 0.0],
        vec![0.0, 0.0],
        vec![0.0, 0.0],
        vec![0.0, 0.0],
        vec![0.0, 0.0],
    ];
    let y = vec![39.3, 40.0, 40.9, 41.5, 40.3, 40.5, 40.7, 40.2, 40.6];
    (x, y)
}

#[test]
fn montgomery_11_1_first_order_model() {
    // Book: ŷ = 40.44 + 0.775 x1 + 0.325 x2; regression SS 2.8250 (2 df), residual
    // 0.1772 (6 df). By hand: b1 = (−39.3 − 40.0 + 40.9 + 41.5)/4 = 0.775,
    // b2 = (−39.3 + 40.0 − 40.9 + 41.5)/4 = 0.325, SS = 4(b1² + b2²) = 2.825,
    // residual = 0.0025 + 0.002722 + 0.172 (next test) = 0.177222, so
    // F = (2.825/2)/(0.177222/6) = 47.821 (the book's 47.83 divides by the rounded
    // 0.1772). Tolerances: 1e-9 for exact sums, 0.001 for F, half a unit of the last
    // printed digit otherwise.
    let (x, y) = example_11_1();
    let m = Model::parse("linear", &names(&["x1", "x2"])).unwrap();
    let off = FitOptions {
        curvature: Curvature::Off,
        ..FitOptions::default()
    };
    let f = stats::fit(&x, &y, &m, &off).unwrap();
    let c: Vec<f64> = f.coefficients.iter().map(|c| c.coded).collect();
    assert!(
        (c[0] - 40.44).abs() < 0.005 && (c[1] - 0.775).abs() < 1e-9 && (c[2] - 0.325).abs() < 1e-9
    );
    assert!((row(&f, "Model").ss - 2.825).abs() < 1e-9);
    assert!((row(&f, "Residual").ss - 0.1772).abs() < 0.00005);
    assert_eq!(row(&f, "Residual").df, 6);
    let resid = 0.0025 + 4.0 * 5.0 * (40.425f64 - 40.46).powi(2) / 9.0 + 0.172;
    assert!((row(&f, "Model").f.unwrap() - (2.825 / 2.0) / (resid / 6.0)).abs() < 0.001);
    assert!((row(&f, "Model").f.unwrap() - 47.83).abs() < 0.01);
}

#[test]
fn montgomery_11_1_interaction_curvature_and_pure_error() {
    // Book: interaction SS 0.0025, pure quadratic (curvature) SS 0.0027, pure error
    // SS 0.1720 with 4 df. By hand: b12 = (39.3 − 40.0 − 40.9 + 41.5)/4 = −0.025,
    // SS = 4 b12² = 0.0025; curvature SS = nF nC (ȳF − ȳC)²/(nF + nC)
    // = 4·5·(40.425 − 40.46)²/9 = 0.002722; pure error = Σ (y_c − 40.46)² = 0.172;
    // F = SS / (0.172/4). Tolerance 1e-6 (exact arithmetic up to rounding).
    let (x, y) = example_11_1();
    let m = Model::parse("2fi", &names(&["x1", "x2"])).unwrap();
    let f = stats::fit(&x, &y, &m, &FitOptions::default()).unwrap();
    assert!(f.curvature);
    let ms_pe = 0.172 / 4.0;
    assert!((row(&f, "x1*x2").ss - 0.0025).abs() < 1e-6);
    assert!((row(&f, "x1*x2").f.unwrap() - 0.0025 / ms_pe).abs() < 1e-6);
    let curv = 4.0 * 5.0 * (40.425f64 - 40.46).powi(2) / 9.0;
    assert!((row(&f, "Curvature").ss - curv).abs() < 1e-9);
    assert!((row(&f, "Curvature").f.unwrap() - curv / ms_pe).abs() < 1e-6);
    assert!((row(&f, "Pure Error").ss - 0.172).abs() < 1e-9);
    assert_eq!(row(&f, "Pure Error").df, 4);
    assert_eq!(f.residual_df, 4);
    assert!(f.anova.iter().all(|r| r.source != "Lack of Fit"));
}

/// Normal equations solved by Gauss–Jordan elimination: an independent check of the QR solution.
fn normal_equations(x: &[Vec<f64>], y: &[f64], m: &Model) -> Vec<f64> {
    let p = m.terms.len() + 1;
    let cols: Vec<Vec<f64>> = x
        .iter()
        .map(|r| {
            std::iter::once(1.0)
                .chain(m.terms.iter().map(|t| t.eval(r)))
                .collect()
        })
        .collect();
    let mut a = vec![vec![0.0; p + 1]; p];
    for (r, &yi) in cols.iter().zip(y) {
        for i in 0..p {
            for j in 0..p {
                a[i][j] += r[i] * r[j];
            }
            a[i][p] += r[i] * yi;
        }
    }
    for i in 0..p {
        let piv = (i..p)
            .max_by(|&u, &v| a[u][i].abs().total_cmp(&a[v][i].abs()))
            .unwrap();
        a.swap(i, piv);
        let pivot = a[i].clone();
        for (r, row) in a.iter_mut().enumerate() {
            if r != i {
                let f = row[i] / pivot[i];
                for (v, pv) in row.iter_mut().zip(&pivot).skip(i) {
                    *v -= f * pv;
                }
            }
        }
    }
    (0..p).map(|i| a[i][p] / a[i][i]).collect()
}

#[test]
fn montgomery_11_2_yield_and_viscosity_quadratics() {
    // Book (§11.3.4): ŷ1 = 79.94 + 0.99 x1 + 0.52 x2 + 0.25 x1x2 − 1.38 x1² − 1.00 x2²,
    // ŷ2 = 70.00 − 0.16 x1 − 0.95 x2 − 1.25 x1x2 − 0.69 x1² − 6.69 x2².
    // Printed to 2 decimals: tolerance 0.006 (half a unit plus the book's rounding of
    // 0.995 to 0.99). Independent check: normal equations by Gauss–Jordan (1e-8).
    // By hand: b1 = (1.5 + 2.5 + 1.414·2.8)/8 = 0.9949, b12 = (76.5 − 77 − 78 + 79.5)/4 = 0.25.
    let (x, [y1, y2, _]) = example_11_2();
    let m = Model::parse("quadratic", &names(&["x1", "x2"])).unwrap();
    assert_eq!(m.term_names(), ["x1", "x2", "x1*x2", "x1^2", "x2^2"]);
    for (y, book) in [
        (&y1, [79.94, 0.99, 0.52, 0.25, -1.38, -1.00]),
        (&y2, [70.00, -0.16, -0.95, -1.25, -0.69, -6.69]),
    ] {
        let f = stats::fit(&x, y, &m, &FitOptions::default()).unwrap();
        let ne = normal_equations(&x, y, &m);
        for ((c, b), n) in f.coefficients.iter().zip(book).zip(&ne) {
            assert!(
                (c.coded - b).abs() <= 0.006,
                "{}: {} vs book {b}",
                c.term,
                c.coded
            );
            assert!(
                (c.coded - n).abs() < 1e-8,
                "{}: QR {} vs normal equations {n}",
                c.term,
                c.coded
            );
        }
    }
    let f = stats::fit(&x, &y1, &m, &FitOptions::default()).unwrap();
    assert!(
        (f.coefficients[1].coded - (1.5 + 2.5 + 1.414 * 2.8) / (4.0 + 2.0 * 1.414f64.powi(2)))
            .abs()
            < 1e-9
    );
    // pure error from the 5 centres: mean 79.94, Σ dev² = 0.0016 + 0.1296 + 0.0036 + 0.0576 + 0.0196 = 0.212
    assert!((row(&f, "Pure Error").ss - 0.212).abs() < 1e-9);
    assert_eq!(row(&f, "Pure Error").df, 4);
    assert_eq!(row(&f, "Lack of Fit").df, 3);
    assert_eq!(f.residual_df, 7);
}

#[test]
fn montgomery_11_2_molecular_weight_is_first_order() {
    // Book (§11.3.4): ŷ3 = 3386.2 + 205.1 x1 + 177.4 x2, printed to 1 decimal (±0.06).
    // By hand: b1 = (−2940 − 3470 + 3680 + 3890 + 1.414(3360 − 3020))/8 = 205.1.
    let (x, [_, _, y3]) = example_11_2();
    let m = Model::parse("linear", &names(&["x1", "x2"])).unwrap();
    let off = FitOptions {
        curvature: Curvature::Off,
        ..FitOptions::default()
    };
    let f = stats::fit(&x, &y3, &m, &off).unwrap();
    for (c, b) in f.coefficients.iter().zip([3386.2, 205.1, 177.4]) {
        assert!((c.coded - b).abs() <= 0.06, "{}: {}", c.term, c.coded);
    }
}

#[test]
fn montgomery_11_2_multiple_response_desirability() {
    // Book (§11.3.4) optimisation goals: maximise yield (acceptable from 78.5),
    // viscosity 62–68 with target 65, molecular weight 3200–3400. The book's optimum
    // coordinates are not asserted (not recalled with certainty); instead every
    // solution found must meet all three constraints (checked by re-evaluating the
    // fitted surfaces, tolerance 1e-9) and lie inside the CCD's axial radius.
    let (x, [y1, y2, y3]) = example_11_2();
    let f2 = names(&["x1", "x2"]);
    let q = Model::parse("quadratic", &f2).unwrap();
    let l = Model::parse("linear", &f2).unwrap();
    let off = FitOptions {
        curvature: Curvature::Off,
        ..FitOptions::default()
    };
    let s1 = Surface::of(&stats::fit(&x, &y1, &q, &off).unwrap());
    let s2 = Surface::of(&stats::fit(&x, &y2, &q, &off).unwrap());
    let s3 = Surface::of(&stats::fit(&x, &y3, &l, &off).unwrap());
    let goals = [
        ResponseGoal::new("yield", s1.clone(), Goal::Maximize, 78.5, 80.0),
        ResponseGoal::new("viscosity", s2.clone(), Goal::Target(65.0), 62.0, 68.0),
        ResponseGoal::new("mw", s3.clone(), Goal::InRange, 3200.0, 3400.0),
    ];
    let ranges = vec![Range::new(80.0, 90.0), Range::new(170.0, 180.0)];
    let opts = OptimizeOptions {
        starts: x.clone(),
        ranges: Some(ranges),
        ..OptimizeOptions::default()
    };
    let o = stats::optimize(&goals, 2, &opts).unwrap();
    assert!(!o.solutions.is_empty());
    assert_eq!(o.solution_set_dimension, Some(1)); // one target for two factors
    for s in &o.solutions {
        assert!(s.desirability > 0.0 && s.desirability <= 1.0);
        let (a, b, c) = (s1.eval(&s.coded), s2.eval(&s.coded), s3.eval(&s.coded));
        assert!(
            a >= 78.5 - 1e-9
                && (62.0 - 1e-9..=68.0 + 1e-9).contains(&b)
                && (3200.0 - 1e-9..=3400.0 + 1e-9).contains(&c)
        );
        assert!((a - s.predicted[0]).abs() < 1e-9);
        let nat = s.natural.as_ref().unwrap();
        assert!(
            (nat[0] - doe::to_natural(&s.coded, &opts.ranges.clone().unwrap())[0]).abs() < 1e-12
        );
    }
    // the ranking is by desirability
    assert!(o
        .solutions
        .windows(2)
        .all(|w| w[0].desirability >= w[1].desirability));
}
