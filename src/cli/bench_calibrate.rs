//! `calib bench-calibrate`: how many simulations a calibration needs to reach a verified
//! point, on cheap synthetic simulators with seeded noise driven through
//! `backend external(...)` (the same path as any external program), for the `calibrate`
//! stage and for the classic chain (Box–Behnken surface → optimise → verify, with its
//! follow-up). `calib synth` is the simulator: it prints one run's responses as JSON.

use super::files::load;
use crate::run::campaign::{self, Options, StageResult};
use crate::run::store::MemoryStore;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Seeds (study seeds 1 … N) per case and method
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Cases: eq12, valley, two, sparse, wide, bimodal, unreachable, inconsistent (comma-separated), or all
    #[arg(long, default_value = "all")]
    pub cases: String,
    /// Methods: calibrate, screened (a Plackett–Burman screen, then calibrate), classic
    /// (comma-separated), or all
    #[arg(long, default_value = "all")]
    pub methods: String,
    /// Simulations at once
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Where the generated specs go (default: a temporary folder)
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// The case (one of bench-calibrate's)
    pub case: String,
    /// The run's seed
    #[arg(long)]
    pub seed: u64,
    /// Parameter values, NAME=VALUE (SI)
    pub values: Vec<String>,
}

/// A synthetic simulator: parameters with ranges, responses of coded inputs, noise.
struct Case {
    name: &'static str,
    what: &'static str,
    /// (name, low, high)
    params: &'static [(&'static str, f64, f64)],
    /// (response name, calib response, measured value with unit, noise sd in the
    /// response's analysis unit, SI per analysis unit)
    responses: &'static [(&'static str, &'static str, &'static str, f64, f64)],
    tolerance_percent: f64,
    truth: fn(&[f64]) -> Vec<f64>,
    /// The scatter's shape: Gaussian, or a two-mode mixture (a heap that stands at one
    /// of two heights) of the same sd.
    noise: Noise,
    /// Whether a run can meet the targets somewhere in the box (`false`: the right
    /// answer is "not verified", reached without spending the budget).
    reachable: bool,
}

#[derive(Clone, Copy, PartialEq)]
enum Noise {
    Gaussian,
    /// With probability 0.3 the run lands in the upper mode: the draw is
    /// sd·(0.566 z + 1.8 m − 0.54) with m ∈ {0, 1}: mean 0, sd 1.0, two modes 3.2 of
    /// their own sds apart.
    Bimodal,
}

const DEG: f64 = std::f64::consts::PI / 180.0;

/// The study's eq. 12 (coded units of its Box–Behnken region, Table 5).
fn eq12(x: &[f64]) -> Vec<f64> {
    let (a, b, c, d) = (x[0], x[1], x[2], x[3]);
    vec![
        40.362 + 1.102 * a - 1.017 * b + 0.825 * c - 0.985 * d + 0.237 * a * b
            - 1.445 * a * c
            - 0.352 * a * d
            + 0.640 * b * c
            + 1.587 * b * d
            + 0.985 * c * d
            + 0.044 * a * a
            + 0.864 * b * b
            + 0.554 * c * c
            - 0.483 * d * d,
    ]
}

/// A curved valley (Rosenbrock-like): the target is met only on a thin band along it.
fn valley(x: &[f64]) -> Vec<f64> {
    let (a, b) = (x[0], x[1]);
    vec![20.0 + 40.0 * (b - a * a).powi(2) + 1.25 * (1.0 - a).powi(2)]
}

/// Five factors of which two carry the response (and a third a little): the calibrator
/// must find the few that matter without a screen.
fn sparse(x: &[f64]) -> Vec<f64> {
    vec![30.0 + 3.0 * x[1] - 2.0 * x[3] + 1.0 * x[1] * x[3] + 0.3 * x[0]]
}

