//! A run keeps every response it could measure (#19.4): each failure is recorded with its
//! reason, `calib sim --dump` still writes the final state, and a campaign treats a
//! missing response as a failed design point (its reason in the rows and the stop
//! reason), retried with a derived seed when the study allows. Also the ends of #15:
//! a run that ends at its maximum unsettled is flagged, `end converged(...)` ends a run
//! when its response has stopped changing, `sink` removes what falls, and
//! `calib sim --condition` takes any value of the condition's dimension.

use calib::check::{check, NoFiles, Spec};
use calib::dem::end::Ended;
use calib::run::campaign::{self, Options};
use calib::run::execute::{Batch, Executor, Job, LocalPool};
use calib::run::store::{MemoryStore, Outcome, RunRecord};
use calib::run::{self, builtin};
use std::path::PathBuf;
use std::process::Command;

/// About thirty 2 mm beads dropped onto a 20 mm plate (0.1 s of pouring): a heap far too
/// small for a repose angle, but with a height and a mass. `END` is the run's end.
fn heap(end: &str, extra: &str) -> String {
    format!(
        r#"study "tiny heap" {{ seed 1 }}
material glass {{ density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }}
particle bead {{ material glass  shape sphere(diameter 2 mm) }}
contact hertz_mindlin + rolling(constant_torque)
interaction glass ~ glass {{ restitution 0.3  static_friction 0.5  rolling_friction 0.2 }}
test heap {{
  body plate cylinder(diameter 20 mm, height 2 mm) {{ material glass  at (0, 0, zone) }}
  body table plane() {{ material glass  at (0, 0, -30) mm }}
  factory fill {{
    region box(min (-3, -3, 6) mm, max (3, 3, 16) mm)
    feed bead(mass 0.3 g, rate 3 g/s)
  }}
  condition zone in [0 mm, 1 mm]
  run {{ timestep 20 %  end {end}  {extra} }}
  response height = pile_height(on plate)
  response angle = repose_angle(on plate)
  response mass = mass_in(body plate)
}}
"#
    )
}

fn spec(text: &str) -> Spec {
    let (s, d) = check(text, &NoFiles);
    s.unwrap_or_else(|| panic!("{d:?}"))
}

fn run_heap(end: &str, extra: &str) -> builtin::RunOutput {
    let spec = spec(&heap(end, extra));
    let req = run::request(&spec, "heap", &[], &[], 1, "full").expect("request");
    builtin::run(&spec, &req, &Default::default(), 1).expect("the run itself succeeds")
}

#[test]
fn a_response_failing_alone_keeps_the_others() {
    let out = run_heap("settled(max 1 s)", "");
    let why = out.failed.get("angle").expect("the repose angle fails");
    assert!(why.contains("too small"), "{why}");
    let h = out.responses["height"];
    assert!(h > 1e-3 && h < 20e-3, "pile height {h} m");
    let m = out.responses["mass"];
    assert!(m > 0.0 && m <= 0.3e-3 * 1.01, "mass {m} kg");
    assert!(!out.responses.contains_key("angle"));
    assert_eq!(out.ended, Ended::Settled, "{} s", out.simulated_s);
}

#[test]
fn a_pile_missing_because_the_funnel_jammed_says_so() {
    // A funnel whose outlet (3 mm) is 1.5 bead diameters: the beads arch above it.
    let text = heap("settled(max 1 s)", "").replace(
        "  factory fill",
        "  body funnel cone(top 16 mm, bottom 3 mm, height 8 mm) { material glass  at (0, 0, 6) mm }\n  factory fill",
    );
    let spec = spec(&text);
    let req = run::request(&spec, "heap", &[], &[], 1, "full").expect("request");
    let out = builtin::run(&spec, &req, &Default::default(), 1).expect("the run succeeds");
    assert_eq!(out.ended, Ended::Settled, "{} s", out.simulated_s);
    let why = &out.failed["angle"];
    assert!(
        why.contains("are still in funnel `funnel`, at rest: its outlet jammed"),
        "{why}"
    );
}

#[test]
fn a_run_that_ends_at_its_maximum_unsettled_is_flagged() {
    // The pour lasts 0.1 s; the run stops at 0.15 s with grains still moving.
    let out = run_heap("settled(max 0.15 s)", "");
    assert_eq!(out.ended, Ended::Unsettled);
}

#[test]
fn a_run_converges_on_its_response() {
    let out = run_heap("converged(height, within 0.5 mm, over 0.1 s, max 2 s)", "");
    assert_eq!(out.ended, Ended::Converged);
    assert!(
        out.simulated_s > 0.2 && out.simulated_s < 1.0,
        "converged at {} s (pour over at 0.1 s, then 0.1 s of a steady height)",
        out.simulated_s
    );
}

#[test]
fn a_sink_in_the_run_block_removes_what_falls_off_the_plate() {
    // Settled over every particle: a grain rolling off the plate falls 30 mm onto the
    // table; with a sink just below the plate it is removed instead.
    let with = run_heap("settled(on all, max 1 s)", "sink -1 mm");
    let without = run_heap("settled(on all, max 1 s)", "");
    assert_eq!(
        with.particles + with.removed,
        without.particles,
        "every particle either stayed or went into the sink"
    );
    assert_eq!(with.ended, Ended::Settled);
}

