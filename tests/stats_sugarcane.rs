//! Reference case: the sugarcane tail-leaf calibration study
//! (`tests/data/`, copied from `shared/data/sugarcane/`; see its README).
//! Tables 2–6 and equations 12–13 of the study, analysed as Design-Expert 12 does.

mod stats_common;
use stats_common::{bbd_ranges, names, rows, table, EQ13};

use calib::csv;
use calib::doe::{self, Range};
use calib::stats::{
    self, Curvature, FitOptions, Goal, Model, OptimizeOptions, ResponseGoal, Surface,
};

/// Rounds as the paper prints: to `digits` significant figures.
fn sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let e = v.abs().log10().floor() as i32;
    let f = 10f64.powi(digits - 1 - e);
    (v * f).round() / f
}

/// Number of significant digits of a printed number (e.g. "0.9145" → 4, "77.19" → 4, "0.014" → 2).
fn printed_digits(s: &str) -> i32 {
    let d: String = s.chars().filter(|c| c.is_ascii_digit()).collect();
    d.trim_start_matches('0').len() as i32
}

fn printed_decimals(s: &str) -> i32 {
    s.split_once('.').map_or(0, |(_, d)| d.len() as i32)
}

const PB_FACTORS: [&str; 13] = [
    "x1", "x2", "x3", "x4", "x5", "x6", "x7", "x8", "x9", "x10", "x11", "x12", "x13",
];
const BBD_FACTORS: [&str; 4] = ["x1", "x4", "x8", "x11"];

fn bbd_data() -> (Vec<Vec<f64>>, Vec<f64>, Vec<Range>) {
    let t = table("table5_bbd_runs.csv");
    let nat = rows(&t, &BBD_FACTORS);
    let ranges = bbd_ranges();
    let coded = nat.iter().map(|r| doe::to_coded(r, &ranges)).collect();
    (
        coded,
        csv::column(&t, "stacking_angle_deg").unwrap(),
        ranges,
    )
}

#[test]
fn table3_plackett_burman_anova_with_curvature() {
    // Reference: Table 3 of the study (printed SS, F, p). Each value must equal the
    // printed one when rounded to the printed precision (half a unit in the last
    // printed digit). The residual must have 6 df with MSE ≈ 3.117 (README).
    let t = table("table2_pb_runs.csv");
    let x = rows(&t, &PB_FACTORS);
    let y = csv::column(&t, "stacking_angle_deg").unwrap();
    let model = Model::parse("linear", &names(&PB_FACTORS)).unwrap();
    let f = stats::fit(&x, &y, &model, &FitOptions::default()).unwrap();
    assert!(f.curvature, "curvature must be separated automatically");
    assert_eq!(f.residual_df, 6);
    assert!(
        (f.mse.unwrap() - 3.117).abs() < 0.0005,
        "mse {}",
        f.mse.unwrap()
    );
    let t3 = table("table3_pb_anova.csv");
    for row in &t3.rows {
        let a = f
            .anova
            .iter()
            .find(|r| r.source == row[0])
            .unwrap_or_else(|| panic!("no row {}", row[0]));
        let (ss, fv, pv) = (&row[1], &row[2], &row[3]);
        let dec = printed_decimals(ss);
        assert!(
            (a.ss - ss.parse::<f64>().unwrap()).abs() <= 0.5 * 10f64.powi(-dec) + 1e-12,
            "{}: ss {}",
            row[0],
            a.ss
        );
        let got_f = a.f.unwrap();
        assert_eq!(
            sig(got_f, printed_digits(fv)),
            fv.parse::<f64>().unwrap(),
            "{}: F {got_f}",
            row[0]
        );
        let got_p = a.p.unwrap();
        let dp = printed_decimals(pv);
        assert!(
            (got_p - pv.parse::<f64>().unwrap()).abs() <= 0.5 * 10f64.powi(-dp) + 1e-12,
            "{}: p {got_p}",
            row[0]
        );
    }
    // without the curvature term the residual would have 7 df and other F values
    let off = FitOptions {
        curvature: Curvature::Off,
        ..FitOptions::default()
    };
    let g = stats::fit(&x, &y, &model, &off).unwrap();
    assert_eq!(g.residual_df, 7);
    assert!(g.anova.iter().all(|r| r.source != "Curvature"));
}