/// Eleven factors as in a real screening: three carry the response (with an interaction
/// and a curvature), three more a little, five nothing.
fn wide(x: &[f64]) -> Vec<f64> {
    vec![
        38.0 + 2.0 * x[0] - 1.5 * x[3] + 1.2 * x[7] + 0.6 * x[0] * x[7] - 0.5 * x[3] * x[3]
            + 0.15 * x[1]
            - 0.1 * x[5]
            + 0.08 * x[9],
    ]
}

/// A smooth response whose run-to-run scatter is bimodal (see [`Noise::Bimodal`]).
fn bimodal(x: &[f64]) -> Vec<f64> {
    vec![7.0 + 1.2 * x[0] + 0.6 * x[1] - 0.4 * x[0] * x[0]]
}

/// Two responses of three factors, two targets: a curve of solutions.
fn two(x: &[f64]) -> Vec<f64> {
    let (a, b, c) = (x[0], x[1], x[2]);
    vec![
        35.0 + 4.0 * a - 2.0 * b + 1.5 * a * c,
        1500.0 + 80.0 * b + 60.0 * c - 30.0 * a * a,
    ]
}

const CASES: [Case; 8] = [
    Case {
        name: "eq12",
        what: "the study's eq. 12 over its Box–Behnken region, noise sd 0.45° (its pure error)",
        params: &[
            ("x1", 0.38, 0.54),
            ("x4", 0.2, 0.4),
            ("x8", 0.24, 0.52),
            ("x11", 0.26, 0.38),
        ],
        responses: &[("angle", "repose_angle(on plate)", "41.27 deg", 0.45, DEG)],
        tolerance_percent: 1.13,
        truth: eq12,
        noise: Noise::Gaussian,
        reachable: true,
    },
    Case {
        name: "valley",
        what: "a narrow curved valley in two factors, noise sd 0.2°",
        params: &[("a", 0.0, 1.0), ("b", 0.0, 1.0)],
        responses: &[("angle", "repose_angle(on plate)", "22 deg", 0.2, DEG)],
        tolerance_percent: 2.0,
        truth: valley,
        noise: Noise::Gaussian,
        reachable: true,
    },
    Case {
        name: "two",
        what: "two responses (angle, bulk density) of three factors, two targets",
        params: &[("a", 0.2, 0.8), ("b", 0.2, 0.8), ("c", 0.2, 0.8)],
        responses: &[
            ("angle", "repose_angle(on plate)", "36.5 deg", 0.5, DEG),
            ("density", "bulk_density(body cup)", "1540 kg/m3", 8.0, 1.0),
        ],
        tolerance_percent: 2.0,
        truth: two,
        noise: Noise::Gaussian,
        reachable: true,
    },
    Case {
        name: "sparse",
        what: "five factors, two of which carry the response, noise sd 0.3°",
        params: &[
            ("a", 0.1, 0.9),
            ("b", 0.1, 0.9),
            ("c", 0.1, 0.9),
            ("d", 0.1, 0.9),
            ("e", 0.1, 0.9),
        ],
        responses: &[("angle", "repose_angle(on plate)", "33.2 deg", 0.3, DEG)],
        tolerance_percent: 2.0,
        truth: sparse,
        noise: Noise::Gaussian,
        reachable: true,
    },
    Case {
        name: "wide",
        what: "eleven factors, three of which carry the response (three more a little), noise sd 0.45°",
        params: &[
            ("p1", 0.1, 0.9),
            ("p2", 0.1, 0.9),
            ("p3", 0.1, 0.9),
            ("p4", 0.1, 0.9),
            ("p5", 0.1, 0.9),
            ("p6", 0.1, 0.9),
            ("p7", 0.1, 0.9),
            ("p8", 0.1, 0.9),
            ("p9", 0.1, 0.9),
            ("p10", 0.1, 0.9),
            ("p11", 0.1, 0.9),
        ],
        responses: &[("angle", "repose_angle(on plate)", "39.5 deg", 0.45, DEG)],
        tolerance_percent: 2.0,
        truth: wide,
        noise: Noise::Gaussian,
        reachable: true,
    },
    Case {
        name: "bimodal",
        what: "a heap height whose scatter is bimodal (30 % of runs in the upper mode), sd 0.35 mm",
        params: &[("a", 0.2, 0.8), ("b", 0.2, 0.8)],
        responses: &[("height", "pile_height(on plate)", "7.6 mm", 0.35, 1e-3)],
        tolerance_percent: 4.0,
        truth: bimodal,
        noise: Noise::Bimodal,
        reachable: true,
    },
    Case {
        name: "unreachable",
        what: "the study's eq. 12 with a target of 51°, above its largest value in the box (48.4°)",
        params: &[
            ("x1", 0.38, 0.54),
            ("x4", 0.2, 0.4),
            ("x8", 0.24, 0.52),
            ("x11", 0.26, 0.38),
        ],
        responses: &[("angle", "repose_angle(on plate)", "51 deg", 0.45, DEG)],
        tolerance_percent: 1.13,
        truth: eq12,
        noise: Noise::Gaussian,
        reachable: false,
    },
    Case {
        name: "inconsistent",
        what: "two's responses with targets each reachable alone but not together (angle 40.5° allows a density of at most 1562 kg/m³; 1620 asked)",
        params: &[("a", 0.2, 0.8), ("b", 0.2, 0.8), ("c", 0.2, 0.8)],
        responses: &[
            ("angle", "repose_angle(on plate)", "40.5 deg", 0.5, DEG),
            ("density", "bulk_density(body cup)", "1620 kg/m3", 8.0, 1.0),
        ],
        tolerance_percent: 2.0,
        truth: two,
        noise: Noise::Gaussian,
        reachable: false,
    },
];

