//! Helpers shared by the stats_* integration tests: reading the reference CSVs
//! copied into `tests/data/` (from `shared/data/sugarcane/`).
#![allow(dead_code)]

use calib::csv;
use calib::doe::Range;

/// A CSV from `tests/data/`.
pub fn table(name: &str) -> csv::Table {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    csv::parse(&text).unwrap()
}

/// The given columns as rows.
pub fn rows(t: &csv::Table, names: &[&str]) -> Vec<Vec<f64>> {
    let cols: Vec<Vec<f64>> = names.iter().map(|n| csv::column(t, n).unwrap()).collect();
    (0..t.rows.len())
        .map(|i| cols.iter().map(|c| c[i]).collect())
        .collect()
}

/// Owned names.
pub fn names(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// Coding of the study's Box–Behnken (README): centre 0.46, 0.30, 0.38, 0.32;
/// half-range 0.08, 0.10, 0.14, 0.06.
pub fn bbd_ranges() -> Vec<Range> {
    vec![
        Range::new(0.38, 0.54),
        Range::new(0.20, 0.40),
        Range::new(0.24, 0.52),
        Range::new(0.26, 0.38),
    ]
}

/// Example 11.2, Table 11.6: rotatable CCD (α = 1.414), 5 centre points;
/// time 80–90 min, temperature 170–180 °F; responses yield, viscosity, molecular weight.
pub fn example_11_2() -> (Vec<Vec<f64>>, [Vec<f64>; 3]) {
    let a = 1.414;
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
        vec![a, 0.0],
        vec![-a, 0.0],
        vec![0.0, a],
        vec![0.0, -a],
    ];
    let yield_ = vec![
        76.5, 77.0, 78.0, 79.5, 79.9, 80.3, 80.0, 79.7, 79.8, 78.4, 75.6, 78.5, 77.0,
    ];
    let visc = vec![
        62.0, 60.0, 66.0, 59.0, 72.0, 69.0, 68.0, 70.0, 71.0, 68.0, 71.0, 58.0, 57.0,
    ];
    let mw = vec![
        2940.0, 3470.0, 3680.0, 3890.0, 3480.0, 3200.0, 3410.0, 3290.0, 3500.0, 3360.0, 3020.0,
        3630.0, 3150.0,
    ];
    (x, [yield_, visc, mw])
}

/// The study's eq. 13 (the reduced Box–Behnken model, coded; ../shared/data/sugarcane
/// README, "Checked facts"): term, coefficient, tolerance. Printed to 2 decimals, so
/// ±0.005; the study prints 1.1 for x1 and −0.5 for x11², to 1 decimal: ±0.05.
pub const EQ13: [(&str, f64, f64); 12] = [
    ("Intercept", 40.39, 0.005),
    ("x1", 1.1, 0.05),
    ("x4", -1.02, 0.005),
    ("x8", 0.83, 0.005),
    ("x11", -0.99, 0.005),
    ("x1*x8", -1.45, 0.005),
    ("x4*x8", 0.64, 0.005),
    ("x4*x11", 1.59, 0.005),
    ("x8*x11", 0.99, 0.005),
    ("x4^2", 0.86, 0.005),
    ("x8^2", 0.55, 0.005),
    ("x11^2", -0.5, 0.05),
];
