//! The campaign end to end: the reference study replayed from its own tables, the store
//! surviving a kill, and reports independent of the job count.

use calib::check::check;
use calib::cli::files::DiskFiles;
use calib::run::campaign::{self, Options, StageResult};
use calib::run::store::{DirStore, MemoryStore, Store};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn load(path: &Path) -> calib::check::Spec {
    let text = std::fs::read_to_string(path).expect("spec");
    let (spec, d) = check(&text, &DiskFiles::beside(path));
    spec.unwrap_or_else(|| panic!("{d:?}"))
}

fn coefficient(fit: &calib::stats::Fit, term: &str) -> f64 {
    fit.coefficients
        .iter()
        .find(|c| c.term == term)
        .unwrap_or_else(|| panic!("no term {term}"))
        .coded
}

/// Reference: the study's Tables 3, 4, 6, eq. 12 and eq. 13 (../shared/data/sugarcane,
/// README "Checked facts"). Tolerances: the printed digits.
#[test]
fn replay_reproduces_the_study() {
    let spec = load(&root().join("specs/sugarcane_replay.calib"));
    let store = MemoryStore::default();
    let c = campaign::run(
        &spec,
        &Options {
            fidelity: "full".into(),
            jobs: 2,
        },
        &store,
        &Default::default(),
        &|_| {},
    )
    .expect("campaign");
    assert_eq!(c.stopped, None);
    let mut kinds = Vec::new();
    for st in &c.stages {
        match st {
            StageResult::Screen {
                significant, fit, ..
            } => {
                kinds.push("screen");
                assert_eq!(significant, &["x1", "x4", "x8", "x11"]);
                let residual = fit
                    .anova
                    .iter()
                    .find(|r| r.source == "Residual")
                    .expect("residual");
                assert_eq!(
                    residual.df, 6,
                    "curvature separated from the residual (Table 3)"
                );
                let x1 = fit.anova.iter().find(|r| r.source == "x1").expect("x1");
                assert!((x1.p.expect("p") - 0.0025).abs() < 5e-5, "Table 3 p of x1");
            }
            StageResult::Climb {
                best_step, steps, ..
            } => {
                kinds.push("climb");
                assert_eq!(*best_step, 3, "Table 4: step 3 is closest to 41.27 deg");
                assert!((steps[2].response - 39.52).abs() < 1e-9);
            }
            StageResult::Surface {
                fit,
                reduced,
                removed,
                ranges,
                ..
            } => {
                kinds.push("surface");
                // Levels = the climb's steps 2 and 4 around step 3.
                assert!(
                    (ranges[0].low - 0.38).abs() < 1e-12 && (ranges[0].high - 0.54).abs() < 1e-12
                );
                // Eq. 12 (coded), to the printed 3 decimals.
                for (t, v) in [
                    ("x1", 1.102),
                    ("x4", -1.017),
                    ("x8", 0.825),
                    ("x11", -0.985),
                    ("x1*x8", -1.445),
                    ("x4*x11", 1.587),
                    ("x4^2", 0.864),
                ] {
                    assert!(
                        (coefficient(fit, t) - v).abs() < 6e-4,
                        "eq. 12 {t}: {}",
                        coefficient(fit, t)
                    );
                }
                assert!((fit.fit.r2.expect("r2") - 0.9652).abs() < 5e-5);
                let lof = fit
                    .anova
                    .iter()
                    .find(|r| r.source == "Lack of Fit")
                    .expect("lack of fit");
                assert!((lof.p.expect("p") - 0.5255).abs() < 5e-5);
                // Eq. 13: x1x4, x1x11 and x1² removed.
                let mut r = removed.clone();
                r.sort();
                assert_eq!(r, ["x1*x11", "x1*x4", "x1^2"]);
                assert!((coefficient(reduced, "x4*x11") - 1.59).abs() < 5e-3);
            }
            StageResult::Optimise {
                solutions,
                solution_set_dimension,
                ..
            } => {
                kinds.push("optimise");
                assert_eq!(*solution_set_dimension, Some(3), "one target, four factors");
                for s in solutions {
                    let p = s.predicted["funnel.stacking_angle"];
                    assert!((p - 41.27).abs() < 0.01, "solution predicts {p}");
                }
            }
            StageResult::Verify { .. } => kinds.push("verify"),
            StageResult::Calibrate(_) => kinds.push("calibrate"),
        }
    }
    assert_eq!(kinds, ["screen", "climb", "surface", "optimise"]);
    // 21 + 6 + 29 runs, all replayed.
    assert_eq!(c.runs.len(), 56);
}

