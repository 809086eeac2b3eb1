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

/// Each case (its folder, and `+SERIES` for the same study with a second series measured
/// too, see [`SERIES`]) and what a diagnosis must find.
const CASES: [(&str, Expect); 9] = [
    (
        "hidden_rolling",
        Expect::Separate("rolling_resistance", "double"),
    ),
    ("hidden_rolling+double", Expect::Alone("rolling_resistance")),
    ("hidden_cohesion", Expect::Separate("jkr_cohesion", "heap")),
    ("hidden_cohesion+size", Expect::Alone("jkr_cohesion")),
    ("hidden_wall", Expect::Invisible("wall_friction")),
    ("hidden_elongation", Expect::Invisible("elongation")),
    ("hidden_psd", Expect::Effect("polydispersity")),
    ("hidden_complete", Expect::Complete),
    ("hidden_outside", Expect::Outside),
];

/// The second series of a case: (folder, series name, the test it measures, condition
/// values generated in place of the truth's). Its measurements are data/<series>.csv,
/// written by the generator from truth.calib at every combination of the test's
/// condition values with these put in place (the first names the series' own condition:
/// the heaps of data/measurements.csv leave its values out); `CASE+SERIES` adds
/// `measure TEST.<its first response> from "data/<series>.csv"` to user.calib, whose
/// test declares those values (unmeasured in `CASE`).
type Series = (
    &'static str,
    &'static str,
    &'static str,
    &'static [(&'static str, &'static [f64])],
);
const SERIES: [Series; 2] = [
    // the heap at double scale: a Bond number a quarter of the heaps' (cohesion), the
    // same ratio of rolling torque to weight (rolling resistance) and the same shape
    // (elongation); on a wide pedestal too, where a lone grain rolls on bare steel
    ("hidden_rolling", "double", "double", &[]),
    // grains scaled 0.6 (1.8 mm) on the two wider pedestals: a Bond number 2.8 times
    // the heaps' at size 1
    (
        "hidden_cohesion",
        "size",
        "heap",
        &[("size", &[0.6]), ("plate_d", &[0.016, 0.019])],
    ),
];

#[derive(Clone, Copy, Debug)]
enum Expect {
    /// A model-form error, this effect first or among the indistinguishable ones.
    Effect(&'static str),
    /// A model-form error, this effect named alone (none indistinguishable from it).
    Alone(&'static str),
    /// With the first series only: this effect named alone, or indistinguishable from
    /// others with the measurement that separates them (≥ 2 σ) in this declared test.
    Separate(&'static str, &'static str),
    /// No model-form error (the user's model is the generator's), from a start that
    /// fails `compare` (p < 0.01: else the re-fit has nothing to recover).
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
            Expect::Effect(e) | Expect::Alone(e) | Expect::Separate(e, _) => e,
            Expect::Complete => "none (complete model)",
            Expect::Invisible(e) => e,
            Expect::Outside => "outside the catalogue",
        }
    }
}

/// The folder of a case, and the series it adds (`+SERIES`).
fn folder(case: &str) -> (&str, Option<&'static Series>) {
    match case.split_once('+') {
        Some((dir, name)) => (
            dir,
            Some(
                SERIES
                    .iter()
                    .find(|s| s.0 == dir && s.1 == name)
                    .unwrap_or_else(|| panic!("{case}: no series `{name}` in SERIES")),
            ),
        ),
        None => (case, None),
    }
}

/// Extra arguments of a case's diagnosis (the complete model starts from a poor guess).
fn extra_args(case: &str) -> &'static [&'static str] {
    match case {
        "hidden_complete" => &["--set", "mu=0.2", "--set", "mu_r=0"],
        _ => &[],
    }
}

fn root(case: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(case)
}

/// Lab repeats per condition, the instrument noise of a length (m) and of a mass (kg),
/// and its seed: see each truth.calib.
const REPEATS: usize = 8;
const NOISE_LENGTH: f64 = 0.2e-3;
const NOISE_MASS: f64 = 0.02e-3;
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

