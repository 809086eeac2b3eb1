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
        LocalPool::new(2).run(batch, jobs)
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

/// Issue 18: a run's hash is computed from its lowered scene, so a change to any field of
/// the scene changes it. Checked field by field on the scene's identity text (every
/// field of every part of the pour's scene, each nudged by one part in 10⁹ or flipped),
/// and end to end on spec edits the request does not carry (a material, a particle size,
/// a fixed interaction coefficient, the contact model, a body's size, a feed).
#[test]
fn a_change_to_any_scene_field_changes_the_run_hash() {
    use calib::dem::{self, Scene};
    use calib::run::{self, builtin, store};
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/pour_small.calib"),
    )
    .expect("example");
    let spec_of = |t: &str| {
        let (spec, d) = check(t, &NoFiles);
        spec.unwrap_or_else(|| panic!("{d:?}"))
    };
    let spec = spec_of(&text);
    let req = run::request(&spec, "pour", &[], &[], 1, "full").expect("request");
    let scene = builtin::identity_scene(&spec, &req).expect("lowered");
    let base = store::scene_identity(&scene);
    type Edit = fn(&mut Scene);
    let edits: Vec<(&str, Edit)> = vec![
        ("gravity", |s| s.gravity[2] *= 1.0 + 1e-9),
        ("material name", |s| s.materials[0].name.push('x')),
        ("density", |s| s.materials[0].density *= 1.0 + 1e-9),
        ("poisson", |s| s.materials[1].poisson *= 1.0 + 1e-9),
        ("shear modulus", |s| {
            s.materials[0].shear_modulus *= 1.0 + 1e-9
        }),
        ("interaction pair", |s| s.interactions[1].b = 0),
        ("restitution", |s| {
            s.interactions[0].restitution *= 1.0 + 1e-9
        }),
        ("static friction", |s| {
            s.interactions[1].static_friction *= 1.0 + 1e-9
        }),
        ("rolling friction", |s| {
            s.interactions[0].rolling_friction *= 1.0 + 1e-9
        }),
        ("surface energy", |s| {
            s.interactions[0].surface_energy = 1e-9
        }),
        ("rolling model", |s| s.contact.rolling = dem::Rolling::Epsd),
        ("jkr", |s| s.contact.jkr = !s.contact.jkr),
        ("template name", |s| s.templates[0].name.push('x')),
        ("template material", |s| s.templates[0].material = 1),
        ("template shape", |s| {
            s.templates[0].shape = dem::Shape::Sphere {
                radius: 1e-3 * (1.0 + 1e-9),
            }
        }),
        ("wall name", |s| s.walls[0].name.push('x')),
        ("wall position", |s| s.walls[1].position[2] += 1e-9),
        ("wall material", |s| s.walls[2].material = 0),
        ("wall motion", |s| {
            s.walls[1].motion = Some(calib::dem::geometry::Motion {
                velocity: [0.0, 0.0, 1e-9].into(),
                angular_velocity: [0.0; 3].into(),
                pivot: [0.0; 3].into(),
                start: 0.0,
                end: 1.0,
            })
        }),
        ("wall surface", |s| {
            s.walls[1].surface = std::sync::Arc::new(calib::dem::geometry::Plane)
        }),
        ("factory region", |s| match &mut s.factories[0].region {
            dem::Region::Cylinder { radius, .. } => *radius *= 1.0 + 1e-9,
            dem::Region::Box { min, .. } => min[0] += 1e-9,
        }),
        ("feed mass", |s| s.factories[0].items[0].mass *= 1.0 + 1e-9),
        ("feed rate", |s| s.factories[0].items[0].rate = None),
        ("feed classes", |s| {
            s.factories[0].items[0].classes.push((0, 1.0))
        }),
        ("factory velocity", |s| s.factories[0].velocity[2] = -1e-9),
        ("factory orientation", |s| {
            s.factories[0].random_orientation ^= true
        }),
        ("factory start", |s| s.factories[0].start = 1e-9),
        ("factory seed", |s| s.factories[0].seed += 1),
        ("factory attempts", |s| s.factories[0].max_attempts += 1),
        ("time step", |s| {
            s.run.timestep = dem::Timestep::Absolute(1e-6)
        }),
        ("end time", |s| s.run.end_time *= 1.0 + 1e-9),
        ("settle", |s| s.run.settle = None),
        ("grid", |s| s.run.cell_size_radii *= 1.0 + 1e-9),
        ("skin", |s| s.run.skin_radii *= 1.0 + 1e-9),
        ("overlap", |s| s.run.max_overlap_fraction *= 1.0 + 1e-9),
        ("speed", |s| s.run.max_speed *= 1.0 + 1e-9),
        ("blocks", |s| s.run.block_spheres += 1),
        ("particles", |s| {
            s.particles.push(dem::PlacedParticle {
                template: 0,
                position: [0.0; 3],
                orientation: Default::default(),
                velocity: [0.0; 3],
                angular_velocity: [0.0; 3],
            })
        }),
    ];
    for (what, edit) in &edits {
        let mut s = scene.clone();
        edit(&mut s);
        assert_ne!(
            store::scene_identity(&s),
            base,
            "{what} left the identity unchanged"
        );
    }
    // End to end: spec edits that reach the run only through its scene.
    let hash = store::run_hash(&spec, &req, "");
    assert_eq!(
        hash,
        store::run_hash(&spec_of(&text), &req, ""),
        "a hash is reproducible"
    );
    for (from, to) in [
        ("density 2500 kg/m3", "density 2501 kg/m3"),
        ("poisson 0.3 ", "poisson 0.31 "),
        ("diameter 2 mm", "diameter 2.001 mm"),
        ("static_friction 0.5", "static_friction 0.51"),
        (
            "restitution 0.5  static_friction mu",
            "restitution 0.6  static_friction mu",
        ),
        ("+ rolling(constant_torque)", "+ rolling(epsd)"),
        ("diameter 44 mm", "diameter 45 mm"),
        ("mass 21 g", "mass 22 g"),
        ("max 2 s", "max 3 s"),
    ] {
        assert!(text.contains(from), "{from}");
        let edited = spec_of(&text.replacen(from, to, 1));
        let r = run::request(&edited, "pour", &[], &[], 1, "full").expect("request");
        assert_eq!(r, req, "`{to}` leaves the request as it was");
        assert_ne!(store::run_hash(&edited, &r, ""), hash, "`{from}` → `{to}`");
    }
}