/// A spec of three parameters a, b, c whose one test `t` (response `y`) runs `backend`,
/// with the measurement and design lines given.
fn external_text(study: &str, seed: u64, backend: &str, rest: &str) -> String {
    format!(
        r#"study "{study}" {{ seed {seed} }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.2 .. 0.8
parameter b "b" in 0.2 .. 0.8
parameter c "c" in 0.2 .. 0.8
interaction m ~ m {{ restitution 0.5  static_friction a  rolling_friction 0 }}
interaction default {{ restitution 0.5  static_friction b }}
test t {{
  body floor plane() {{ material m }}
  factory f {{ region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }}
  run {{ end 1 s }}
  response y = kinetic_energy()
  {backend}
}}
{rest}"#
    )
}

/// A campaign on an external "simulator" (a shell one-liner that sleeps, appends its
/// parameters to a log and prints a smooth response), so a kill can land mid-stage.
fn external_spec(dir: &Path) -> PathBuf {
    let log = dir.join("calls.log");
    let spec = external_text(
        "external",
        5,
        &format!(
            r#"backend external(command "sleep 0.05; echo {{a}} {{b}} {{c}} {{seed}} >> {log}; awk 'BEGIN {{ print \"{{\\\"y\\\": \" 1 + {{a}} + 2*{{b}}*{{b}} - {{c}} + 0.3*{{a}}*{{c}} \"}}\" }}'")"#,
            log = log.display()
        ),
        "measure t.y = 2.1 J\ndesign {\n  surface box_behnken(centers 3)\n  optimise target(t.y)\n}\n",
    );
    let path = dir.join("external.calib");
    std::fs::write(&path, spec).expect("write spec");
    path
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

fn records(store: &Path) -> usize {
    std::fs::read_dir(store.join("runs")).map_or(0, |d| {
        d.filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".json"))
            .count()
    })
}

