//! A built-in run continued from one of its checkpoints gives the uninterrupted run's
//! output bit for bit — responses, uncertainties, how it ended, steps, the final state —
//! with its end criteria's state (a convergence history, a sink's count, a settle clock)
//! and the snapshots a discharge rate needs carried over; a checkpoint that cannot be used
//! is noted and the run starts over. And through a store: `calib run` killed while a run
//! is in flight continues it from its checkpoint on the next call, to the same record.

use calib::check::{check, NoFiles, Spec};
use calib::run::builtin::{self, Checkpoints, RunOutput};
use calib::run::{self};
use std::sync::Mutex;
use std::time::Duration;

/// Beads fed into a funnel over a plate, with `end` and `extra` in the run block.
fn spec_text(end: &str, extra: &str) -> String {
    format!(
        r#"study "funnel" {{ seed 5 }}
material glass {{ density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }}
particle bead {{ material glass  shape sphere(diameter 2 mm) }}
contact hertz_mindlin + rolling(constant_torque)
interaction glass ~ glass {{ restitution 0.3  static_friction 0.5  rolling_friction 0.2 }}
test pour {{
  body funnel cone(top 24 mm, bottom 9 mm, height 12 mm) {{ material glass  at (0, 0, 20) mm }}
  body plate cylinder(diameter 20 mm, height 2 mm) {{ material glass }}
  body table plane() {{ material glass  at (0, 0, -30) mm }}
  factory fill {{
    region box(min (-5, -5, 34) mm, max (5, 5, 44) mm)
    feed bead(mass 0.5 g, rate 10 g/s)
  }}
  run {{ timestep 20 %  end {end}  {extra} }}
  response height = pile_height(on plate)
  response mass = mass_in(body plate)
  response flow = discharge_rate(from funnel, window 0.05 s .. 0.15 s)
}}
"#
    )
}

fn spec(text: &str) -> Spec {
    let (s, d) = check(text, &NoFiles);
    s.unwrap_or_else(|| panic!("{d:?}"))
}

/// The run, keeping every `keep_every`-th checkpoint (one at each check of the end
/// criteria, every millisecond).
fn run_keeping(
    spec: &Spec,
    resume: Option<Vec<u8>>,
    keep_every: usize,
) -> (RunOutput, Vec<Vec<u8>>, Vec<String>) {
    let req = run::request(spec, "pour", &[], &[], 1, "full").expect("request");
    let kept = Mutex::new((0usize, Vec::new()));
    let notes = Mutex::new(Vec::new());
    let save = |b: &[u8]| {
        let mut k = kept.lock().unwrap();
        k.0 += 1;
        if keep_every > 0 && k.0 % keep_every == 0 {
            k.1.push(b.to_vec());
        }
        Ok(())
    };
    let note = |m: String| notes.lock().unwrap().push(m);
    let ckpt = Checkpoints {
        resume,
        every: Duration::ZERO,
        save: &save,
        note: &note,
    };
    let out = builtin::run_resumable(
        spec,
        &req,
        &Default::default(),
        2,
        &Default::default(),
        &ckpt,
    )
    .expect("the run succeeds");
    (
        out,
        kept.into_inner().unwrap().1,
        notes.into_inner().unwrap(),
    )
}

/// Every output a record keeps, as bits.
fn same(a: &RunOutput, b: &RunOutput) -> bool {
    let bits = |o: &RunOutput| {
        let mut v: Vec<u64> = o.responses.values().map(|x| x.to_bits()).collect();
        v.extend(o.uncertainties.values().map(|x| x.to_bits()));
        v.extend([
            o.steps,
            o.simulated_s.to_bits(),
            o.particles as u64,
            o.in_flight as u64,
        ]);
        v.push(o.removed as u64);
        v
    };
    bits(a) == bits(b)
        && a.failed == b.failed
        && a.ended == b.ended
        && a.final_snapshot == b.final_snapshot
}

fn continues(end: &str, extra: &str) {
    let spec = spec(&spec_text(end, extra));
    let (whole, kept, notes) = run_keeping(&spec, None, 40);
    assert!(notes.is_empty(), "{notes:?}");
    assert!(whole.resumed.is_empty());
    assert!(kept.len() >= 3, "checkpoints kept: {}", kept.len());
    eprintln!(
        "{end} {extra}: {:?}, ended {:?} at {} s, {} removed; {} checkpoints kept",
        whole.responses,
        whole.ended,
        whole.simulated_s,
        whole.removed,
        kept.len()
    );
    for bytes in [&kept[0], &kept[kept.len() / 2], &kept[kept.len() - 1]] {
        let (again, _, notes) = run_keeping(&spec, Some(bytes.clone()), 0);
        assert!(
            notes.len() == 1 && notes[0].contains("continues from"),
            "{notes:?}"
        );
        assert_eq!(again.resumed.len(), 1, "continued once");
        assert!(
            same(&whole, &again),
            "continued from {:?} s: the output differs",
            again.resumed
        );
    }
}

#[test]
fn a_run_that_converges_with_a_sink_continues_bit_for_bit() {
    continues(
        "converged(height, within 0.2 mm, over 0.05 s, max 0.6 s)",
        "sink -5 mm",
    );
}

#[test]
fn a_run_that_settles_on_its_plate_continues_bit_for_bit() {
    continues("settled(max 0.6 s, window 0.05 s)", "");
}