const CASE_NAMES: [&str; 8] = [
    "eq12",
    "valley",
    "two",
    "sparse",
    "wide",
    "bimodal",
    "unreachable",
    "inconsistent",
];

fn coded(case: &Case, natural: &[f64]) -> Vec<f64> {
    case.params
        .iter()
        .zip(natural)
        .map(|((_, lo, hi), v)| (2.0 * v - lo - hi) / (hi - lo))
        .collect()
}

/// `calib synth`: one noisy run of a case, responses in SI as JSON.
pub fn synth(args: &SynthArgs) -> ExitCode {
    let Some(case) = CASES.iter().find(|c| c.name == args.case) else {
        eprintln!("error: unknown case `{}`", args.case);
        return ExitCode::from(2);
    };
    let mut natural = Vec::new();
    for (name, _, _) in case.params {
        let v = args.values.iter().find_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            (k == *name).then(|| v.parse::<f64>().ok()).flatten()
        });
        match v {
            Some(v) => natural.push(v),
            None => {
                eprintln!("error: no value for `{name}` (give {name}=VALUE)");
                return ExitCode::from(2);
            }
        }
    }
    let y = (case.truth)(&coded(case, &natural));
    // A simulator's scatter is a chaotic function of the seed and the parameters alike:
    // the same seed at another point gives independent noise.
    let key = natural
        .iter()
        .fold(args.seed, |h, v| crate::rng::mix(h, v.to_bits()));
    let mut rng = crate::rng::SplitMix64::new(crate::rng::mix(key, 0x5157));
    let fields: Vec<String> = case
        .responses
        .iter()
        .zip(&y)
        .map(|((name, _, _, sd, si), v)| {
            let z = crate::calibrate::normal(&mut rng);
            let e = match case.noise {
                Noise::Gaussian => z,
                Noise::Bimodal => {
                    let upper = f64::from(u8::from(rng.next_f64() < 0.3));
                    0.566 * z + 1.8 * upper - 0.54
                }
            };
            let noisy = (v + sd * e) * si;
            format!("\"{name}\": {noisy:e}")
        })
        .collect();
    println!("{{{}}}", fields.join(", "));
    ExitCode::SUCCESS
}

