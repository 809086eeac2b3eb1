//! The calibrator on cheap synthetic responses with seeded noise.

use super::acquisition::View;
use super::gp::Gp;
use super::*;
use crate::rng::SplitMix64;

/// An evaluator of `f` (coded point → one value per target) with Gaussian noise of sd
/// `noise`, counting runs.
fn noisy<'a>(
    f: &'a dyn Fn(&[f64]) -> Vec<f64>,
    noise: f64,
    seed: u64,
) -> impl FnMut(&[Proposal]) -> Result<Vec<Vec<f64>>, String> + 'a {
    let mut rng = SplitMix64::new(seed);
    move |batch: &[Proposal]| {
        Ok(batch
            .iter()
            .map(|p| {
                f(&p.coded)
                    .iter()
                    .map(|v| v + noise * normal(&mut rng))
                    .collect()
            })
            .collect())
    }
}

fn one_target(value: f64, u: f64) -> Problem {
    Problem {
        factors: vec!["a".into()],
        targets: vec![Target {
            label: "y".into(),
            value,
            u,
        }],
    }
}

#[test]
fn a_one_dimensional_line_is_verified_at_its_crossing() {
    // y = 10 + 5x crosses 12.5 at x = 0.5; noise sd 0.05, tolerance 1 %
    let f = |p: &[f64]| vec![10.0 + 5.0 * p[0]];
    let mut e = noisy(&f, 0.05, 3);
    let opts = Options {
        tolerance: Some(0.01),
        seed: 4,
        ..Options::default()
    };
    let c = calibrate(&one_target(12.5, 0.0), &mut e, &opts).unwrap();
    assert!(c.verified, "{}", c.reason);
    // the verified point within 0.025 coded of the crossing: 1 % of 12.5 is 0.125, i.e.
    // 0.025 in x
    assert!((c.point[0] - 0.5).abs() < 0.025, "{:?}", c.point);
    // a straight line needs no more than its start (4 points and a replicate), one search
    // batch and one verification
    assert!(c.runs_used <= 4 + 1 + 2 + 3, "{} runs", c.runs_used);
}

#[test]
fn the_acquisition_picks_the_obvious_point_of_a_toy() {
    // Five exact points of y = 1 + 2x on [−1, 1]; target 1.6: the pass probability peaks
    // at x = 0.3, and the verification point must be there.
    let x = vec![vec![-1.0], vec![-0.5], vec![0.0], vec![0.5], vec![1.0]];
    let y: Vec<f64> = x.iter().map(|p| 1.0 + 2.0 * p[0]).collect();
    let g = Gp::fit(&x, &y).unwrap();
    let targets = vec![Target {
        label: "y".into(),
        value: 1.6,
        u: 0.0,
    }];
    let gps = vec![g];
    let view = View {
        gps: &gps,
        targets: &targets,
        bands: &[0.01],
        mean_var: &[1e-6],
    };
    let (p, _) = acquisition::maximise(&|p| view.log_pass(p), 1, &x, 1);
    // tolerance 0.03 coded (0.06 in y): a constant-mean Matérn process through five
    // points of a line bends toward its mean between them (0.288 here)
    assert!((p[0] - 0.3).abs() < 0.03, "{p:?}");
}

#[test]
fn a_failed_verification_leads_to_more_runs_not_a_stop() {
    // The first verification's runs come out 3 units high (a bad streak of the simulator);
    // the calibrator must go on and verify later.
    let f = |p: &[f64]| vec![20.0 + 4.0 * p[0]];
    let mut rng = SplitMix64::new(9);
    let mut bad = true;
    let mut verify_rounds = 0;
    let mut e = |batch: &[Proposal]| -> Result<Vec<Vec<f64>>, String> {
        let is_verify = batch.iter().all(|p| p.purpose == Purpose::Verify);
        if is_verify {
            verify_rounds += 1;
        }
        let shift = if is_verify && bad { 3.0 } else { 0.0 };
        if is_verify {
            bad = false;
        }
        Ok(batch
            .iter()
            .map(|p| vec![f(&p.coded)[0] + shift + 0.05 * normal(&mut rng)])
            .collect())
    };
    let opts = Options {
        tolerance: Some(0.02),
        ..Options::default()
    };
    let c = calibrate(&one_target(21.0, 0.0), &mut e, &opts).unwrap();
    assert!(c.verifications.len() >= 2, "{:?}", c.verifications);
    assert!(!c.verifications[0].passed);
    assert!(c.verified, "{}", c.reason);
    assert_eq!(verify_rounds, c.verifications.len());
}