#[test]
fn a_checkpoint_that_cannot_be_used_is_noted_and_the_run_starts_over() {
    let spec = spec(&spec_text("0.2 s", ""));
    let (whole, kept, _) = run_keeping(&spec, None, 50);
    let mut damaged = kept[0].clone();
    damaged.truncate(damaged.len() / 2);
    let (again, _, notes) = run_keeping(&spec, Some(damaged), 0);
    assert!(
        notes.len() == 1 && notes[0].contains("starting over"),
        "{notes:?}"
    );
    assert!(again.resumed.is_empty() && same(&whole, &again));
    // Another run's checkpoint: refused by the engine (another scene), the same way.
    let other = self::spec(&spec_text("0.2 s", "gravity (0, 0, -9) m/s2"));
    let (_, theirs, _) = run_keeping(&other, None, 50);
    let (again, _, notes) = run_keeping(&spec, Some(theirs[0].clone()), 0);
    assert!(
        notes.iter().any(|n| n.contains("starting over")),
        "{notes:?}"
    );
    assert!(again.resumed.is_empty() && same(&whole, &again));
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("calib-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

/// The outcome of every record in `store`, by hash.
fn outcomes(store: &std::path::Path) -> std::collections::BTreeMap<String, serde_json::Value> {
    std::fs::read_dir(store.join("runs"))
        .expect("runs")
        .flatten()
        .map(|e| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(e.path()).expect("read"))
                    .expect("json");
            (v["hash"].as_str().expect("hash").to_string(), v)
        })
        .collect()
}

/// `calib run` killed (SIGKILL, no chance to tidy up) while its first run is in flight
/// and checkpointed: the next call continues that run from its checkpoint, says so, and
/// ends with the records of a campaign that was never interrupted.
#[test]
fn a_killed_campaign_continues_its_run_in_flight() {
    let dir = tmpdir("kill");
    let text = spec_text("settled(max 0.6 s, window 0.05 s)", "")
        .replace("mass 0.5 g, rate 10 g/s", "mass 3 g, rate 20 g/s")
        .replace("static_friction 0.5", "static_friction mu")
        + "parameter mu \"friction\" in 0.3 .. 0.7\nmeasure pour.height = 5 mm\n\
           design {\n  screen plackett_burman(runs 8)\n}\n";
    let spec = dir.join("pour.calib");
    std::fs::write(&spec, text).expect("spec");
    let calib = |store: &str, every: &str| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_calib"));
        c.arg("run")
            .arg(&spec)
            .args(["--jobs", "1", "--checkpoint-every", every, "--store"]);
        c.arg(dir.join(store))
            .arg("--out")
            .arg(dir.join(format!("out-{store}")));
        c
    };
    let whole = calib("whole", "0").output().expect("calib run");
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    let mut first = calib("cut", "0.0001")
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let partial = dir.join("cut/partial");
    let start = std::time::Instant::now();
    while std::fs::read_dir(&partial).map_or(true, |d| d.count() == 0) {
        assert!(start.elapsed().as_secs() < 120, "no checkpoint was written");
        std::thread::sleep(Duration::from_millis(5));
    }
    first.kill().expect("kill");
    first.wait().expect("wait");
    let kept_before = std::fs::read_dir(dir.join("cut/runs")).map_or(0, |d| d.count());
    // `calib plan` shows the run in progress and how far its checkpoint got.
    let plan = std::process::Command::new(env!("CARGO_BIN_EXE_calib"))
        .arg("plan")
        .arg(&spec)
        .arg("--store")
        .arg(dir.join("cut"))
        .output()
        .expect("calib plan");
    let shown = String::from_utf8_lossy(&plan.stdout);
    assert!(
        shown.contains("1 run(s) in progress") && shown.contains("checkpointed at"),
        "{shown}"
    );
    let again = calib("cut", "0.0001").output().expect("calib run");
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{err}");
    assert!(err.contains("continues from its checkpoint"), "{err}");
    let (a, b) = (outcomes(&dir.join("whole")), outcomes(&dir.join("cut")));
    assert_eq!(a.len(), 8);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let resumed: Vec<&serde_json::Value> =
        b.values().filter(|r| r.get("resumed").is_some()).collect();
    assert_eq!(
        resumed.len(),
        1,
        "one run continued ({kept_before} kept before the kill)"
    );
    for (h, r) in &a {
        assert_eq!(
            r["outcome"], b[h]["outcome"],
            "run {h}: the outcome differs"
        );
    }
    assert!(
        std::fs::read_dir(&partial).map_or(true, |d| d
            .flatten()
            .all(|e| { e.file_name().to_string_lossy().starts_with('.') })),
        "no checkpoint is left once its record is kept"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--checkpoint-every` takes minutes, 0 or more: anything else is refused before a run.
#[test]
fn a_bad_checkpoint_interval_is_refused() {
    let dir = tmpdir("bad-interval");
    let spec = dir.join("s.calib");
    std::fs::write(
        &spec,
        spec_text("0.1 s", "")
            + "parameter mu \"friction\" in 0.3 .. 0.7\nmeasure pour.height = 5 mm\n\
               design {\n  screen plackett_burman(runs 8)\n}\n",
    )
    .expect("spec");
    for bad in ["-1", "nan", "inf"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_calib"))
            .arg("run")
            .arg(&spec)
            .arg(format!("--checkpoint-every={bad}"))
            .arg("--store")
            .arg(dir.join("store"))
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .expect("calib run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {err}");
        assert!(
            err.contains("--checkpoint-every takes minutes"),
            "{bad}: {err}"
        );
        assert!(!dir.join("store/runs").exists(), "nothing was run");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