fn spec_text(case: &Case, method: &str, seed: u64, exe: &str) -> String {
    let mut s = format!("study \"bench {} {method}\" {{ seed {seed} }}\n", case.name);
    s.push_str("material m { density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }\n");
    s.push_str("particle p { material m  shape sphere(diameter 1 mm) }\n");
    s.push_str("contact hertz_mindlin\n");
    for (n, lo, hi) in case.params {
        s.push_str(&format!("parameter {n} \"{n}\" in {lo} .. {hi}\n"));
    }
    // the parameters must enter the spec's physics to be parameters of a run
    let names: Vec<&str> = case.params.iter().map(|p| p.0).collect();
    s.push_str(&format!(
        "interaction m ~ m {{ restitution 0.5  static_friction {} }}\n",
        names[0]
    ));
    let args: Vec<String> = names.iter().map(|n| format!("{n}={{{n}}}")).collect();
    s.push_str("test t {\n");
    s.push_str("  body plate cylinder(diameter 80 mm, height 2 mm) { material m }\n");
    s.push_str("  body cup cylinder(diameter 40 mm, height 40 mm) { material m }\n");
    s.push_str("  factory f { region cup.top  feed p(mass 1 g, rate 1 g/s) }\n");
    s.push_str("  run { end 1 s }\n");
    for (name, resp, _, _, _) in case.responses {
        s.push_str(&format!("  response {name} = {resp}\n"));
    }
    s.push_str(&format!(
        "  backend external(command \"{exe} synth {} --seed {{seed}} {}\")\n}}\n",
        case.name,
        args.join(" ")
    ));
    for (name, _, value, _, _) in case.responses {
        s.push_str(&format!("measure t.{name} = {value}\n"));
    }
    let tol = case.tolerance_percent;
    let goals: Vec<String> = case
        .responses
        .iter()
        .map(|r| format!("t.{}", r.0))
        .collect();
    match method {
        "calibrate" => s.push_str(&format!(
            "design {{\n  calibrate bayesian(budget 40)\n  verify replicates(3, tolerance {tol} %)\n}}\n"
        )),
        // a Plackett–Burman screen of the smallest size for the factors, then the
        // calibration over the significant ones
        "screened" => {
            let runs = (case.params.len() / 4 + 1) * 4;
            s.push_str(&format!(
                "design {{\n  screen plackett_burman(runs {runs}, centers 1, alpha 0.05)\n  calibrate bayesian(budget 40)\n  verify replicates(3, tolerance {tol} %)\n}}\n"
            ))
        }
        _ => {
            let surface = if case.params.len() >= 3 {
                "box_behnken(centers 5)"
            } else {
                "central_composite(centers 5)"
            };
            s.push_str(&format!(
                "design {{\n  surface {surface}\n  optimise target({})\n  verify replicates(3, tolerance {tol} %, budget 25)\n}}\n",
                goals.join(", ")
            ))
        }
    }
    s
}

struct Outcome {
    sims: usize,
    verified: bool,
    /// Relative error (%) of the truth at the final point, worst over the responses.
    truth_error: f64,
    /// A calibration stopped before its budget: no point was plausible.
    gave_up: bool,
}

