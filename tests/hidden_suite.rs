//! The suite of hidden-effect cases (examples/hidden_*/): each has truth.calib (the
//! generator of data/measurements.csv, one effect switched on) and user.calib (the study a
//! user writes, without it). Cheap by design: about 67 grains on a pedestal, a run is a
//! fraction of a second.
//!
//! By default (fast): the noise model holds at the truth — the generator with the
//! measurements attached passes `calib compare` (χ² p ≥ 0.01) — and `compare` flags the
//! user's model in the cases with a hidden effect. With `--ignored`: `suite`, the whole
//! `calib diagnose` of each case through the binary, its verdict checked (below) and the
//! fix applied (`--apply 1`), writing the table docs/hidden_suite.md; and the generator
//! (`generate`, for the cases without data; `CALIB_REGENERATE=1` for all).

use calib::check::check;
use calib::cli::check::DiskFiles;
use calib::plan::run_seed;
use calib::rng::SplitMix64;
use calib::run::execute::{through_store, Job, LocalPool};
use calib::run::store::MemoryStore;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Each case and what a diagnosis must find.
const CASES: [(&str, Expect); 7] = [
    ("hidden_rolling", Expect::Effect("rolling_resistance")),
    ("hidden_cohesion", Expect::Effect("jkr_cohesion")),
    ("hidden_wall", Expect::Invisible("wall_friction")),
    ("hidden_elongation", Expect::Invisible("elongation")),
    ("hidden_psd", Expect::Effect("polydispersity")),
    ("hidden_complete", Expect::Complete),
    ("hidden_outside", Expect::Outside),
];

