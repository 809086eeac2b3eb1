//! The suite of hidden-effect cases (examples/hidden_*/): each has truth.calib (the
//! generator of data/measurements.csv, one effect switched on) and user.calib (the study a
//! user writes, without it). Cheap by design: about 67 grains on a pedestal, a run is a
//! fraction of a second.
//!
//! By default (fast): the noise model holds at the truth — the generator with the
//! measurements attached passes `calib compare` (χ² p ≥ 0.01) — and `compare` flags the
//! user's model in the cases with a hidden effect. With `--ignored`: the whole `calib
//! diagnose` of each case through the binary, its verdict checked (below), and the
//! generator (`generate`).

use calib::check::check;
use calib::cli::check::DiskFiles;
use calib::plan::run_seed;
use calib::rng::SplitMix64;
use calib::run::execute::{through_store, Job, LocalPool};
use calib::run::store::MemoryStore;
use std::path::{Path, PathBuf};
use std::process::Command;

const CASES: [&str; 3] = ["hidden_rolling", "hidden_cohesion", "hidden_complete"];

fn root(case: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(case)
}

/// Lab repeats per condition, instrument noise (m) and its seed: see each truth.calib.
const REPEATS: usize = 8;
const NOISE_SD: f64 = 0.2e-3;
const NOISE_SEED: u64 = 2026;

/// Every combination of the values of `names`' conditions.
fn combinations(values: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new()];
    for vs in values {
        out = out
            .iter()
            .flat_map(|p| {
                vs.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(*v);
                    q
                })
            })
            .collect();
    }
    out
}

/// Writes examples/<case>/data/measurements.csv from truth.calib, at every combination of
/// its condition values.
fn generate_case(case: &str) {
    let text = std::fs::read_to_string(root(case).join("truth.calib")).unwrap();
    let (spec, d) = check(&text, &DiskFiles { root: root(case) });
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let test = &spec.tests["heap"];
    let names: Vec<String> = test.conditions.keys().cloned().collect();
    let combos = combinations(
        &names
            .iter()
            .map(|n| test.conditions[n].values.clone())
            .collect::<Vec<_>>(),
    );
    let mut jobs = Vec::new();
    for c in &combos {
        let at: Vec<(String, f64)> = names.iter().cloned().zip(c.iter().copied()).collect();
        for r in 0..REPEATS {
            let req = calib::run::request(
                &spec,
                "heap",
                &[],
                &at,
                run_seed(spec.study.seed, r),
                "full",
            )
            .unwrap();
            jobs.push(Job::new(&spec, req, "truth", r));
        }
    }
    let store = MemoryStore::default();
    let done = through_store(
        &spec,
        &store,
        &Default::default(),
        &LocalPool { workers: 2 },
        "truth",
        &jobs,
        &|_| {},
    )
    .unwrap();
    let mut rng = SplitMix64::new(NOISE_SEED);
    let mut gauss = move || calib::calibrate::normal(&mut rng);
    let unit = |n: &str| calib::plan::analysis_unit(test.conditions[n].dim);
    let mut csv: String = names
        .iter()
        .map(|n| match unit(n).0 {
            "" => n.clone(),
            u => format!("{n} [{u}]"),
        })
        .collect::<Vec<_>>()
        .join(",");
    csv.push_str(",value [mm],sd [mm],n\n");
    for (k, c) in combos.iter().enumerate() {
        let v: Vec<f64> = (0..REPEATS)
            .map(|r| {
                done[k * REPEATS + r]
                    .record
                    .response("height")
                    .expect("truth run")
                    + NOISE_SD * gauss()
            })
            .collect();
        let mean = v.iter().sum::<f64>() / REPEATS as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (REPEATS - 1) as f64).sqrt();
        for (n, x) in names.iter().zip(c) {
            csv.push_str(&format!("{},", ((x / unit(n).1) * 1e9).round() / 1e9));
        }
        csv.push_str(&format!("{:.3},{:.3},{REPEATS}\n", mean * 1e3, sd * 1e3));
    }
    std::fs::create_dir_all(root(case).join("data")).unwrap();
    std::fs::write(root(case).join("data/measurements.csv"), csv).unwrap();
}