#[test]
fn interrupted_campaign_resumes_without_recomputing() {
    let dir = tmpdir("resume");
    let spec = external_spec(&dir);
    let bin = env!("CARGO_BIN_EXE_calib");
    let store = dir.join(".calib");
    // Start, let a few runs finish, kill.
    let mut child = Command::new(bin)
        .arg("run")
        .arg(&spec)
        .args(["--jobs", "1", "-q", "--out"])
        .arg(dir.join("out1"))
        .spawn()
        .expect("spawn");
    let start = std::time::Instant::now();
    while records(&store) < 4 && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().expect("kill");
    let _ = child.wait();
    // The killed run's shell may still be finishing its `sleep; echo`: let it.
    std::thread::sleep(std::time::Duration::from_millis(400));
    let before = records(&store);
    assert!(
        (4..15).contains(&before),
        "killed mid-stage: {before} of 15 runs stored"
    );
    // Every stored record is whole.
    for e in std::fs::read_dir(store.join("runs"))
        .expect("runs")
        .flatten()
    {
        let name = e.file_name().to_string_lossy().to_string();
        if name.ends_with(".json") {
            let text = std::fs::read_to_string(e.path()).expect("read");
            assert!(
                serde_json::from_str::<serde_json::Value>(&text).is_ok(),
                "half-written {name}"
            );
        }
    }
    let calls_before = std::fs::read_to_string(dir.join("calls.log"))
        .unwrap_or_default()
        .lines()
        .count();
    // Resume: finishes, computing only what was missing.
    let ok = Command::new(bin)
        .arg("run")
        .arg(&spec)
        .args(["--jobs", "2", "-q", "--out"])
        .arg(dir.join("out2"))
        .status()
        .expect("rerun");
    assert!(ok.success());
    assert_eq!(records(&store), 15, "BBD of 3 factors with 3 centres");
    let calls = std::fs::read_to_string(dir.join("calls.log"))
        .expect("log")
        .lines()
        .count();
    // Runs in flight at the kill logged a call but stored nothing: they run again.
    let in_flight = calls_before - before;
    assert!(
        in_flight <= 1,
        "one job: at most one run in flight, not {in_flight}"
    );
    assert_eq!(
        calls - calls_before,
        15 - before,
        "runs stored before the kill were recomputed"
    );
    // A third run computes nothing and writes the same report.
    let ok = Command::new(bin)
        .arg("run")
        .arg(&spec)
        .args(["--jobs", "1", "-q", "--out"])
        .arg(dir.join("out3"))
        .status()
        .expect("rerun");
    assert!(ok.success());
    assert_eq!(
        std::fs::read_to_string(dir.join("calls.log"))
            .expect("log")
            .lines()
            .count(),
        calls
    );
    let r2 = std::fs::read_to_string(dir.join("out2/report.json")).expect("report");
    let r3 = std::fs::read_to_string(dir.join("out3/report.json")).expect("report");
    assert_eq!(r2, r3, "report.json depends on what the store held");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reports_are_identical_on_one_and_two_jobs() {
    let spec = load(&root().join("specs/sugarcane_replay.calib"));
    let mut reports = Vec::new();
    for jobs in [1, 2] {
        let store = MemoryStore::default();
        let c = campaign::run(
            &spec,
            &Options {
                fidelity: "full".into(),
                jobs,
            },
            &store,
            &Default::default(),
            &|_| {},
        )
        .expect("campaign");
        let p = calib::report::Provenance {
            calib_version: "test".into(),
            engine_version: c.engine.clone(),
            spec_file: "sugarcane_replay.calib".into(),
            spec_hash: "0".into(),
            study: spec.study.name.clone(),
            seed: spec.study.seed,
            fidelity: "full".into(),
            git_commit: None,
        };
        reports.push(calib::report::json(&c, &p).expect("json"));
        assert!(store.get("nope").is_none());
    }
    assert_eq!(reports[0], reports[1]);
}

#[test]
fn dir_store_round_trips_and_ignores_foreign_files() {
    let dir = tmpdir("store");
    let store = DirStore { root: dir.clone() };
    let spec = load(&root().join("specs/sugarcane_replay.calib"));
    let c = campaign::run(
        &spec,
        &Options {
            fidelity: "full".into(),
            jobs: 1,
        },
        &store,
        &Default::default(),
        &|_| {},
    )
    .expect("campaign");
    assert_eq!(records(&dir), 56);
    let h = &c.runs[0].hash;
    assert_eq!(
        store.get(h).map(|r| r.hash.clone()).as_deref(),
        Some(h.as_str())
    );
    std::fs::write(dir.join("runs").join(format!("{h}.json")), "{ truncated").expect("corrupt");
    assert!(
        store.get(h).is_none(),
        "a corrupt record is a miss, not a panic"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A spec on an external "simulator" (an awk one-liner of a, b, c and the run's seed),
/// with the given response formula, measurement and design block.
fn external_calibration(
    dir: &Path,
    name: &str,
    formula: &str,
    measure: &str,
    design: &str,
) -> PathBuf {
    let spec = external_text(
        name,
        3,
        &format!(
            r#"backend external(command "awk 'BEGIN {{ a = {{a}}; b = {{b}}; c = {{c}}; s = {{seed}}; print \"{{\\\"y\\\": \" {formula} \"}}\" }}'")"#
        ),
        &format!("measure t.y = {measure}\ndesign {{\n{design}\n}}\n"),
    );
    let path = dir.join(format!("{name}.calib"));
    std::fs::write(&path, spec).expect("write spec");
    path
}

/// A smooth response with a seed-dependent scatter of sd ≈ 0.035 (0.05 sin(seed)).
const SMOOTH: &str = "1 + a + 2*b*b - c + 0.3*a*c + 0.05*sin(s)";

#[test]
fn a_calibration_is_verified_and_identical_on_one_and_two_jobs() {
    let dir = tmpdir("calibrate-jobs");
    let path = external_calibration(
        &dir,
        "cal",
        SMOOTH,
        "1.9 J ± 0.05 J (n 4)",
        "  calibrate bayesian(budget 24)\n  verify replicates(3, tolerance 3 %)",
    );
    let spec = load(&path);
    let run = |jobs| {
        let c = campaign::run(
            &spec,
            &Options {
                fidelity: spec.study.fidelity.clone(),
                jobs,
            },
            &MemoryStore::default(),
            &Default::default(),
            &|_| {},
        )
        .expect("campaign");
        serde_json::to_value(&c).expect("json")
    };
    let one = run(1);
    assert_eq!(one, run(2), "the job count changed the campaign");
    let stages = one["stages"].as_array().expect("stages");
    let cal = stages
        .iter()
        .find(|s| s["kind"] == "calibrate")
        .expect("a calibrate stage");
    assert_eq!(cal["verified"], true, "{}", cal["reason"]);
    let used = cal["runs_used"].as_u64().expect("runs_used");
    assert!((4..=24).contains(&used), "{used}");
    assert!(cal["point"]["a"].is_number() && cal["solution_set"]["fraction"].is_number());
    let v = cal["verifications"].as_array().expect("verifications");
    assert_eq!(v.last().expect("one")["passed"], true);
    // the verify stage reports the calibration's own runs
    let verify = stages
        .iter()
        .find(|s| s["kind"] == "verify")
        .expect("verify");
    assert_eq!(verify["from_calibration"], true);
    assert_eq!(verify["passed"], true);
    assert_eq!(one["verdict"]["status"], "verified");
    // the runs the campaign made are those the calibration counted
    assert_eq!(one["runs"].as_array().expect("runs").len() as u64, used);
}

#[test]
fn a_failed_classic_verification_hands_over_to_a_calibration() {
    // A steep sigmoid in a: the quadratic surface's optimum misses the target 12 (it
    // predicts a ≈ 0.69, where the truth is about 16), so the verification fails and the
    // follow-up calibration must find a ≈ 0.62.
    let dir = tmpdir("follow-up");
    let path = external_calibration(
        &dir,
        "sigmoid",
        "10 + 10*(exp(16*(a-0.6))-1)/(exp(16*(a-0.6))+1) + 0.2*b + 0.01*sin(s)",
        "12 J",
        "  surface box_behnken(centers 3)\n  optimise target(t.y)\n  verify replicates(3, tolerance 2 %, budget 20)",
    );
    let spec = load(&path);
    let c = campaign::run(
        &spec,
        &Options {
            fidelity: spec.study.fidelity.clone(),
            jobs: 2,
        },
        &MemoryStore::default(),
        &Default::default(),
        &|_| {},
    )
    .expect("campaign");
    let kinds: Vec<&str> = c
        .stages
        .iter()
        .map(|s| match s {
            StageResult::Surface { .. } => "surface",
            StageResult::Optimise { .. } => "optimise",
            StageResult::Verify { passed, .. } => {
                assert_eq!(*passed, Some(false), "the surface's optimum should miss");
                "verify"
            }
            StageResult::Calibrate(k) => {
                assert!(k.follow_up);
                assert!(k.verified, "{}", k.reason);
                assert!(k.runs_used <= 20);
                // it started from the surface's 15 runs and the 3 verification runs
                let prior = k
                    .history
                    .iter()
                    .filter(|r| r.purpose == calib::calibrate::Purpose::Prior)
                    .count();
                assert_eq!(prior, 15 + 3);
                "calibrate"
            }
            _ => "other",
        })
        .collect();
    assert_eq!(kinds, ["surface", "optimise", "verify", "calibrate"]);
    assert_eq!(c.verdict.status, "verified", "{}", c.verdict.message);
}

#[test]
fn an_unverified_campaign_exits_non_zero_with_a_banner() {
    // y ≤ 3.6 everywhere; the measured 50 cannot be met within 8 runs (or ever)
    let dir = tmpdir("unverified");
    let path = external_calibration(
        &dir,
        "unreachable",
        SMOOTH,
        "50 J ± 1 J",
        "  calibrate bayesian(budget 8)\n  verify replicates(3)",
    );
    let out = Command::new(env!("CARGO_BIN_EXE_calib"))
        .arg("run")
        .arg(&path)
        .args(["--jobs", "2", "-q", "--out"])
        .arg(dir.join("out"))
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("NOT VERIFIED") && err.contains("budget of 8 runs"),
        "{err}"
    );
    let report = std::fs::read_to_string(dir.join("out/report.md")).expect("report");
    assert!(
        report.contains("**Not verified.**"),
        "the report must say so at the top"
    );
}
