//! The influence measures behind the diagnostic plots (externally studentized residuals,
//! leverage, Cook's distance, DFFITS) against statsmodels' `OLSInfluence` on the study's
//! Box–Behnken runs (Table 5): tests/data/table5_influence_statsmodels.csv, written by
//! tools/statsmodels-influence.py (statsmodels 0.15.0) for the full quadratic model and
//! the reduced model of eq. 13.

mod stats_common;
use stats_common::{bbd_ranges, names, rows, table, EQ13};

use calib::csv;
use calib::doe;
use calib::stats::{self, FitOptions, Model};

const BBD_FACTORS: [&str; 4] = ["x1", "x4", "x8", "x11"];

/// Tolerance: 1e-9 absolute (the measures are O(1); both sides are double-precision
/// least squares, which agree to about 1e-13 here).
const TOL: f64 = 1e-9;

#[test]
fn influence_matches_statsmodels_on_table5() {
    let t = table("table5_bbd_runs.csv");
    let ranges = bbd_ranges();
    let x: Vec<Vec<f64>> = rows(&t, &BBD_FACTORS)
        .iter()
        .map(|r| doe::to_coded(r, &ranges))
        .collect();
    let y = csv::column(&t, "stacking_angle_deg").expect("y");
    let reference = table("table5_influence_statsmodels.csv");
    let reduced_terms: Vec<&str> = EQ13.iter().skip(1).map(|e| e.0).collect();
    for (name, spec) in [
        ("full", "quadratic".to_string()),
        ("reduced", reduced_terms.join(",")),
    ] {
        let model = Model::parse(&spec, &names(&BBD_FACTORS)).expect("model");
        let fit = stats::fit(&x, &y, &model, &FitOptions::default()).expect("fit");
        let mut seen = 0;
        for row in reference.rows.iter().filter(|r| r[0] == name) {
            let run: usize = row[1].parse().expect("run");
            let v = |k: usize| row[k].parse::<f64>().expect("number");
            let d = &fit.runs[run - 1];
            assert_eq!(d.run, run);
            let pairs = [
                ("leverage", Some(d.leverage), v(2)),
                ("internally studentized", d.student_int, v(3)),
                ("externally studentized", d.student_ext, v(4)),
                ("Cook's distance", d.cooks, v(5)),
                ("DFFITS", d.dffits, v(6)),
            ];
            for (what, got, want) in pairs {
                let got = got.unwrap_or_else(|| panic!("{name} run {run}: no {what}"));
                assert!(
                    (got - want).abs() <= TOL,
                    "{name} model, run {run}, {what}: {got} vs statsmodels {want}"
                );
            }
            seen += 1;
        }
        assert_eq!(seen, 29, "{name}: one reference row per run");
    }
}
