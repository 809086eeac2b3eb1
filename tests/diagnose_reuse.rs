//! A candidate's refit does not simulate again what is already known: the replicate runs
//! of its start, when its start is the re-calibrated model at the same point
//! (`recalibrate::Warm::start_runs`), are taken as they are, and the refit is the same,
//! bit for bit, as the one that simulates them. The simulator is a synthetic one through
//! `backend external(...)` (awk, seeded by the run's seed): y = 10·a·(1 + 0.1·c) with
//! normal scatter (CV 5 %) at four conditions; measured at a = 1.2, started at a = 1.

use calib::check::check;
use calib::diagnose::compare;
use calib::diagnose::recalibrate::{self, Calibrator, Warm};
use calib::diagnose::Sim;
use calib::run::builtin::Meshes;
use calib::run::store::MemoryStore;
use indexmap::IndexMap;

const AWK: &str = "awk 'BEGIN { srand(({seed} % 1000003) + 7919 * {c}); u = rand(); v = rand(); g = sqrt(-2 * log(u + 1e-300)) * cos(6.283185307 * v); printf \"{\\\"y\\\": %.9g}\", 10 * {a} * (1 + 0.1 * {c}) * (1 + 0.05 * g) }'";

fn spec() -> calib::check::Spec {
    let mut measures = String::new();
    for c in [1.0, 2.0, 3.0, 4.0] {
        let m = 12.0 * (1.0 + 0.1 * c);
        measures.push_str(&format!(
            "measure t.y at (c {c}) = {m} J ± {} J (n 8)\n",
            0.05 * m
        ));
    }
    let text = format!(
        r#"study "reuse" {{ seed 5 }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.5 .. 1.5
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
    );
    let (spec, d) = check(&text, &calib::cli::check::DiskFiles { root: ".".into() });
    spec.unwrap_or_else(|| panic!("{d:?}"))
}

/// Two workers, three replicates (up to twelve), no progress output.
fn sim<'a>(store: &'a MemoryStore, meshes: &'a Meshes) -> Sim<'a> {
    Sim {
        store,
        meshes,
        workers: 2,
        fidelity: "full".into(),
        replicates: 3,
        max_replicates: 12,
        progress: &|_| {},
        computed: Default::default(),
    }
}

/// The refit from a = 1 on a fresh store, given the start's plan means and (or not) its
/// three replicate runs; returns the refit and the simulations it computed.
fn refit(
    spec: &calib::check::Spec,
    warm: &Warm,
    noise: &[compare::Noise],
) -> (recalibrate::Refit, usize) {
    let store = MemoryStore::default();
    let meshes = Meshes::default();
    let sim = sim(&store, &meshes);
    let mut start = IndexMap::new();
    start.insert("a".to_string(), 1.0);
    let search = Calibrator::for_parameters(1, 2, spec.study.seed, 3);
    let r = recalibrate::refit(
        spec,
        &start,
        &["a".to_string()],
        &sim,
        &search,
        "refit",
        Some(noise),
        recalibrate::Extra {
            knob: None,
            warm: Some(warm),
        },
    )
    .unwrap();
    (r, sim.computed.total())
}

#[test]
fn the_start_runs_already_made_are_not_simulated_again() {
    let spec = spec();
    // the start's plan and its replicate runs, made beforehand on a store of their own
    let store = MemoryStore::default();
    let meshes = Meshes::default();
    let sim = sim(&store, &meshes);
    let mut start = IndexMap::new();
    start.insert("a".to_string(), 1.0);
    let sims = compare::simulate(&spec, &start, &sim, "start").unwrap();
    let noise = compare::sigmas(&spec, &sims);
    let runs: Vec<Vec<f64>> = compare::run_points(
        &spec,
        &(0..3).map(|k| (start.clone(), k)).collect::<Vec<_>>(),
        &sim,
        "start",
    )
    .unwrap();
    assert_eq!(
        sim.computed.total(),
        12,
        "the start's plan: 3 runs × 4 conditions"
    );
    let cold = Warm {
        runs: Vec::new(),
        start: Some(sims.clone()),
        start_runs: Vec::new(),
    };
    let reused = Warm {
        start_runs: runs,
        ..cold.clone()
    };
    let (a, computed_a) = refit(&spec, &cold, &noise);
    let (b, computed_b) = refit(&spec, &reused, &noise);
    // the same refit, bit for bit: the runs taken are the runs it would have made
    assert_eq!(a.best, b.best);
    assert_eq!(a.convergence, b.convergence);
    assert_eq!(a.evaluated, b.evaluated);
    assert_eq!(a.runs, b.runs, "the same runs asked for");
    // and the start's three replicates of four conditions not simulated again
    assert_eq!(computed_a - computed_b, 12, "{computed_a} vs {computed_b}");
    // the fit moved towards the measured a = 1.2 (not a refit that did nothing)
    assert!(
        a.best.chi2 < a.start.chi2,
        "{} → {}",
        a.start.chi2,
        a.best.chi2
    );
}