/// A mesh body's run is named by its file's bytes, not only its path: the same STL read
/// twice names the same run, one vertex moved by 1 mm under the same name names another,
/// and a run handed bytes other than those it was named by is refused.
#[test]
fn a_changed_mesh_file_under_the_same_path_changes_the_run_hash() {
    use calib::cli::files::{load, load_meshes};
    use calib::run::{self, builtin, store};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let dir = std::env::temp_dir().join(format!("calib-mesh-hash-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("data")).expect("temp dir");
    let spec_path = dir.join("hopper_discharge.calib");
    std::fs::copy(root.join("hopper_discharge.calib"), &spec_path).expect("spec");
    let stl = std::fs::read_to_string(root.join("data/hopper.stl")).expect("stl");
    let named = |text: &str| {
        std::fs::write(dir.join("data/hopper.stl"), text).expect("write stl");
        let (mut spec, _) = load(&spec_path, &Default::default()).expect("checks");
        let meshes = load_meshes(&mut spec, &spec_path).expect("meshes");
        let req =
            run::request(&spec, "discharge", &[], &[], 1, &spec.study.fidelity).expect("request");
        (store::run_hash(&spec, &req, ""), spec, req, meshes)
    };
    let (hash, spec, req, _) = named(&stl);
    assert_eq!(named(&stl).0, hash, "the same bytes name the same run");
    // Move the first vertex's x by 1 (the file's unit is mm: `scale 1 mm`).
    let vertex = stl.find("vertex").expect("a vertex");
    let number = vertex + "vertex".len();
    let rest = stl[number..].trim_start();
    let x_at = stl.len() - rest.len();
    let x_len = rest.find(char::is_whitespace).expect("x");
    let x: f64 = rest[..x_len].parse().expect("x is a number");
    let moved = format!("{}{}{}", &stl[..x_at], x + 1.0, &stl[x_at + x_len..]);
    assert_ne!(moved, stl);
    let (moved_hash, _, _, moved_meshes) = named(&moved);
    assert_ne!(moved_hash, hash, "a changed mesh file names another run");
    // The spec stamped with the first file, handed the second: refused, not run.
    let e = builtin::scene(&spec, &req, &moved_meshes).expect_err("stale bytes are refused");
    assert!(
        e.to_string().contains("not the file the run is named by"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
