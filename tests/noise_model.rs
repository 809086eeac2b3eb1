//! The noise model of `compare` holds at the truth: when the model *is* the generator of
//! the measurements, the χ² test fails at about its nominal rate (α = 0.05), also where
//! the response is bimodal or skewed. The generator is a synthetic simulator through
//! `backend external(...)` (mawk, seeded): four conditions, y = 10·a·c-scaled with
//! normal scatter (CV 5 %) at c = 1 and 4, a bimodal response at c = 2 (±25 % with equal
//! odds) and a skewed one at c = 3 (exponential, CV 30 %). Each trial draws its own
//! "lab" measurements (mean and sd of n = 8 runs of the generator with seeds of its own)
//! and compares the generator at its true point, study seed = the trial number.
//! The earlier model (pooled CV, z = r/σ against χ² with the estimate plugged in, 3
//! replicates) is computed from the first three replicates of the same runs for
//! reference. Reference for the tolerance: with 100 independent trials at a true rate
//! of 5 %, 10 or more alarms has probability 2.8 % (binomial); the test demands at most 10.

use calib::check::check;
use calib::diagnose::compare::{self, Simulated};
use calib::diagnose::Sim;
use calib::run::store::MemoryStore;
use indexmap::IndexMap;
use std::process::Command;

const AWK: &str = "awk 'BEGIN { srand(({seed} % 1000003) + 7919 * {c}); u = rand(); v = rand(); g = sqrt(-2 * log(u + 1e-300)) * cos(6.283185307 * v); w = rand(); m = 10 * {a} * (1 + 0.1 * {c}); if ({c} == 2) y = m * (w < 0.5 ? 0.75 : 1.25) + 0.02 * m * g; else if ({c} == 3) y = m * (0.7 - 0.3 * log(w + 1e-300)); else y = m * (1 + 0.05 * g); printf \"{\\\"y\\\": %.9g}\", y }'";

fn generator_value(seed: u64, c: f64, a: f64) -> f64 {
    let cmd = AWK
        .replace("{seed}", &seed.to_string())
        .replace("{c}", &c.to_string())
        .replace("{a}", &a.to_string());
    let out = Command::new("sh").arg("-c").arg(&cmd).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["y"].as_f64().unwrap()
}

fn spec_text(seed: u64, measures: &str) -> String {
    format!(
        r#"study "noise" {{ seed {seed} }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.5 .. 1.5 fixed 1
interaction m ~ m {{ restitution 0.5  static_friction 0.5  rolling_friction 0 }}
test t {{
  condition c in [1, 2, 3, 4]
  body floor plane() {{ material m }}
  factory f {{ region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }}
  run {{ end 1 s }}
  response y = kinetic_energy()
  backend external(command "{AWK}")
}}
{measures}
"#,
        AWK = AWK.replace('\\', "\\\\").replace('"', "\\\"")
    )
}

/// The measurements of trial k: mean and sd of 8 generator runs per condition (seeds of
/// their own, disjoint from the study's).
fn lab(k: u64) -> String {
    let mut s = String::new();
    for c in [1.0, 2.0, 3.0, 4.0] {
        let v: Vec<f64> = (0..8)
            .map(|r| generator_value(1_000_000 + 100 * k + r, c, 1.0))
            .collect();
        let (m, sd) = compare::mean_sd(&v);
        s.push_str(&format!("measure t.y at (c {c}) = {m} J ± {sd} J (n 8)\n"));
    }
    s
}

/// The earlier noise model: CV pooled over all conditions, z = r/√(u² + s²/R), plain χ².
fn old_p(spec: &calib::check::Spec, sims: &[Simulated]) -> f64 {
    let (mut num, mut df) = (0.0, 0.0);
    for s in sims {
        num += (s.replicates - 1) as f64 * (s.sd / s.mean).powi(2);
        df += (s.replicates - 1) as f64;
    }
    let cv2 = num / df;
    let chi2: f64 = spec
        .measurements
        .iter()
        .zip(sims)
        .map(|(m, s)| {
            let u = m.sd.unwrap() / (m.n.unwrap() as f64).sqrt();
            (m.value - s.mean).powi(2) / (u * u + cv2 * s.mean * s.mean / s.replicates as f64)
        })
        .sum();
    compare::chi2_upper_p(chi2, spec.measurements.len() as f64)
}

struct Rates {
    new_alarms: usize,
    old_alarms: usize,
    runs: usize,
}

fn trials(n: u64, a: f64) -> Rates {
    let mut r = Rates {
        new_alarms: 0,
        old_alarms: 0,
        runs: 0,
    };
    for k in 0..n {
        let text = spec_text(k + 1, &lab(k));
        let (spec, d) = check(&text, &calib::cli::check::DiskFiles { root: ".".into() });
        let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
        let store = MemoryStore::default();
        let meshes = Default::default();
        let sim = Sim {
            store: &store,
            meshes: &meshes,
            workers: 2,
            fidelity: "full".into(),
            replicates: 3,
            max_replicates: 12,
            progress: &|_| {},
            computed: Default::default(),
        };
        let mut point = IndexMap::new();
        point.insert("a".to_string(), a);
        let c = compare::compare(&spec, &point, &sim, 0).unwrap();
        r.runs += c.runs;
        if c.p_value < 0.05 {
            r.new_alarms += 1;
        }
        let first = compare::simulate(&spec, &point, &sim, "old").unwrap();
        if old_p(&spec, &first) < 0.05 {
            r.old_alarms += 1;
        }
    }
    r
}

#[test]
fn compare_at_the_truth_fails_at_about_the_nominal_rate() {
    let n = 100;
    let r = trials(n, 1.0);
    eprintln!(
        "at the truth, {n} trials: χ² p < 0.05 in {} (new model), {} (pooled CV, plug-in χ², 3 replicates); {} runs, {:.1} per trial",
        r.new_alarms,
        r.old_alarms,
        r.runs,
        r.runs as f64 / n as f64
    );
    assert!(r.new_alarms <= 10, "{} alarms in {n}", r.new_alarms);
}

/// Not toothless: the model 15 % off (a = 1.15) is caught in at least half the trials
/// (the two well-behaved conditions carry it: at c = 2 and 3 the scatter is ±25–30 %),
/// and more often than by the earlier model.
#[test]
fn compare_catches_a_model_fifteen_percent_off() {
    let n = 30;
    let r = trials(n, 1.15);
    eprintln!(
        "a = 1.15, {n} trials: caught in {} (new), {} (old); {} runs",
        r.new_alarms, r.old_alarms, r.runs
    );
    assert!(
        r.new_alarms >= n as usize / 2 && r.new_alarms > r.old_alarms,
        "{} of {n} (old {})",
        r.new_alarms,
        r.old_alarms
    );
}