#[test]
#[ignore]
fn generate() {
    for case in CASES {
        generate_case(case);
    }
}

fn calib(dir: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_calib"))
        .current_dir(dir)
        .args(args)
        .args(["--format", "json", "--jobs", "2", "-q"])
        .output()
        .expect("run calib");
    assert!(
        out.status.success(),
        "calib {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("calib {args:?}: {e}"))
}

/// A scratch copy of a case: its specs and data, and truth.calib with the measurements
/// attached as truth_measured.calib.
fn scratch(case: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("calib-{case}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("data")).unwrap();
    for f in ["user.calib", "truth.calib", "data/measurements.csv"] {
        std::fs::copy(root(case).join(f), dir.join(f)).unwrap();
    }
    let truth = std::fs::read_to_string(dir.join("truth.calib")).unwrap();
    std::fs::write(
        dir.join("truth_measured.calib"),
        truth + "\nmeasure heap.height from \"data/measurements.csv\"\n",
    )
    .unwrap();
    dir
}

/// The generator at its own values passes compare (p ≥ 0.01: a 1 % false alarm per case
/// under the model), and in the cases with a hidden effect the user's model at its
/// mid-range fails it (p < 0.01).
#[test]
fn compare_passes_the_truth_and_flags_the_user_model() {
    for case in CASES {
        let dir = scratch(case);
        let t = calib(&dir, &["compare", "truth_measured.calib"]);
        eprintln!(
            "{case}: truth χ²/ν = {}, p = {}, {} runs",
            t["chi2_nu"], t["p_value"], t["runs"]
        );
        assert!(t["p_value"].as_f64().unwrap() >= 0.01, "{case}: {t}");
        if case != "hidden_complete" {
            let u = calib(&dir, &["compare", "user.calib"]);
            eprintln!("{case}: user χ²/ν = {}, p = {}", u["chi2_nu"], u["p_value"]);
            assert!(u["p_value"].as_f64().unwrap() < 0.01, "{case}: {u}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The whole diagnosis of a case: the verdict, the top candidate (or the
/// indistinguishable set holding the hidden effect), and for a hidden effect the spec
/// with the candidate applied (`--apply 1`) re-calibrated to χ²/ν < 2.
fn diagnose_case(case: &str, extra: &[&str], hidden: Option<&str>) {
    let dir = scratch(case);
    let mut args = vec!["diagnose", "user.calib"];
    args.extend_from_slice(extra);
    let d = calib(&dir, &args);
    let form = &d["model_form"];
    eprintln!(
        "{case}: verdict: {}\n  re-calibrated χ²/ν = {} (p = {}); top {}; indistinguishable {}; recommendation {}; {} runs, {} s",
        d["verdict"],
        form["chi2_nu"],
        form["p_value"],
        d["candidates"][0]["effect"],
        d["indistinguishable"],
        d["recommendation"]["sentence"],
        d["runs"],
        d["wall_seconds"]
    );
    match hidden {
        None => assert_eq!(form["model_form_error"], false, "{case}: {form}"),
        Some(effect) => {
            assert_eq!(form["model_form_error"], true, "{case}: {form}");
            let top = d["candidates"][0]["effect"].as_str().unwrap();
            let set: Vec<&str> = d["indistinguishable"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(|v| v.as_str())
                .collect();
            assert!(
                top == effect || set.contains(&effect),
                "{case}: top {top}, indistinguishable {set:?}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[ignore]
fn diagnose_hidden_rolling() {
    diagnose_case("hidden_rolling", &[], Some("rolling_resistance"));
}

#[test]
#[ignore]
fn diagnose_hidden_cohesion() {
    diagnose_case("hidden_cohesion", &[], Some("jkr_cohesion"));
}

#[test]
#[ignore]
fn diagnose_complete_model_from_a_poor_start() {
    diagnose_case(
        "hidden_complete",
        &["--set", "mu=0.3", "--set", "mu_r=0.02"],
        None,
    );
}
