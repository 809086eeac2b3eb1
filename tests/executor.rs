//! Executors and retries: a run that fails is retried with a seed derived from its own
//! (the same on any thread count and any executor), reported as retried, and never
//! reaches a fit; an executor only ever sees the runs the store lacks.

use calib::check::{check, Files};
use calib::run::campaign::{self, Options};
use calib::run::execute::{retry_seed, Batch, Executor, Job, LocalPool};
use calib::run::store::{MemoryStore, RunRecord};
use std::sync::Mutex;

struct NoFiles;
impl Files for NoFiles {
    fn exists(&self, _: &str) -> bool {
        false
    }
    fn read(&self, _: &str) -> Option<String> {
        None
    }
}

/// An external "simulator" that fails (exit 1) for about one parameter point and seed in
/// four: which ones is fixed by a checksum of the point and the seed.
fn flaky(retries: u32) -> calib::check::Spec {
    let text = format!(
        r#"study "flaky" {{ seed 3  retries {retries} }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.2 .. 0.8
parameter b "b" in 0.2 .. 0.8
parameter c "c" in 0.2 .. 0.8
interaction m ~ m {{ restitution 0.5  static_friction a  rolling_friction 0 }}
interaction default {{ restitution c  static_friction b }}
test t {{
  body floor plane() {{ material m }}
  factory f {{ region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }}
  run {{ end 1 s }}
  response y = kinetic_energy()
  backend external(command "h=$(echo {{a}} {{b}} {{c}} {{seed}} | cksum | cut -d' ' -f1); if [ $((h % 4)) = 0 ]; then echo flaked >&2; exit 1; fi; awk 'BEGIN {{ print \"{{\\\"y\\\": \" 1 + {{a}} + 2*{{b}}*{{b}} - {{c}} + 0.3*{{a}}*{{c}} \"}}\" }}'")
}}
measure t.y = 2.1 J
design {{
  surface box_behnken(centers 3)
  optimise target(t.y)
}}
"#
    );
    let (spec, d) = check(&text, &NoFiles);
    spec.unwrap_or_else(|| panic!("{d:?}"))
}

fn opts(jobs: usize) -> Options {
    Options {
        fidelity: "full".into(),
        jobs,
    }
}

fn report(c: &campaign::Campaign) -> String {
    let p = calib::report::Provenance {
        calib_version: "test".into(),
        engine_version: c.engine.clone(),
        spec_file: "flaky.calib".into(),
        spec_hash: "0".into(),
        study: "flaky".into(),
        seed: 3,
        fidelity: "full".into(),
        git_commit: None,
    };
    calib::report::json(c, &p).expect("json")
}

#[test]
fn without_retries_a_failed_run_stops_the_stage_with_its_reason() {
    let c = campaign::run(
        &flaky(0),
        &opts(2),
        &MemoryStore::default(),
        &Default::default(),
        &|_| {},
    )
    .expect("campaign");
    let why = c
        .stopped
        .expect("a run of this spec fails for its first seed");
    assert!(
        why.contains("flaked"),
        "the reason carries the command's error: {why}"
    );
    assert!(c.stages.is_empty(), "no fit saw the failed run");
}

#[test]
fn a_failed_run_is_retried_with_a_derived_seed_on_any_thread_count() {
    let spec = flaky(1);
    let mut reports = Vec::new();
    for jobs in [1, 2] {
        let c = campaign::run(
            &spec,
            &opts(jobs),
            &MemoryStore::default(),
            &Default::default(),
            &|_| {},
        )
        .expect("campaign");
        assert_eq!(c.stopped, None, "every failed run succeeds on its retry");
        let retried: Vec<_> = c
            .runs
            .iter()
            .filter(|r| r.status.starts_with("retried: "))
            .collect();
        assert!(!retried.is_empty(), "the design has runs that fail first");
        for r in &retried {
            assert!(r.status.contains("flaked"), "{}", r.status);
            // The first seed of a point is plan::run_seed(study seed, replicate); the retry's
            // is derived from it.
            let first = (0..3)
                .map(|rep| calib::plan::run_seed(3, rep))
                .find(|s| retry_seed(*s, 1) == r.seed);
            assert!(
                first.is_some(),
                "seed {} is the retry of a replicate seed",
                r.seed
            );
        }
        reports.push(report(&c));
    }
    assert_eq!(
        reports[0], reports[1],
        "retries do not depend on the thread count"
    );
}

/// Records what it was asked to compute, then computes it on the local pool.
struct Counting(Mutex<Vec<String>>);
impl Executor for Counting {
    fn run(&self, batch: &Batch, jobs: &[Job]) -> Result<Vec<RunRecord>, String> {
        self.0
            .lock()
            .expect("lock")
            .extend(jobs.iter().map(|j| j.hash.clone()));
        LocalPool { workers: 2 }.run(batch, jobs)
    }
}

#[test]
fn an_executor_sees_only_what_the_store_lacks_and_the_report_does_not_depend_on_it() {
    let spec = flaky(1);
    let store = MemoryStore::default();
    let first = Counting(Mutex::default());
    let a = campaign::run_on(
        &spec,
        &opts(1),
        &store,
        &Default::default(),
        &first,
        &|_| {},
    )
    .expect("campaign");
    let asked = first.0.lock().expect("lock").clone();
    let mut unique = asked.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(asked.len(), unique.len(), "no run computed twice");
    let again = Counting(Mutex::default());
    let b = campaign::run_on(
        &spec,
        &opts(1),
        &store,
        &Default::default(),
        &again,
        &|_| {},
    )
    .expect("campaign");
    // The second campaign recomputes only the first attempts that failed (a failure may
    // be the environment's); their retries come from the store.
    let failed_first = a
        .runs
        .iter()
        .filter(|r| r.status.starts_with("retried"))
        .count();
    assert_eq!(again.0.lock().expect("lock").len(), failed_first);
    assert_eq!(report(&a), report(&b));
    let local = campaign::run(
        &spec,
        &opts(2),
        &MemoryStore::default(),
        &Default::default(),
        &|_| {},
    )
    .expect("campaign");
    assert_eq!(
        report(&a),
        report(&local),
        "the executor does not show in the report"
    );
}
