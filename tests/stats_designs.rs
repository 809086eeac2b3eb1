//! Generated designs against the reference study's tables and design properties.

mod stats_common;
use stats_common::{bbd_ranges, rows, table};

use calib::csv;
use calib::doe::{self, Direction, Range, PB_SIZES};

#[test]
fn plackett_burman_20_equals_table2() {
    // Reference: Table 2 of the study (20 runs + 1 centre, 13 factors), same order (exact).
    let names: Vec<String> = (1..=13).map(|i| format!("x{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let t2 = rows(&table("table2_pb_runs.csv"), &refs);
    let d = doe::plackett_burman(13, Some(20), 1).unwrap();
    assert_eq!(d.runs, t2);
    assert_eq!(doe::pb_generator(20).unwrap().len(), 19);
}

#[test]
fn every_plackett_burman_design_is_orthogonal() {
    // Reference: Plackett & Burman (1946): all N − 1 columns balanced and pairwise
    // orthogonal (exact integer sums), for every N offered.
    for n in PB_SIZES {
        let d = doe::plackett_burman(n - 1, Some(n), 0).unwrap();
        assert_eq!(d.len(), n);
        for i in 0..n - 1 {
            assert_eq!(
                d.runs.iter().map(|r| r[i]).sum::<f64>(),
                0.0,
                "N = {n}, column {i}"
            );
            for j in i + 1..n - 1 {
                let s: f64 = d.runs.iter().map(|r| r[i] * r[j]).sum();
                assert_eq!(s, 0.0, "N = {n}, columns {i}, {j}");
            }
        }
    }
    assert!(doe::plackett_burman(12, Some(12), 0).is_err());
    assert_eq!(doe::plackett_burman(13, None, 0).unwrap().len(), 16);
}

#[test]
fn box_behnken_4_equals_table5_as_a_set() {
    // Reference: Table 5 of the study (29 runs, 5 centres), coded with centre
    // 0.46, 0.30, 0.38, 0.32 and half-range 0.08, 0.10, 0.14, 0.06 (README);
    // compared as multisets after rounding the coded values to 1e-9.
    let ranges = bbd_ranges();
    let key = |r: &[f64]| -> Vec<i64> { r.iter().map(|v| (v * 1e9).round() as i64).collect() };
    let mut t5: Vec<Vec<i64>> = rows(&table("table5_bbd_runs.csv"), &["x1", "x4", "x8", "x11"])
        .iter()
        .map(|r| key(&doe::to_coded(r, &ranges)))
        .collect();
    let mut gen: Vec<Vec<i64>> = doe::box_behnken(4, 5)
        .unwrap()
        .runs
        .iter()
        .map(|r| key(r))
        .collect();
    t5.sort();
    gen.sort();
    assert_eq!(gen, t5);
}

#[test]
fn box_behnken_run_counts() {
    // Reference: Box & Behnken (1960): 12, 24, 40, 48, 56 edge runs for 3–7 factors (exact).
    for (k, n) in [(3, 12), (4, 24), (5, 40), (6, 48), (7, 56)] {
        assert_eq!(doe::box_behnken(k, 0).unwrap().len(), n, "k = {k}");
    }
}

#[test]
fn equal_step_path_equals_table4() {
    // Reference: Table 4 of the study: x1, x4, x8, x11 (Table 1 ranges) in 6 equal
    // steps from low to high, the other nine factors at mid-range. Tolerance 1e-9.
    let t1 = table("table1_pb_ranges.csv");
    let lows = csv::column(&t1, "low").unwrap();
    let highs = csv::column(&t1, "high").unwrap();
    let ranges: Vec<Range> = lows
        .iter()
        .zip(&highs)
        .map(|(&low, &high)| Range { low, high })
        .collect();
    let stepped = [0, 3, 7, 10]; // x1, x4, x8, x11
    let path = doe::equal_step_path(&ranges, &stepped, 6, None).unwrap();
    let t4 = rows(
        &table("table4_steepest_climb.csv"),
        &["x1", "x4", "x8", "x11"],
    );
    assert_eq!(path.len(), t4.len());
    for (p, want) in path.iter().zip(&t4) {
        let nat = p.natural.as_ref().unwrap();
        for (m, &f) in stepped.iter().enumerate() {
            assert!(
                (nat[f] - want[m]).abs() < 1e-9,
                "step {}: x{} = {}",
                p.step,
                f + 1,
                nat[f]
            );
        }
        for f in (0..13).filter(|f| !stepped.contains(f)) {
            assert!((nat[f] - ranges[f].center()).abs() < 1e-12);
        }
    }
    // walking toward a lower target reverses the factors with positive effects
    let o = doe::orient_toward(&[1.0, -1.0], 45.0, 41.27);
    assert_eq!(o, [-1.0, 1.0]);
    let back = doe::equal_step_path(&ranges, &[0, 3], 6, Some(&o)).unwrap();
    assert!((back[0].natural.as_ref().unwrap()[0] - 0.7).abs() < 1e-12);
    assert!((back[0].natural.as_ref().unwrap()[3] - 0.1).abs() < 1e-12);
}

#[test]
fn gradient_path_montgomery_example_11_1() {
    // Reference: Montgomery, Design and Analysis of Experiments, 8th ed. (2013),
    // Example 11.1: ŷ = 40.44 + 0.775 x1 + 0.325 x2 (coded; time 30–40 min,
    // temperature 150–160 °F). Path of steepest ascent: Δx1 = 1 coded unit (5 min),
    // Δx2 = 0.325/0.775 = 0.42 coded (≈ 2 °F per step). Tolerance 0.005 coded.
    let ranges = [Range::new(30.0, 40.0), Range::new(150.0, 160.0)];
    let p = doe::gradient_path(
        40.44,
        &[0.775, 0.325],
        1.0,
        5,
        Direction::Ascent,
        Some(&ranges),
    )
    .unwrap();
    assert_eq!(p.len(), 6);
    assert!((p[1].coded[0] - 1.0).abs() < 1e-12 && (p[1].coded[1] - 0.42).abs() < 0.005);
    let nat = p[1].natural.as_ref().unwrap();
    assert!((nat[0] - 40.0).abs() < 1e-9 && (nat[1] - 157.1).abs() < 0.05);
    // toward a target below the centre value the path descends and stops once past it
    let q = doe::gradient_path(
        40.44,
        &[0.775, 0.325],
        1.0,
        50,
        Direction::Toward { target: 38.0 },
        None,
    )
    .unwrap();
    assert!(q[1].coded[0] < 0.0);
    let last = q.last().unwrap().predicted.unwrap();
    assert!(last <= 38.0 && q[q.len() - 2].predicted.unwrap() > 38.0);
}

#[test]
fn ccd_and_factorial_sizes_and_coding() {
    // Reference: N = 2^(k−p) + 2k + n0 (exact); rotatable α = 2^(k/4) for a full cube.
    let d = doe::central_composite(2, doe::CcdAlpha::Rotatable, 5, 0).unwrap();
    assert_eq!(d.len(), 13);
    let amax = d.runs.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!((amax - 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(doe::fractional_factorial(7, 3, 4).unwrap().len(), 20);
    let r = [Range::new(80.0, 90.0), Range::new(170.0, 180.0)];
    let nat = doe::design_to_natural(&d, &r).unwrap();
    assert!((nat[4][0] - (85.0 - 5.0 * 2f64.sqrt())).abs() < 1e-9); // first axial run (after 4 cube runs)
}