/// Writes the measurement files of examples/<case>/truth.calib (those missing, or all
/// with `all`): data/measurements.csv from the test `heap` at every combination of its
/// condition values, and data/<series>.csv of each of the case's [`SERIES`]; one
/// response per test (its first).
fn generate_case(case: &str, all: bool) {
    let text = std::fs::read_to_string(root(case).join("truth.calib")).unwrap();
    let (spec, d) = check(&text, &DiskFiles { root: root(case) });
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let series: Vec<&Series> = SERIES.iter().filter(|s| s.0 == case).collect();
    // (test, file, condition values put in place)
    type File<'a> = (&'a str, String, Vec<(&'a str, Vec<f64>)>);
    let mut files: Vec<File> = Vec::new();
    // the heaps, without the values of a series' own condition
    let heap = &spec.tests["heap"];
    let left_out: Vec<(&str, Vec<f64>)> = series
        .iter()
        .filter(|s| s.2 == "heap")
        .filter_map(|s| s.3.first())
        .map(|(n, vs)| {
            let keep = heap.conditions[*n]
                .values
                .iter()
                .copied()
                .filter(|v| !vs.contains(v))
                .collect();
            (*n, keep)
        })
        .collect();
    files.push(("heap", "data/measurements.csv".into(), left_out));
    for s in &series {
        let over = s.3.iter().map(|(n, vs)| (*n, vs.to_vec())).collect();
        files.push((s.2, format!("data/{}.csv", s.1), over));
    }
    for (tname, fname, over) in files {
        let test = &spec.tests[tname];
        let file = root(case).join(fname);
        if file.exists() && !all {
            continue;
        }
        let (resp, r) = test.responses.first().expect("a response");
        let names: Vec<String> = test.conditions.keys().cloned().collect();
        let combos = combinations(
            &names
                .iter()
                .map(|n| match over.iter().find(|o| o.0 == n) {
                    Some(o) => o.1.clone(),
                    None => test.conditions[n].values.clone(),
                })
                .collect::<Vec<_>>(),
        );
        let mut jobs = Vec::new();
        for c in &combos {
            let at: Vec<(String, f64)> = names.iter().cloned().zip(c.iter().copied()).collect();
            for k in 0..REPEATS {
                let req = calib::run::request(
                    &spec,
                    tname,
                    &[],
                    &at,
                    run_seed(spec.study.seed, k),
                    "full",
                )
                .unwrap();
                jobs.push(Job::new(&spec, req, "truth", k));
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
        let mut gauss = move || calib::calibrate::normal(&mut rng);
        let unit = |n: &str| calib::plan::analysis_unit(test.conditions[n].dim);
        let (vunit, vf) = calib::plan::analysis_unit(r.dim());
        let noise = if vunit == "g" {
            NOISE_MASS
        } else {
            NOISE_LENGTH
        };
        let mut csv: String = names
            .iter()
            .map(|n| match unit(n).0 {
                "" => n.clone(),
                u => format!("{n} [{u}]"),
            })
            .chain([
                format!("value [{vunit}]"),
                format!("sd [{vunit}]"),
                "n".into(),
            ])
            .collect::<Vec<_>>()
            .join(",");
        csv.push('\n');
        for (k, c) in combos.iter().enumerate() {
            let v: Vec<f64> = (0..REPEATS)
                .map(|j| {
                    done[k * REPEATS + j]
                        .record
                        .response(resp)
                        .expect("truth run")
                        + noise * gauss()
                })
                .collect();
            let mean = v.iter().sum::<f64>() / REPEATS as f64;
            let sd =
                (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (REPEATS - 1) as f64).sqrt();
            for (n, x) in names.iter().zip(c) {
                csv.push_str(&format!("{},", ((x / unit(n).1) * 1e9).round() / 1e9));
            }
            csv.push_str(&format!("{:.3},{:.3},{REPEATS}\n", mean / vf, sd / vf));
        }
        std::fs::create_dir_all(root(case).join("data")).unwrap();
        std::fs::write(file, csv).unwrap();
    }
}

#[test]
#[ignore]
fn generate() {
    let all = std::env::var_os("CALIB_REGENERATE").is_some();
    for (case, _) in CASES {
        generate_case(folder(case).0, all);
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

/// A scratch copy of a case: its specs and data (user.calib with the measurements of the
/// second series added for `case+test`), and truth.calib with the user's measurements
/// attached as truth_measured.calib.
fn scratch(case: &str) -> PathBuf {
    let (dir_name, added) = folder(case);
    let dir = std::env::temp_dir().join(format!(
        "calib-{}-{}",
        case.replace('+', "-"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("data")).unwrap();
    for f in ["user.calib", "truth.calib"] {
        std::fs::copy(root(dir_name).join(f), dir.join(f)).unwrap();
    }
    for e in std::fs::read_dir(root(dir_name).join("data")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join("data").join(e.file_name())).unwrap();
    }
    let mut user = std::fs::read_to_string(dir.join("user.calib")).unwrap();
    if let Some((_, name, test, _)) = added {
        let text = std::fs::read_to_string(dir.join("truth.calib")).unwrap();
        let (spec, d) = check(&text, &DiskFiles { root: dir.clone() });
        let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
        let resp = spec.tests[*test].responses.keys().next().unwrap();
        user.push_str(&format!("measure {test}.{resp} from \"data/{name}.csv\"\n"));
    }
    std::fs::write(dir.join("user.calib"), &user).unwrap();
    let measures: String = user
        .lines()
        .filter(|l| l.starts_with("measure "))
        .map(|l| format!("{l}\n"))
        .collect();
    let truth = std::fs::read_to_string(dir.join("truth.calib")).unwrap();
    std::fs::write(dir.join("truth_measured.calib"), truth + "\n" + &measures).unwrap();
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
    /// Simulations computed per stage: compare, recalibrate, the probes, the
    /// recommendation's.
    stages: [u64; 4],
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
                    " (probe failed at every range tried)"
                } else if c["explanation"]
                    .as_str()
                    .is_some_and(|e| e.contains("after the refit failed"))
                {
                    " (refitted over a narrower range after a failed run)"
                } else if c["outclassed"] == true {
                    " (stopped early: cannot rank with the best)"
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
    let start_p = d["comparison"]["p_value"].as_f64();
    let ok = match expect {
        Expect::Complete | Expect::Invisible(_) if mfe => {
            Err(format!("a model-form error claimed: {}", d["verdict"]))
        }
        Expect::Complete if start_p.is_none_or(|p| p >= 0.01) => Err(format!(
            "the start passes compare (p = {start_p:?}): nothing to recover"
        )),
        Expect::Complete | Expect::Invisible(_) => Ok(()),
        Expect::Outside if !mfe => Err("no model-form error found".into()),
        Expect::Outside if removing => Err(format!("a catalogue effect named: {top}")),
        Expect::Outside => Ok(()),
        Expect::Effect(_) | Expect::Alone(_) | Expect::Separate(..) if !mfe => {
            Err("no model-form error found".into())
        }
        Expect::Effect(e) if top == e || set.contains(&e) => Ok(()),
        Expect::Alone(e) | Expect::Separate(e, _) if top == e && set.is_empty() => Ok(()),
        Expect::Separate(e, test) if set.contains(&e) => {
            let r = &d["recommendation"];
            if r["test"] == test && r["separation"].as_f64().unwrap_or(0.0) >= 2.0 {
                Ok(())
            } else {
                Err(format!(
                    "indistinguishable {set:?}, but the measurement recommended is not in `{test}` by 2 σ: {}",
                    r["sentence"]
                ))
            }
        }
        _ => Err(format!("top {top}, indistinguishable {set:?}")),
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
        stages: {
            let mut k = [0u64; 4];
            for (name, n) in d["simulations_by_stage"].as_object().into_iter().flatten() {
                let i = match name.split(' ').next() {
                    Some("compare") => 0,
                    Some("recalibrate") => 1,
                    Some("probe") => 2,
                    _ => 3,
                };
                k[i] += n.as_u64().unwrap_or(0);
            }
            k
        },
        wall: format!("{}", d["wall_seconds"]),
        ok,
    };
    eprintln!(
        "{case}: {}\n  ranking {}\n  χ²/ν {} ; after the fix {} ; sims {} {:?} ; {} s ; {:?}",
        row.verdict, row.ranking, row.before, row.after, row.sims, row.stages, row.wall, row.ok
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
    // the commit measured: the one the suite starts at
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "--short", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let started = std::time::Instant::now();
    let rows: Vec<Row> = CASES
        .iter()
        .filter(|(c, _)| only.as_ref().is_none_or(|o| o.split(',').any(|x| x == *c)))
        .map(|(c, e)| diagnose_case(c, *e))
        .collect();
    assert!(!rows.is_empty(), "the suite selected no case");
    let mut t = String::from(
        "# The hidden-effect suite\n\nEach case of examples/hidden_*/: truth.calib generates the measurements in data/ with one\neffect the user's spec (user.calib) lacks. Produced by\n`CALIB_WRITE_TABLE=1 cargo test --release --test hidden_suite -- --ignored suite`\n(`calib diagnose user.calib`; with a model-form error that a candidate removes, the same\nagain with `--apply 1` (every run from the store) and `calib compare` of the applied spec\nat the candidate's fitted point; 2 jobs). Two series: the heap heights on four pedestals\n(data/measurements.csv) and a second one: in hidden_rolling the heap at double scale\n(6 mm grains, the same 67, on the 38 and 150 mm pedestals: test `double`,\ndata/double.csv), in hidden_cohesion the heaps of grains scaled 0.6 on the 16 and 19 mm\npedestals (data/size.csv). In `CASE` the second series is declared, not measured (the\ntest `double`; the size 0.6), and the diagnosis must name the effect or recommend a\nmeasurement in that test that separates the candidates (≥ 2 σ); `CASE+double`,\n`CASE+size` is the same study with it measured too, where the diagnosis must name the\neffect alone. hidden_complete starts at mu 0.2, mu_r 0, where `compare` must fail. χ²/ν before: the user's spec at its start point, then its free\nparameters re-fitted. Ranking: each candidate's χ²/ν after its refit (none when the\nre-fitted model explains the measurements: nothing is probed). In hidden_wall and\nhidden_elongation the effect is in the generator but the measurements do not show\nit (the user's spec passes `compare` at its start): the right answer there is no claim.\n\n| case | hidden | verdict | ranking (χ²/ν after refit) | recommended measurement | χ²/ν before | χ²/ν after the fix | simulations | wall s | diagnosis right |\n|---|---|---|---|---|---|---|---|---|---|\n",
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
    t.push_str("\nSimulations computed per stage (the rest of those asked for came from the store): the comparison at the start, the re-calibration, the candidates' refits, the runs of the recommendation.\n\n| case | compare | recalibrate | probes | recommendation | total |\n|---|---|---|---|---|---|\n");
    for r in &rows {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.case,
            r.stages[0],
            r.stages[1],
            r.stages[2],
            r.stages[3],
            r.stages.iter().sum::<u64>()
        ));
    }
    t.push_str(&format!(
        "\nTotal wall time {:.0} s. Measured at commit {commit}{}.\n",
        started.elapsed().as_secs_f64(),
        if dirty {
            " with uncommitted changes"
        } else {
            ""
        }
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

/// Seeds of the false-alarm measurement: the generator compared at its own values with
/// study seeds 1 … N (its lab repeats used seed 907, so none of these runs repeats them).
const ALARM_SEEDS: u64 = 20;

/// The false-alarm rate of `calib compare` at the truth: in each case named in
/// `CALIB_ALARM_CASES` (default: hidden_rolling+double, both series, and
/// hidden_complete), the generator with the user's measurements attached, compared with
/// study seeds 1 … 20.
/// Prints the count of χ² p < 0.05 and fails when it exceeds 4 of 20 per case (the
/// nominal 1 in 20 has P(≥ 5 of 20) = 0.016).
#[test]
#[ignore]
fn false_alarms() {
    let cases = std::env::var("CALIB_ALARM_CASES")
        .unwrap_or_else(|_| "hidden_rolling+double,hidden_complete".into());
    let mut report = Vec::new();
    for case in cases.split(',') {
        let dir = scratch(case);
        let text = std::fs::read_to_string(dir.join("truth_measured.calib")).unwrap();
        let mut alarms = 0;
        let mut runs = 0;
        let mut ps = Vec::new();
        for seed in 1..=ALARM_SEEDS {
            let spec = text.replacen("{ seed 907 }", &format!("{{ seed {seed} }}"), 1);
            assert_ne!(spec, text, "{case}: truth.calib has no `{{ seed 907 }}`");
            std::fs::write(dir.join("alarm.calib"), spec).unwrap();
            let c = calib(&dir, &["compare", "alarm.calib"]);
            let p = c["p_value"].as_f64().unwrap();
            runs += c["runs"].as_u64().unwrap_or(0);
            ps.push(format!("{p:.3}"));
            if p < 0.05 {
                alarms += 1;
            }
        }
        let line = format!(
            "{case}: {alarms} of {ALARM_SEEDS} seeds with χ² p < 0.05 ({:.1} runs per comparison; p = {})",
            runs as f64 / ALARM_SEEDS as f64,
            ps.join(" ")
        );
        eprintln!("{line}");
        report.push((line, alarms));
        let _ = std::fs::remove_dir_all(&dir);
    }
    for (line, alarms) in &report {
        assert!(*alarms <= 4, "{line}");
    }
}