#[test]
fn table6_box_behnken_full_quadratic() {
    // Reference: eq. 12 and Table 6 of the study; README "checked facts".
    // Tolerances: coefficients ±0.0005 (README gives 3 decimals); SS, MS and F to the
    // printed decimals (±half a unit); p to the printed decimals, "<0.0001" as p < 1e-4;
    // R² 0.9652 and adj. R² 0.9304 (±0.00005); lack-of-fit p 0.5255 (±0.00005);
    // C.V. 1.12 % (±0.005); adequate precision 20.5475 (±0.001).
    let (x, y, ranges) = bbd_data();
    let model = Model::parse("quadratic", &names(&BBD_FACTORS)).unwrap();
    let opts = FitOptions {
        ranges: Some(ranges),
        ..FitOptions::default()
    };
    let f = stats::fit(&x, &y, &model, &opts).unwrap();
    assert!(!f.curvature);
    let eq12 = [
        ("Intercept", 40.362),
        ("x1", 1.102),
        ("x4", -1.017),
        ("x8", 0.825),
        ("x11", -0.985),
        ("x1*x4", 0.237),
        ("x1*x8", -1.445),
        ("x1*x11", -0.352),
        ("x4*x8", 0.640),
        ("x4*x11", 1.587),
        ("x8*x11", 0.985),
        ("x1^2", 0.044),
        ("x4^2", 0.864),
        ("x8^2", 0.554),
        ("x11^2", -0.483),
    ];
    assert_eq!(f.coefficients.len(), eq12.len());
    for (c, (name, v)) in f.coefficients.iter().zip(eq12) {
        assert_eq!(c.term, name);
        assert!((c.coded - v).abs() <= 0.0005 + 1e-9, "{name}: {}", c.coded);
    }
    let t6 = table("table6_bbd_anova.csv");
    for row in &t6.rows {
        let src = match row[0].as_str() {
            "Lack of fit" => "Lack of Fit".to_string(),
            "Pure error" => "Pure Error".to_string(),
            s => s
                .replace("x1x4", "x1*x4")
                .replace("x1x8", "x1*x8")
                .replace("x1x11", "x1*x11")
                .replace("x4x8", "x4*x8")
                .replace("x4x11", "x4*x11")
                .replace("x8x11", "x8*x11"),
        };
        let a = f
            .anova
            .iter()
            .find(|r| r.source == src)
            .unwrap_or_else(|| panic!("no row {src}"));
        let close = |got: f64, printed: &str, what: &str| {
            let tol = 0.5 * 10f64.powi(-printed_decimals(printed)) + 1e-9;
            assert!(
                (got - printed.parse::<f64>().unwrap()).abs() <= tol,
                "{src} {what}: {got} vs {printed}"
            );
        };
        close(a.ss, &row[1], "ss");
        assert_eq!(a.df.to_string(), row[2], "{src} df");
        if !row[3].is_empty() {
            close(a.ms.unwrap(), &row[3], "ms");
        }
        if !row[4].is_empty() {
            close(a.f.unwrap(), &row[4], "F");
        }
        match row[5].as_str() {
            "" => {}
            "<0.0001" => assert!(a.p.unwrap() < 1e-4, "{src} p {}", a.p.unwrap()),
            p => close(a.p.unwrap(), p, "p"),
        }
    }
    let s = &f.fit;
    assert!(
        (s.r2.unwrap() - 0.9652).abs() <= 0.00005,
        "r2 {}",
        s.r2.unwrap()
    );
    assert!(
        (s.adj_r2.unwrap() - 0.9304).abs() <= 0.00005,
        "adj r2 {}",
        s.adj_r2.unwrap()
    );
    assert!(
        (s.cv_percent.unwrap() - 1.12).abs() <= 0.005,
        "cv {}",
        s.cv_percent.unwrap()
    );
    assert!(
        (s.adeq_precision.unwrap() - 20.5475).abs() <= 0.001,
        "adeq {}",
        s.adeq_precision.unwrap()
    );
    let lof = f.anova.iter().find(|r| r.source == "Lack of Fit").unwrap();
    assert!(
        (lof.p.unwrap() - 0.5255).abs() <= 0.00005,
        "lof p {}",
        lof.p.unwrap()
    );
    // natural-unit equation reproduces the coded one at every run (1e-9)
    let eq = f.natural_equation.as_ref().unwrap();
    let nat_model = {
        let terms: Vec<String> = eq.iter().skip(1).map(|t| t.term.clone()).collect();
        Model::parse(&terms.join(","), &names(&BBD_FACTORS)).unwrap()
    };
    let t = table("table5_bbd_runs.csv");
    let nat = rows(&t, &BBD_FACTORS);
    for (xn, xc) in nat.iter().zip(&x) {
        let v = eq[0].coefficient
            + eq.iter()
                .skip(1)
                .map(|t| {
                    let term = nat_model
                        .terms
                        .iter()
                        .find(|m| m.name(&nat_model.factors) == t.term)
                        .unwrap();
                    t.coefficient * term.eval(xn)
                })
                .sum::<f64>();
        assert!((v - stats::predict(&f, xc)).abs() < 1e-9);
    }
}