#[derive(Clone, Copy, Debug)]
enum Expect {
    /// A model-form error, this effect first or among the indistinguishable ones.
    Effect(&'static str),
    /// No model-form error (the user's model is the generator's).
    Complete,
    /// The effect is in the generator but these measurements do not show it: the
    /// user's model at its mid-range start already passes `compare` (checked by the
    /// default test), so no model-form error may be claimed and no effect named.
    Invisible(&'static str),
    /// A model-form error that no catalogue effect removes.
    Outside,
}

impl Expect {
    fn hidden(&self) -> &'static str {
        match self {
            Expect::Effect(e) => e,
            Expect::Complete => "none (complete model)",
            Expect::Invisible(e) => e,
            Expect::Outside => "outside the catalogue",
        }
    }
}

/// Extra arguments of a case's diagnosis (the complete model starts from a poor guess).
fn extra_args(case: &str) -> &'static [&'static str] {
    match case {
        "hidden_complete" => &["--set", "mu=0.3", "--set", "mu_r=0.02"],
        _ => &[],
    }
}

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
    let all = std::env::var_os("CALIB_REGENERATE").is_some();
    for (case, _) in CASES {
        if all || !root(case).join("data/measurements.csv").exists() {
            generate_case(case);
        }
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
/// under the model), and in the cases with a visible hidden effect the user's model at
/// its mid-range fails it (p < 0.01); in the invisible ones it passes (p ≥ 0.01).
#[test]
fn compare_passes_the_truth_and_flags_the_user_model() {
    for (case, expect) in CASES {
        let dir = scratch(case);
        let t = calib(&dir, &["compare", "truth_measured.calib"]);
        eprintln!(
            "{case}: truth χ²/ν = {}, p = {}, {} runs",
            t["chi2_nu"], t["p_value"], t["runs"]
        );
        assert!(t["p_value"].as_f64().unwrap() >= 0.01, "{case}: {t}");
        match expect {
            Expect::Complete => {}
            Expect::Invisible(_) => {
                let u = calib(&dir, &["compare", "user.calib"]);
                eprintln!("{case}: user χ²/ν = {}, p = {}", u["chi2_nu"], u["p_value"]);
                assert!(u["p_value"].as_f64().unwrap() >= 0.01, "{case}: {u}");
            }
            _ => {
                let u = calib(&dir, &["compare", "user.calib"]);
                eprintln!("{case}: user χ²/ν = {}, p = {}", u["chi2_nu"], u["p_value"]);
                assert!(u["p_value"].as_f64().unwrap() < 0.01, "{case}: {u}");
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// One row of the suite's table.
struct Row {
    case: String,
    hidden: String,
    verdict: String,
    ranking: String,
    recommendation: String,
    before: String,
    after: String,
    sims: String,
    wall: String,
    ok: Result<(), String>,
}

fn f2(v: &serde_json::Value) -> String {
    v.as_f64().map_or("–".into(), |x| format!("{x:.2}"))
}

/// The whole diagnosis of a case, then the fix applied: the verdict, the top candidate
/// (or the indistinguishable set holding the hidden effect); with a hidden effect the
/// spec with candidate 1 applied (`--apply 1`) compared at the candidate's fitted point.
fn diagnose_case(case: &str, expect: Expect) -> Row {
    let dir = scratch(case);
    let mut args = vec!["diagnose", "user.calib"];
    args.extend_from_slice(extra_args(case));
    let d = calib(&dir, &args);
    let form = &d["model_form"];
    let cands: Vec<&serde_json::Value> = d["candidates"].as_array().unwrap().iter().collect();
    let ranking = cands
        .iter()
        .map(|c| {
            format!(
                "{} {}{}",
                c["effect"].as_str().unwrap_or("?"),
                f2(&c["chi2_nu_after"]),
                if c["refit"] == "failed" {
                    " (probe failed)"
                } else if c["converged"] == false {
                    " (unconverged)"
                } else {
                    ""
                }
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let top = cands
        .first()
        .and_then(|c| c["effect"].as_str())
        .unwrap_or("");
    let set: Vec<&str> = d["indistinguishable"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    let removing = cands.iter().any(|c| c["removes_misfit"] == true);
    let mfe = form["model_form_error"] == true;
    let ok = match expect {
        Expect::Complete | Expect::Invisible(_) if mfe => {
            Err(format!("a model-form error claimed: {}", d["verdict"]))
        }
        Expect::Complete | Expect::Invisible(_) => Ok(()),
        Expect::Outside if !mfe => Err("no model-form error found".into()),
        Expect::Outside if removing => Err(format!("a catalogue effect named: {top}")),
        Expect::Outside => Ok(()),
        Expect::Effect(_) if !mfe => Err("no model-form error found".into()),
        Expect::Effect(e) if top == e || set.contains(&e) => Ok(()),
        Expect::Effect(_) => Err(format!("top {top}, indistinguishable {set:?}")),
    };
    // after the fix: candidate 1 applied, compared at its fitted point
    let after = if mfe && removing {
        // the same diagnosis again (every run from the store) with the fix applied
        args.extend_from_slice(&["--apply", "1"]);
        let again = calib(&dir, &args);
        assert!(again["applied"].is_object(), "{case}: {again}");
        let point = cands[0]["point"].as_object().unwrap();
        let sets: Vec<String> = point
            .iter()
            .map(|(k, v)| format!("{k}={}", v["value"].as_f64().unwrap()))
            .collect();
        let mut a = vec!["compare", "user.calib"];
        for s in &sets {
            a.push("--set");
            a.push(s);
        }
        let c = calib(&dir, &a);
        format!(
            "{} (p = {:.2})",
            f2(&c["chi2_nu"]),
            c["p_value"].as_f64().unwrap_or(0.0)
        )
    } else {
        format!("{} (re-fitted, nothing applied)", f2(&form["chi2_nu"]))
    };
    let _ = std::fs::remove_dir_all(&dir);
    let row = Row {
        case: case.into(),
        hidden: expect.hidden().into(),
        verdict: d["verdict"].as_str().unwrap_or("").into(),
        ranking,
        recommendation: d["recommendation"]["sentence"]
            .as_str()
            .unwrap_or("–")
            .into(),
        before: format!(
            "{} → {} re-fitted",
            f2(&d["comparison"]["chi2_nu"]),
            f2(&form["chi2_nu"])
        ),
        after,
        sims: format!("{} ({} asked for)", d["simulations"], d["runs"]),
        wall: format!("{}", d["wall_seconds"]),
        ok,
    };
    eprintln!(
        "{case}: {}\n  ranking {}\n  χ²/ν {} ; after the fix {} ; sims {} ; {} s ; {:?}",
        row.verdict, row.ranking, row.before, row.after, row.sims, row.wall, row.ok
    );
    row
}

/// Every case of the suite diagnosed through the binary (the cases named in
/// `CALIB_SUITE_CASES`, comma-separated, when set); the table goes to
/// target/hidden_suite.md, and to docs/hidden_suite.md with `CALIB_WRITE_TABLE=1`. Fails
/// after the table is written if any case's diagnosis is wrong.
#[test]
#[ignore]
fn suite() {
    let only = std::env::var("CALIB_SUITE_CASES").ok();
    // a name that is no case is an error, not a suite that quietly runs nothing
    for name in only.iter().flat_map(|o| o.split(',')) {
        assert!(
            CASES.iter().any(|(c, _)| *c == name),
            "CALIB_SUITE_CASES names `{name}`, which is no case ({:?})",
            CASES.iter().map(|(c, _)| *c).collect::<Vec<_>>()
        );
    }
    let started = std::time::Instant::now();
    let rows: Vec<Row> = CASES
        .iter()
        .filter(|(c, _)| only.as_ref().is_none_or(|o| o.split(',').any(|x| x == *c)))
        .map(|(c, e)| diagnose_case(c, *e))
        .collect();
    assert!(!rows.is_empty(), "the suite selected no case");
    let mut t = String::from(
        "# The hidden-effect suite\n\nEach case of examples/hidden_*/: truth.calib generates data/measurements.csv with one\neffect the user's spec (user.calib) lacks. Produced by\n`CALIB_WRITE_TABLE=1 cargo test --release --test hidden_suite -- --ignored suite`\n(`calib diagnose user.calib`; with a model-form error that a candidate removes, the same\nagain with `--apply 1` (every run from the store) and `calib compare` of the applied spec\nat the candidate's fitted point; 2 jobs). χ²/ν before: the user's spec at its start point, then\nits free parameters re-fitted. Ranking: each candidate's χ²/ν after its refit (none when\nthe re-fitted model explains the measurements: nothing is probed). In hidden_wall and\nhidden_elongation the effect is in the generator but the heights do not show it (the\nuser's spec passes `compare` at its start): the right answer there is no claim.\n\n| case | hidden | verdict | ranking (χ²/ν after refit) | recommended measurement | χ²/ν before | χ²/ν after the fix | simulations | wall s | diagnosis right |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.case,
            r.hidden,
            r.verdict.replace('|', "\\|"),
            r.ranking,
            r.recommendation.replace('|', "\\|"),
            r.before,
            r.after,
            r.sims,
            r.wall,
            match &r.ok {
                Ok(()) => "yes".to_string(),
                Err(e) => format!("**no**: {e}"),
            }
        ));
    }
    t.push_str(&format!(
        "\nTotal wall time {:.0} s.\n",
        started.elapsed().as_secs_f64()
    ));
    let target = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/hidden_suite.md");
    std::fs::write(&target, &t).unwrap();
    if std::env::var_os("CALIB_WRITE_TABLE").is_some() {
        let docs = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/hidden_suite.md");
        std::fs::write(docs, &t).unwrap();
    }
    eprintln!("{t}");
    let wrong: Vec<String> = rows
        .iter()
        .filter_map(|r| r.ok.as_ref().err().map(|e| format!("{}: {e}", r.case)))
        .collect();
    assert!(wrong.is_empty(), "{wrong:?}");
}