/// Computes on the local pool, then drops response `y` from every first attempt
/// (seeds that are not retries) as if it had failed to measure.
struct FirstAttemptsLoseY {
    retry_seeds: Vec<u64>,
}

impl Executor for FirstAttemptsLoseY {
    fn run(&self, batch: &Batch, jobs: &[Job]) -> Result<Vec<RunRecord>, String> {
        let mut records = LocalPool::new(1).run(batch, jobs)?;
        for r in &mut records {
            if self.retry_seeds.contains(&r.request.seed) {
                continue;
            }
            if let Outcome::Ok {
                responses, failed, ..
            } = &mut r.outcome
            {
                responses.retain(|(n, _)| n != "y");
                failed.push(("y".into(), "no pile flank found: staged".into()));
            }
            batch.store.put(r)?;
        }
        Ok(records)
    }
}

fn external(retries: u32) -> Spec {
    spec(&format!(
        r#"study "fails alone" {{ seed 3  retries {retries} }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.2 .. 0.8
parameter b "b" in 0.2 .. 0.8
interaction default {{ restitution 0.5  static_friction a  rolling_friction b }}
test t {{
  body floor plane() {{ material m }}
  factory f {{ region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }}
  run {{ end 1 s }}
  response y = kinetic_energy()
  backend external(command "awk 'BEGIN {{ print \"{{\\\"y\\\": \" 1 + {{a}} + {{b}}*{{b}} \"}}\" }}'")
}}
measure t.y = 1.6 J
design {{
  surface central_composite(centers 1)
  optimise target(t.y)
}}
"#
    ))
}

fn campaign_on(spec: &Spec, ex: &dyn Executor) -> campaign::Campaign {
    let opts = Options {
        fidelity: "full".into(),
        jobs: 1,
    };
    campaign::run_on(
        spec,
        &opts,
        &MemoryStore::default(),
        &Default::default(),
        ex,
        &|_| {},
    )
    .expect("campaign")
}

#[test]
fn a_missing_response_fails_its_design_point_with_the_reason() {
    let spec = external(0);
    let c = campaign_on(
        &spec,
        &FirstAttemptsLoseY {
            retry_seeds: Vec::new(),
        },
    );
    let why = c.stopped.clone().expect("the stage stops");
    assert!(
        why.contains("response `y`: no pile flank found: staged"),
        "{why}"
    );
    assert!(c.stages.is_empty(), "no fit saw the missing response");
    assert!(c
        .runs
        .iter()
        .all(|r| r.status.starts_with("failed: response `y`")));
    let csv = calib::report::runs_csv(&c, &Default::default());
    assert!(csv.contains("failed: response `y`"), "{csv}");
}

#[test]
fn a_missing_response_is_retried_with_a_derived_seed() {
    let spec = external(1);
    let retry_seeds = (0..4)
        .map(|rep| calib::run::execute::retry_seed(calib::plan::run_seed(3, rep), 1))
        .collect();
    let c = campaign_on(&spec, &FirstAttemptsLoseY { retry_seeds });
    assert_eq!(c.stopped, None, "every point measured on its retry");
    assert!(!c.runs.is_empty());
    for r in &c.runs {
        assert!(
            r.status.starts_with("retried: response `y`"),
            "{}",
            r.status
        );
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("calib-fail-alone-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

fn calib(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_calib"))
        .args(args)
        .output()
        .expect("calib runs")
}

#[test]
fn sim_prints_what_it_measured_and_dumps_even_when_a_response_fails() {
    let dir = scratch("dump");
    let file = dir.join("heap.calib");
    std::fs::write(&file, heap("settled(max 1 s)", "")).expect("write spec");
    let dump = dir.join("vtk");
    let out = calib(&[
        "sim",
        file.to_str().expect("utf-8"),
        "--dump",
        dump.to_str().expect("utf-8"),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(stdout.contains("height = "), "{stdout}");
    assert!(stdout.contains("angle: failed: "), "{stdout}");
    assert!(
        stderr.contains("1 of 3 response(s) could not be measured"),
        "{stderr}"
    );
    assert!(
        dump.join("heap_final.vtp").is_file(),
        "the final state was dumped"
    );
    assert!(dump.join("heap.pvd").is_file());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn sim_takes_any_condition_value_of_its_dimension() {
    let dir = scratch("condition");
    let file = dir.join("heap.calib");
    std::fs::write(&file, heap("0.01 s", "")).expect("write spec");
    let f = file.to_str().expect("utf-8");
    // Not a declared value, and a bare number in the unit of the declared ones (mm).
    let ok = calib(&["sim", f, "--condition", "zone=0.5"]);
    let stderr = String::from_utf8_lossy(&ok.stderr);
    assert!(
        stderr.contains("note: zone = 0.5 is not one of its declared values (0 mm, 1 mm)"),
        "{stderr}"
    );
    // The run itself measures too little at 10 ms; what matters is that it ran.
    assert!(stderr.contains("running heap"), "{stderr}");
    let bad = calib(&["sim", f, "--condition", "zone=24deg"]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(1));
    assert!(
        stderr.contains(
            "expected a length, not an angle (`zone` is a length; declared values: 0 mm, 1 mm)"
        ),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
