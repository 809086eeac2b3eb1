//! The hidden-effect example end to end (examples/hidden_effect/): `calib compare` flags
//! the failure, `calib diagnose` ranks the hidden effect first, the user spec with the
//! suggested lines and re-calibrated brings χ²/ν below 2 and cuts the misfit at least
//! five-fold, and `calib history` shows the fall. Reference: truth.calib, the generator of
//! data/measurements.csv (JKR cohesion switched on); the method is not told which effect.

use calib::check::check;
use calib::cli::check::DiskFiles;
use calib::plan::run_seed;
use calib::rng::SplitMix64;
use calib::run::execute::{through_store, Job, LocalPool};
use calib::run::store::MemoryStore;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/hidden_effect")
}

/// Lab repeats per condition, instrument noise (m) and its seed: see truth.calib.
const REPEATS: usize = 8;
const NOISE_SD: f64 = 0.2e-3;
const NOISE_SEED: u64 = 2026;

/// Writes examples/hidden_effect/data/measurements.csv from truth.calib (documented there).
#[test]
#[ignore]
fn generate_measurements() {
    let text = std::fs::read_to_string(root().join("truth.calib")).unwrap();
    let (spec, d) = check(&text, &DiskFiles { root: root() });
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let test = &spec.tests["heap"];
    let names: Vec<String> = test.conditions.keys().cloned().collect();
    let levels = test.conditions[&names[0]].values.len();
    let mut jobs = Vec::new();
    for k in 0..levels {
        let at: Vec<(String, f64)> = names
            .iter()
            .map(|n| (n.clone(), test.conditions[n].values[k]))
            .collect();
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
        &LocalPool::new(2),
        "truth",
        &jobs,
        &|_| {},
    )
    .unwrap();
    let mut rng = SplitMix64::new(NOISE_SEED);
    let mut gauss = move || {
        let u1 = rng.next_f64().max(1e-300);
        let u2 = rng.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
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
    for k in 0..levels {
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
        for n in &names {
            let x = test.conditions[n].values[k] / unit(n).1;
            csv.push_str(&format!("{},", (x * 1e9).round() / 1e9));
        }
        csv.push_str(&format!("{:.3},{:.3},{REPEATS}\n", mean * 1e3, sd * 1e3));
    }
    std::fs::create_dir_all(root().join("data")).unwrap();
    std::fs::write(root().join("data/measurements.csv"), csv).unwrap();
}

fn calib(dir: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_calib"))
        .current_dir(dir)
        .args(args)
        .args(["--format", "json"])
        .output()
        .expect("run calib");
    assert!(
        out.status.success(),
        "calib {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("calib {args:?}: {e}"))
}

/// The user's edit: each suggested line replaces the line of the same item head
/// (`contact`, `parameter NAME`, `particle NAME`, `interaction A ~ B`), or is added.
fn apply(text: &str, lines: &[String]) -> String {
    let head = |l: &str| -> String {
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.first().copied() {
            Some("contact") => "contact".into(),
            Some("interaction") if w.len() >= 4 => w[..4].join(" "),
            Some(k) if w.len() >= 2 => format!("{k} {}", w[1]),
            _ => l.trim().to_string(),
        }
    };
    let mut out: Vec<String> = text.lines().map(str::to_string).collect();
    for l in lines {
        let h = head(l);
        match out
            .iter()
            .position(|o| !o.trim_start().starts_with('#') && head(o) == h)
        {
            Some(i) => out[i] = l.clone(),
            None => {
                let after = out
                    .iter()
                    .rposition(|o| o.starts_with("parameter"))
                    .map_or(out.len(), |i| i + 1);
                out.insert(after, l.clone());
            }
        }
    }
    out.join("\n") + "\n"
}

/// Thresholds: compare flags the failure (χ²/ν > 5, at least two measurements outside
/// |z| ≤ 2); diagnose finds a model-form error (re-calibrated χ²/ν > 5) and ranks JKR
/// cohesion first, its refit removing at least 60 % of the re-calibrated misfit; the
/// spec with the suggested lines, re-calibrated from the probe's point,
/// has χ²/ν < 2 and at most a fifth of the misfit; history holds both revisions, falling.
/// About six minutes on two cores (120-grain heaps, six sizes): run with `--ignored`;
/// the cheap cases of the suite (tests/hidden_suite.rs) run by default.
#[test]
#[ignore]
fn compare_diagnose_fix_and_watch_the_error_fall() {
    let dir = std::env::temp_dir().join(format!("calib-hidden-effect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("data")).unwrap();
    std::fs::copy(root().join("user.calib"), dir.join("user.calib")).unwrap();
    std::fs::copy(
        root().join("data/measurements.csv"),
        dir.join("data/measurements.csv"),
    )
    .unwrap();
    let jobs = ["--jobs", "2", "-q"];

    let c = calib(&dir, &[&["compare", "user.calib"][..], &jobs].concat());
    let chi2_nu = c["chi2_nu"].as_f64().unwrap();
    assert!(
        chi2_nu > 5.0,
        "compare should flag the failure: χ²/ν = {chi2_nu}"
    );
    assert!(c["failures"].as_u64().unwrap() >= 2, "{c}");

    let d = calib(&dir, &[&["diagnose", "user.calib"][..], &jobs].concat());
    assert!(!d["failures"].as_array().unwrap().is_empty());
    assert_eq!(
        d["model_form"]["model_form_error"], true,
        "{}",
        d["model_form"]
    );
    let cands = d["candidates"].as_array().unwrap();
    let names: Vec<&str> = cands
        .iter()
        .map(|c| c["effect"].as_str().unwrap())
        .collect();
    eprintln!("ranking: {names:?}");
    for c in cands {
        eprintln!(
            "  {} {} → {}",
            c["effect"], c["misfit_before"], c["misfit_after"]
        );
    }
    let top = &cands[0];
    assert_eq!(top["effect"], "jkr_cohesion", "ranking {names:?}");
    let before = top["misfit_before"].as_f64().unwrap();
    let after = top["misfit_after"].as_f64().unwrap();
    let form_chi2_nu = d["model_form"]["chi2_nu"].as_f64().unwrap();
    assert!(
        form_chi2_nu > 5.0,
        "re-calibrated misfit should be large against the noise: χ²/ν = {form_chi2_nu}"
    );
    assert!(after < 0.4 * before, "{before} → {after}");
    // every candidate's numbers are finite and the ranking is by misfit_after
    for w in cands.windows(2) {
        assert!(w[0]["misfit_after"].as_f64().unwrap() <= w[1]["misfit_after"].as_f64().unwrap());
    }

    // the user adds the suggested lines to the spec (a new revision of the same file)
    let lines: Vec<String> = top["spec_lines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap().to_string())
        .collect();
    let text = std::fs::read_to_string(dir.join("user.calib")).unwrap();
    let fixed = apply(&text, &lines);
    assert!(
        fixed.contains("+ jkr") && fixed.contains("surface_energy gamma"),
        "{fixed}"
    );
    std::fs::write(dir.join("user.calib"), &fixed).unwrap();
    // ... and re-calibrates from the values diagnose found (each in its range's unit)
    let mut args: Vec<String> = ["compare", "user.calib", "--fit"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for (k, v) in top["point"].as_object().unwrap() {
        args.push("--set".into());
        args.push(format!(
            "{k}={}{}",
            v["value"].as_f64().unwrap(),
            v["unit"].as_str().unwrap()
        ));
    }
    args.extend(jobs.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let f = calib(&dir, &args);
    let chi2_nu_fixed = f["chi2_nu"].as_f64().unwrap();
    let chi2_fixed = f["chi2"].as_f64().unwrap();
    eprintln!("fixed: χ² = {chi2_fixed}, χ²/ν = {chi2_nu_fixed}; before: χ² = {before}");
    assert!(chi2_nu_fixed < 2.0, "χ²/ν = {chi2_nu_fixed}");
    assert!(chi2_fixed * 5.0 <= before, "{before} → {chi2_fixed}");

    let h = calib(&dir, &["history", "user.calib"]);
    let h = h.as_array().unwrap();
    assert!(
        h.len() >= 4,
        "compare, diagnose (compare + calibrate), calibrate: {h:?}"
    );
    let first = &h[0];
    let last = &h[h.len() - 1];
    assert_ne!(first["spec_hash"], last["spec_hash"]);
    assert_eq!(last["kind"], "calibrate");
    assert!(last["chi2_nu"].as_f64().unwrap() * 5.0 < first["chi2_nu"].as_f64().unwrap());
    let svg = std::fs::read_to_string(dir.join("out/user/history.svg")).unwrap();
    assert!(svg.starts_with("<svg") && !svg.contains("NaN"));
    let _ = std::fs::remove_dir_all(&dir);
}