#[test]
fn an_unreachable_target_spends_the_budget_and_says_why() {
    // y ∈ [0, 2] everywhere; the target 50 cannot be met
    let f = |p: &[f64]| vec![1.0 + p[0]];
    let mut e = noisy(&f, 0.01, 1);
    let opts = Options {
        budget: 12,
        ..Options::default()
    };
    let c = calibrate(&one_target(50.0, 1.0), &mut e, &opts).unwrap();
    assert!(!c.verified);
    assert!(c.runs_used <= 12, "{}", c.runs_used);
    assert!(c.reason.contains("budget of 12 runs"), "{}", c.reason);
    // the best point lies at the end of the range closest to the target
    assert!(c.point[0] > 0.8, "{:?}", c.point);
}

/// The reference study's eq. 12 (coded; Table 5 region), the study's pure-error sd 0.45°.
fn eq12(x: &[f64]) -> f64 {
    let (a, b, c, d) = (x[0], x[1], x[2], x[3]);
    40.362 + 1.102 * a - 1.017 * b + 0.825 * c - 0.985 * d + 0.237 * a * b
        - 1.445 * a * c
        - 0.352 * a * d
        + 0.640 * b * c
        + 1.587 * b * d
        + 0.985 * c * d
        + 0.044 * a * a
        + 0.864 * b * b
        + 0.554 * c * c
        - 0.483 * d * d
}

#[test]
fn the_study_surface_is_verified_within_its_tolerance() {
    let f = |p: &[f64]| vec![eq12(p)];
    let problem = Problem {
        factors: vec!["x1".into(), "x4".into(), "x8".into(), "x11".into()],
        targets: vec![Target {
            label: "angle".into(),
            value: 41.27,
            u: 0.0,
        }],
    };
    let mut e = noisy(&f, 0.45, 11);
    let opts = Options {
        tolerance: Some(0.0113),
        seed: 5,
        ..Options::default()
    };
    let c = calibrate(&problem, &mut e, &opts).unwrap();
    assert!(c.verified, "{}", c.reason);
    let v = c.verifications.last().unwrap();
    assert!(v.targets[0].relative_error_percent <= 1.13);
    // the truth at the verified point within 2 % of the target (tolerance 1.13 % on a
    // mean of 3 runs of sd 0.45°: the true value lies within 1.13 % + 3 sd/√3 ≈ 3.2 %)
    assert!(
        (eq12(&c.point) - 41.27).abs() / 41.27 < 0.032,
        "{}",
        eq12(&c.point)
    );
    assert!(c.runs_used <= 40);
    assert_eq!(c.solution_set.ranges.len(), 4);
    assert!(c.solution_set.fraction > 0.0);
}

#[test]
fn the_same_data_give_the_same_calibration() {
    let f = |p: &[f64]| vec![eq12(p)];
    let problem = Problem {
        factors: vec!["x1".into(), "x4".into(), "x8".into(), "x11".into()],
        targets: vec![Target {
            label: "angle".into(),
            value: 41.0,
            u: 0.3,
        }],
    };
    let run = || {
        let mut e = noisy(&f, 0.45, 2);
        calibrate(&problem, &mut e, &Options::default()).unwrap()
    };
    assert_eq!(run(), run());
}

#[test]
fn an_out_of_reach_target_stops_early_and_names_the_bound() {
    // y = 10 + 5x reaches at most 15 at x = 1; a target of 18 (noise sd 0.1, tolerance
    // 1 %) is 3 units past the edge: the calibration must stop well before its budget of
    // 40, unverified, and say that `a` sits at its upper bound.
    let f = |p: &[f64]| vec![10.0 + 5.0 * p[0]];
    let mut e = noisy(&f, 0.1, 5);
    let opts = Options {
        tolerance: Some(0.01),
        seed: 6,
        give_up: Some(1e-3),
        ..Options::default()
    };
    let c = calibrate(&one_target(18.0, 0.0), &mut e, &opts).unwrap();
    assert!(!c.verified && c.gave_up, "{}", c.reason);
    assert!(c.runs_used <= 20, "{} runs: {}", c.runs_used, c.reason);
    assert!(c.reason.contains("a at its upper bound"), "{}", c.reason);
    // the best compromise is the edge (within 0.05 coded)
    assert!(c.point[0] > 0.95, "{:?}", c.point);
}

#[test]
fn a_reachable_target_is_not_given_up() {
    // the same line and noise with a target of 14 inside its range: verified, and the
    // give-up rule never fires on the way
    let f = |p: &[f64]| vec![10.0 + 5.0 * p[0]];
    for seed in 1..=8 {
        let mut e = noisy(&f, 0.1, seed);
        let opts = Options {
            tolerance: Some(0.01),
            seed,
            give_up: Some(1e-3),
            ..Options::default()
        };
        let c = calibrate(&one_target(14.0, 0.0), &mut e, &opts).unwrap();
        assert!(c.verified && !c.gave_up, "seed {seed}: {}", c.reason);
    }
}