fn run_one(
    case: &Case,
    method: &str,
    seed: u64,
    dir: &std::path::Path,
    jobs: usize,
) -> Result<Outcome, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let text = spec_text(case, method, seed, &exe.display().to_string());
    let path = dir.join(format!("{}_{method}_{seed}.calib", case.name));
    std::fs::write(&path, &text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    let (spec, _) = load(&path, &Default::default())
        .map_err(|_| format!("the generated spec {} does not check", path.display()))?;
    let store = MemoryStore::default();
    let c = campaign::run(
        &spec,
        &Options {
            fidelity: spec.study.fidelity.clone(),
            jobs,
        },
        &store,
        &Default::default(),
        &|_| {},
    )?;
    let mut hashes: Vec<&str> = c.runs.iter().map(|r| r.hash.as_str()).collect();
    hashes.sort();
    hashes.dedup();
    // the final point: the last verification's (or calibration's) factors
    let point = c.stages.iter().rev().find_map(|s| match s {
        StageResult::Calibrate(k) => Some(k.point.clone()),
        StageResult::Verify { factors, .. } => Some(factors.clone()),
        _ => None,
    });
    let truth_error = point.map_or(f64::INFINITY, |p| {
        let nat: Vec<f64> = case
            .params
            .iter()
            .map(|(n, lo, hi)| p.get(*n).copied().unwrap_or(0.5 * (lo + hi)))
            .collect();
        let y = (case.truth)(&coded(case, &nat));
        case.responses
            .iter()
            .zip(&y)
            .map(|((_, _, value, _, _), v)| {
                let t: f64 = value
                    .split_whitespace()
                    .next()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(f64::NAN);
                100.0 * (v - t).abs() / t.abs()
            })
            .fold(0.0, f64::max)
    });
    let gave_up = c.stages.iter().any(|s| match s {
        StageResult::Calibrate(k) => k.gave_up,
        _ => false,
    });
    Ok(Outcome {
        gave_up,
        sims: hashes.len(),
        verified: c.verdict.status == "verified",
        truth_error,
    })
}

fn median(v: &mut [usize]) -> f64 {
    v.sort_unstable();
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2] as f64
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2]) as f64
    }
}

pub fn run(args: &Args) -> ExitCode {
    let pick = |list: &str, all: &[&str]| -> Vec<String> {
        if list == "all" {
            all.iter().map(|s| s.to_string()).collect()
        } else {
            list.split(',').map(|s| s.trim().to_string()).collect()
        }
    };
    let cases = pick(&args.cases, &CASE_NAMES);
    const METHODS: [&str; 3] = ["calibrate", "screened", "classic"];
    let methods = pick(&args.methods, &METHODS);
    let dir = args.dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("calib-bench-calibrate-{}", std::process::id()))
    });
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("error: cannot create {}: {e}", dir.display());
        return ExitCode::from(2);
    }
    println!(
        "| case | method | seeds | verified | right | median sims | worst sims | worst truth error (%) |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    for name in &cases {
        let Some(case) = CASES.iter().find(|c| c.name == name) else {
            eprintln!("error: unknown case `{name}` ({})", CASE_NAMES.join(", "));
            return ExitCode::from(2);
        };
        for m in &methods {
            if !METHODS.contains(&m.as_str()) {
                eprintln!("error: unknown method `{m}` ({})", METHODS.join(", "));
                return ExitCode::from(2);
            }
            let mut sims = Vec::new();
            let (mut ok, mut right, mut worst_truth) = (0, 0, 0.0f64);
            for seed in 1..=args.seeds {
                match run_one(case, m, seed, &dir, args.jobs.max(1)) {
                    Ok(o) => {
                        eprintln!(
                            "  {name} {m} seed {seed}: {} simulations, {}, truth {:.2} % off",
                            o.sims,
                            match (o.verified, o.gave_up) {
                                (true, _) => "verified",
                                (false, true) => "NOT verified (stopped early: out of reach)",
                                (false, false) => "NOT verified",
                            },
                            o.truth_error
                        );
                        sims.push(o.sims);
                        ok += usize::from(o.verified);
                        // verified where the targets can be met, not where they cannot
                        right += usize::from(o.verified == case.reachable);
                        worst_truth = worst_truth.max(o.truth_error);
                    }
                    Err(e) => {
                        eprintln!("error: {name} {m} seed {seed}: {e}");
                        return ExitCode::from(1);
                    }
                }
            }
            let worst = sims.iter().copied().max().unwrap_or(0);
            println!(
                "| {name} | {m} | {} | {ok} | {right} | {} | {worst} | {:.2} |",
                args.seeds,
                median(&mut sims),
                worst_truth
            );
        }
        eprintln!("{name}: {}", case.what);
    }
    ExitCode::SUCCESS
}