fn reduced_fit() -> (stats::Reduction, Vec<Vec<f64>>, Vec<Range>) {
    let (x, y, ranges) = bbd_data();
    let model = Model::parse("quadratic", &names(&BBD_FACTORS)).unwrap();
    let opts = FitOptions {
        ranges: Some(ranges.clone()),
        ..FitOptions::default()
    };
    (
        stats::backward(&x, &y, &model, &opts, 0.05).unwrap(),
        x,
        ranges,
    )
}

#[test]
fn eq13_backward_reduction() {
    // Reference: eq. 13 of the study (stats_common::EQ13).
    let (red, _, _) = reduced_fit();
    let mut removed: Vec<&str> = red.removed.iter().map(|r| r.term.as_str()).collect();
    removed.sort_unstable();
    assert_eq!(removed, ["x1*x11", "x1*x4", "x1^2"]);
    let eq13 = EQ13;
    let c = &red.fit.coefficients;
    assert_eq!(c.len(), eq13.len());
    for (c, (name, v, tol)) in c.iter().zip(eq13) {
        assert_eq!(c.term, name);
        assert!((c.coded - v).abs() <= tol + 1e-9, "{name}: {}", c.coded);
    }
}

#[test]
fn optimisation_to_the_measured_angle() {
    // Reference: the study's optimisation (target 41.27 deg, measured mean of 10).
    // Every reported solution must predict 41.27 ± 0.01 deg; the published optimum
    // (0.46, 0.205, 0.26, 0.338) must predict 41.27 ± 0.05 deg with eq. 13's model;
    // one target for 4 factors is a 3-dimensional solution set (README).
    let (red, x, ranges) = reduced_fit();
    let surface = Surface::of(&red.fit);
    let goal = ResponseGoal::new(
        "stacking_angle_deg",
        surface,
        Goal::Target(41.27),
        37.76,
        44.50,
    );
    let opts = OptimizeOptions {
        starts: x,
        random_starts: 20,
        seed: 7,
        ranges: Some(ranges.clone()),
        ..OptimizeOptions::default()
    };
    let o = stats::optimize(&[goal], 4, &opts).unwrap();
    assert!(o.solutions.len() >= 5, "{} solutions", o.solutions.len());
    for s in &o.solutions {
        assert!((s.predicted[0] - 41.27).abs() <= 0.01, "{:?}", s);
        assert!(s.coded.iter().all(|v| v.abs() <= 1.0 + 1e-12));
    }
    assert_eq!(o.solution_set_dimension, Some(3));
    assert!(o.notes.iter().any(|n| n.contains("3-dimensional")));
    let published = doe::to_coded(&[0.46, 0.205, 0.26, 0.338], &ranges);
    let y = stats::predict(&red.fit, &published);
    assert!((y - 41.27).abs() <= 0.05, "published optimum predicts {y}");
}
