//! The LIGGGHTS backend: the input it writes (checked without LIGGGHTS), the diagnostics of
//! `--backend liggghts`, and the same small pour on both engines (needs `liggghts` on the
//! PATH; skipped with a message where it is missing — `.ci/install-liggghts.sh` installs it).

use calib::check::{self, check_with, Backend, Liggghts, MemoryFiles, Spec};
use calib::dem;
use calib::diagnostics::Code;
use calib::run::{self, builtin, liggghts, store};
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn on_liggghts(processes: u32) -> check::Options {
    check::Options {
        backend_override: Some(Backend::Liggghts(Liggghts {
            processes,
            executable: None,
            cohesion: None,
        })),
    }
}

fn pour_text() -> String {
    std::fs::read_to_string(root().join("examples/pour_small.calib")).expect("example")
}

fn checked(text: &str, opts: &check::Options) -> Spec {
    let (spec, d) = check_with(text, &MemoryFiles::default(), opts);
    spec.unwrap_or_else(|| panic!("{d:?}"))
}

fn cfg(spec: &Spec, test: &str) -> Liggghts {
    match &spec.tests[test].backend {
        Backend::Liggghts(l) => l.clone(),
        b => panic!("not on LIGGGHTS: {b:?}"),
    }
}

/// The line of `script` that starts with `prefix`.
fn line<'a>(script: &'a str, prefix: &str) -> &'a str {
    script
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no `{prefix}` line in\n{script}"))
}

#[test]
fn input_carries_the_specs_model_in_si() {
    let spec = checked(&pour_text(), &on_liggghts(1));
    let req = run::request(
        &spec,
        "pour",
        &[("mu".into(), 0.4), ("mur".into(), 0.2)],
        &[],
        3,
        "full",
    )
    .expect("request");
    let inp =
        liggghts::input(&spec, &req, &Default::default(), &cfg(&spec, "pour")).expect("input");
    let s = &inp.script;
    // Hertz with tangential history and CDT rolling friction, for pairs and walls alike.
    assert_eq!(
        line(s, "pair_style"),
        "pair_style gran model hertz tangential history rolling_friction cdt"
    );
    assert!(line(s, "fix wall_table").contains(
        "wall/gran model hertz tangential history rolling_friction cdt primitive type 2 zplane 0"
    ));
    // Types: 1 = bead (glass), 2 = walls (steel). Moduli in Pa, from the spec's MPa / GPa.
    assert_eq!(
        line(s, "fix m1"),
        "fix m1 all property/global youngsModulus peratomtype 5000000 2e11"
    );
    assert_eq!(
        line(s, "fix m2"),
        "fix m2 all property/global poissonsRatio peratomtype 0.25 0.3"
    );
    // Pair matrices, row by row: glass~glass, glass~steel, steel~glass, steel~steel
    // (steel~steel never meets: placeholders).
    assert!(line(s, "fix m3").ends_with("peratomtypepair 2 0.5 0.5 0.5 0.5"));
    assert!(line(s, "fix m4").ends_with("peratomtypepair 2 0.4 0.5 0.5 0"));
    assert!(line(s, "fix m5").ends_with("peratomtypepair 2 0.2 0.05 0.05 0"));
    // The built-in engine's own time step and gravity.
    let scene = builtin::scene(&spec, &req, &Default::default()).expect("scene");
    let sim = dem::Simulation::new(&scene, &dem::RunOptions::default()).expect("sim");
    let dt: f64 = line(s, "timestep ")[9..].parse().expect("dt");
    assert_eq!(dt, sim.time_step());
    assert_eq!(inp.dt, sim.time_step());
    assert_eq!(
        line(s, "fix gravi"),
        "fix gravi all gravity 9.81 vector 0 0 -1"
    );
    // 21 g of 2 mm glass beads (10.47 mg each): 2005 particles, at 60 g/s, radius in m.
    assert_eq!(inp.expected_particles, 2005);
    assert!(line(s, "fix pts1").ends_with("density constant 2500 radius constant 0.001"));
    let ins = line(s, "fix ins1");
    assert!(
        ins.contains("nparticles 2005 particlerate 5729.577"),
        "{ins}"
    );
    // Settling: the built-in criterion, RMS speed 5 mm/s → ½ v² = 1.25e-5 J/kg.
    // Where the built-in engine watches: the column over the plate (22 mm, from z = 0).
    assert!(
        s.contains("$(ke(all,settle)/(mass(all,settle)+1e-300)) < 1.25e-5"),
        "{s}"
    );
    assert_eq!(
        numbers(
            line(s, "region settle cylinder z"),
            "region settle cylinder z"
        ),
        [0.0, 0.0, 0.022, 0.0, 1000.0]
    );
    assert!(line(s, "write_dump").contains("radius mass"));
}

#[test]
fn walls_become_meshes_on_the_true_surfaces() {
    let spec = checked(&pour_text(), &on_liggghts(1));
    let req = run::request(&spec, "pour", &[], &[], 1, "full").expect("request");
    let inp =
        liggghts::input(&spec, &req, &Default::default(), &cfg(&spec, "pour")).expect("input");
    let names: Vec<&str> = inp.files.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["funnel.stl", "plate.stl"]);
    assert!(inp
        .script
        .contains("mesh n_meshes 2 meshes mesh_funnel mesh_plate"));
    // Every vertex of the funnel lies on the cone: outlet radius 6 mm at z = 45 mm, 25 mm at
    // z = 75 mm (tolerance 1e-12 m, the printing precision).
    let funnel = &inp.files[0].1;
    let mut n = 0;
    for l in funnel
        .lines()
        .filter_map(|l| l.trim().strip_prefix("vertex "))
    {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        let r = v[0].hypot(v[1]);
        let expect = 0.006 + (0.025 - 0.006) * (v[2] - 0.045) / 0.030;
        assert!(
            (r - expect).abs() < 1e-12,
            "vertex {v:?}: r {r}, cone {expect}"
        );
        assert!((0.045 - 1e-12..=0.075 + 1e-12).contains(&v[2]));
        n += 1;
    }
    assert!(n >= 3 * 96, "{n} vertices");
}

#[test]
fn epsd_rolling_and_opted_sjkr_cohesion_are_written() {
    let text = pour_text()
        .replace(
            "contact hertz_mindlin + rolling(constant_torque)",
            "contact hertz_mindlin + rolling(epsd) + jkr",
        )
        .replace(
            "rolling_friction mur }",
            "rolling_friction mur  surface_energy 0.1 J/m2 }",
        )
        .replace(
            "  response angle",
            "  backend liggghts(processes 2, cohesion sjkr(energy_density 2e5 J/m3))\n  response angle",
        );
    let spec = checked(&text, &check::Options::default());
    let c = cfg(&spec, "pour");
    assert_eq!(c.processes, 2);
    let req = run::request(&spec, "pour", &[], &[], 1, "full").expect("request");
    let s = liggghts::input(&spec, &req, &Default::default(), &c)
        .expect("input")
        .script;
    assert_eq!(
        line(&s, "pair_style"),
        "pair_style gran model hertz tangential history cohesion sjkr rolling_friction epsd2"
    );
    // Only glass~glass has a surface energy: the others get no cohesion.
    assert!(line(&s, "fix m6").ends_with("cohesionEnergyDensity peratomtypepair 2 200000 0 0 0"));
}

#[test]
fn jkr_without_an_explicit_stand_in_is_an_error_under_the_override() {
    let text = pour_text().replace(
        "contact hertz_mindlin + rolling(constant_torque)",
        "contact hertz_mindlin + rolling(constant_torque) + jkr",
    );
    // Fine on the built-in engine (a warning at most), an error once sent to LIGGGHTS.
    let (spec, d) = check_with(&text, &MemoryFiles::default(), &Default::default());
    assert!(spec.is_some(), "{d:?}");
    let (spec, d) = check_with(&text, &MemoryFiles::default(), &on_liggghts(1));
    assert!(spec.is_none());
    let e = d
        .iter()
        .find(|d| d.code == Code::LiggghtsNoJkr)
        .expect("E0901");
    assert!(e.help.as_deref().unwrap_or("").contains("sjkr"), "{e:?}");
}

#[test]
fn builtin_and_liggghts_runs_never_share_a_store_entry() {
    let text = pour_text();
    let a = checked(&text, &Default::default());
    let b = checked(&text, &on_liggghts(1));
    let ra = run::request(&a, "pour", &[], &[], 1, "full").expect("request");
    let rb = run::request(&b, "pour", &[], &[], 1, "full").expect("request");
    assert_eq!(ra, rb);
    assert_ne!(store::run_hash(&a, &ra, ""), store::run_hash(&b, &rb, ""));
}

fn pedestal_text() -> String {
    std::fs::read_to_string(root().join("examples/pedestal.calib")).expect("example")
}

/// The numbers of a script line after `prefix`.
fn numbers(l: &str, prefix: &str) -> Vec<f64> {
    l[prefix.len()..]
        .split_whitespace()
        .filter_map(|x| x.parse().ok())
        .collect()
}

#[test]
fn a_rough_layer_becomes_frozen_atoms_at_the_builtin_spheres() {
    let spec = checked(&pedestal_text(), &on_liggghts(1));
    let req = run::request(&spec, "heap", &[("mur".into(), 0.2)], &[], 3, "full").expect("request");
    let inp =
        liggghts::input(&spec, &req, &Default::default(), &cfg(&spec, "heap")).expect("input");
    let s = &inp.script;
    // The built-in engine's layer (200 spheres of 1 mm: 50 % of a 20 mm-radius disc), in
    // the world frame: the pedestal stands at z = 20 mm.
    let body = &spec.tests["heap"].bodies["pedestal"];
    let layer = builtin::rough_spheres("pedestal", body, &req)
        .expect("layer")
        .expect("rough");
    assert_eq!(layer.len(), 200);
    let scene = builtin::scene(&spec, &req, &Default::default()).expect("scene");
    let at = scene.walls[0].position;
    // Types: 1-3 the bead's size classes (glass), 4 the walls (steel), 5 the frozen atoms
    // (steel: the pedestal's material, so glass ~ steel contact coefficients).
    let atoms: Vec<&str> = s
        .lines()
        .filter(|l| l.starts_with("create_atoms"))
        .collect();
    assert_eq!(atoms.len(), layer.len());
    for (l, sp) in atoms.iter().zip(&layer) {
        let v = numbers(l, "create_atoms 5 single");
        // Printed in the shortest form that reads back as the same double.
        assert_eq!(v, [sp[0] + at[0], sp[1] + at[1], sp[2] + at[2]], "{l}");
    }
    assert_eq!(
        line(s, "set group rough_pedestal"),
        "set group rough_pedestal diameter 0.002 density 7850"
    );
    assert!(line(s, "fix m1").ends_with("peratomtype 5000000 5000000 5000000 2e11 2e11"));
    assert!(line(s, "fix m4").ends_with("peratomtypepair 5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0.5 0 0 0.5 0.5 0.5 0 0"));
    // Frozen: never integrated, the pair style's effective mass the bead's own (fix freeze,
    // after gravity), and out of the walls, the insertion's group and the dumps.
    let pos = |p: &str| s.find(p).unwrap_or_else(|| panic!("no `{p}` in\n{s}"));
    assert!(pos("fix gravi") < pos("fix freeze frozen freeze"));
    assert_eq!(line(s, "group frozen"), "group frozen type 5");
    assert_eq!(line(s, "group moving"), "group moving type <> 1 3");
    assert_eq!(line(s, "fix integr"), "fix integr moving nve/sphere");
    assert!(line(s, "fix walls").starts_with("fix walls moving wall/gran"));
    assert!(line(s, "fix wall_table").starts_with("fix wall_table moving wall/gran"));
    assert!(line(s, "fix ins1").starts_with("fix ins1 moving insert/rate/region"));
    assert!(line(s, "write_dump").starts_with("write_dump moving custom"));
    // The sink (10 mm) removes beads, never frozen atoms, every millisecond; settling is
    // judged where the responses measure, the column over the pedestal (radius 20 mm, from
    // its base at 20 mm), as on the built-in engine.
    assert_eq!(
        line(s, "region sink"),
        "region sink block INF INF INF INF INF 0.01 units box"
    );
    assert!(line(s, "if \"$(count(moving,sink)) > 0\"")
        .contains("\"group gone subtract sunk frozen\" \"delete_atoms group gone compress no\""));
    assert_eq!(
        numbers(
            line(s, "region settle cylinder z"),
            "region settle cylinder z"
        ),
        [0.0, 0.0, 0.02, 0.02, 1000.02]
    );
    assert!(s.contains("$(ke(moving,settle)/(mass(moving,settle)+1e-300)) < 1.25e-5"));
    assert!(inp.sink);
}

#[test]
fn converged_is_refused_with_a_diagnostic_not_approximated() {
    let text = pedestal_text().replace(
        "end settled(max 3 s)",
        "end converged(angle, within 0.2 deg, over 0.5 s, max 3 s)",
    );
    let (spec, d) = check_with(&text, &MemoryFiles::default(), &on_liggghts(1));
    assert!(spec.is_none());
    let e = d
        .iter()
        .find(|d| d.code == Code::LiggghtsUnsupported)
        .expect("E0902");
    assert!(e.message.contains("converged"), "{e:?}");
    // A spec built around the checker still gets no input.
    let spec = checked(&text, &Default::default());
    let req = run::request(&spec, "heap", &[], &[], 1, "full").expect("request");
    let l = Liggghts {
        processes: 1,
        executable: None,
        cohesion: None,
    };
    assert!(liggghts::input(&spec, &req, &Default::default(), &l).is_err());
}

/// `liggghts` on the PATH?
fn liggghts_installed() -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join("liggghts").is_file()))
}

/// The acceptance test: the same small pour (2005 beads of 2 mm, Hertz–Mindlin,
/// friction 0.5, CDT rolling friction 0.15, through a funnel onto a 44 mm plate) on both
/// engines; the mean repose angle over the same six seeds agrees within 2 degrees.
/// Twelve small pours (921 s once on a loaded two-core machine, issue 18): a slow case,
/// run by `.ci/run`'s slow step (`cargo test --release --test liggghts -- --ignored`).
#[test]
#[ignore = "slow end-to-end (12 pours): .ci/run runs it with --ignored"]
fn small_pour_repose_angle_agrees_with_the_builtin_engine() {
    if !liggghts_installed() {
        // Straight to stderr, past the test harness's capture: the skip must be seen.
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED small_pour_repose_angle_agrees_with_the_builtin_engine: `liggghts` is not \
             on the PATH (run .ci/install-liggghts.sh, or apt-get install liggghts openmpi-bin)"
        );
        return;
    }
    let builtin_spec = checked(&pour_text(), &Default::default());
    let lig_spec = checked(&pour_text(), &on_liggghts(1));
    // Six seeds: piles of this size spread ±2.5° from seed to seed on either engine, so the
    // mean of two per engine was a coin toss against 2°; six bring the difference's sd to
    // about 1.2°. (Seeds 3, 4 alone: r1 −1.04°, r2 +2.11°; seeds 3..=8 on r2: +0.14°.)
    let seeds = [3u64, 4, 5, 6, 7, 8];
    let req = |seed| run::request(&builtin_spec, "pour", &[], &[], seed, "full").expect("request");
    // The engines side by side (LIGGGHTS is another process): wall time ≈ the slower one.
    let (b, l) = std::thread::scope(|s| {
        let b = s.spawn(|| {
            seeds
                .iter()
                .map(|&seed| {
                    let t = std::time::Instant::now();
                    let o = builtin::run(&builtin_spec, &req(seed), &Default::default(), 1)
                        .expect("builtin run");
                    (o, t.elapsed().as_secs_f64())
                })
                .collect::<Vec<_>>()
        });
        let l = s.spawn(|| {
            seeds
                .iter()
                .map(|&seed| {
                    let t = std::time::Instant::now();
                    let o = liggghts::run(
                        &lig_spec,
                        &req(seed),
                        &Default::default(),
                        &cfg(&lig_spec, "pour"),
                    )
                    .expect("LIGGGHTS run");
                    (o, t.elapsed().as_secs_f64())
                })
                .collect::<Vec<_>>()
        });
        (b.join().expect("builtin"), l.join().expect("LIGGGHTS"))
    });
    let (mut sum_b, mut sum_l) = (0.0, 0.0);
    for ((seed, (b, tb)), (l, tl)) in seeds.iter().zip(&b).zip(&l) {
        let (ab, al) = (
            b.responses["angle"].to_degrees(),
            l.responses["angle"].to_degrees(),
        );
        println!(
            "seed {seed}: builtin {ab:.2} deg ({} particles, {:.2} s simulated, {tb:.0} s wall), \
             LIGGGHTS {al:.2} deg ({} particles, {:.2} s simulated, {tl:.0} s wall)",
            b.particles, b.simulated_s, l.particles, l.simulated_s
        );
        assert_eq!(
            b.particles, l.particles,
            "both engines insert the same beads"
        );
        sum_b += ab;
        sum_l += al;
    }
    let n = seeds.len() as f64;
    let (mb, ml) = (sum_b / n, sum_l / n);
    println!("mean repose angle: builtin {mb:.2} deg, LIGGGHTS {ml:.2} deg");
    assert!(
        (mb - ml).abs() <= 2.0,
        "mean repose angles differ by {:.2} deg (builtin {mb:.2}, LIGGGHTS {ml:.2})",
        (mb - ml).abs()
    );
}

/// The example's pedestal made small (a 16 mm disc, 1 g at 10 g/s, at most 0.4 s), poured
/// from a zone of `region` (diameter, height) 10 mm above it.
fn small_pedestal_text(region: &str) -> String {
    let text = pedestal_text()
        .replace("diameter 40 mm, height 1 mm", "diameter 16 mm, height 1 mm")
        .replace(
            "region cylinder(at (0, 0, 40) mm, diameter 24 mm, height 10 mm)",
            &format!("region cylinder(at (0, 0, 30) mm, {region})"),
        )
        .replace(
            "bead(mass 16 g, rate 40 g/s)",
            "bead(mass 1 g, rate 10 g/s)",
        )
        .replace("settled(max 3 s)", "settled(max 0.4 s)");
    assert!(
        text.contains(region) && text.contains("mass 1 g") && text.contains("max 0.4 s"),
        "the example changed: update the replacements"
    );
    text
}

/// A factory region too small for its feed: LIGGGHTS cannot place every particle it draws
/// and drops the small ones (it inserts large to small), so a size distribution would not
/// be the spec's. An error, with the count, rather than a pile of other beads (about 2 s;
/// 10 of the insertion steps of this 10 mm x 6 mm zone come up short, none of the
/// 14 mm x 6 mm one below).
#[test]
fn a_crowded_factory_region_with_a_size_distribution_is_an_error_on_liggghts() {
    if !liggghts_installed() {
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED a_crowded_factory_region_with_a_size_distribution_is_an_error_on_liggghts: \
             `liggghts` is not on the PATH"
        );
        return;
    }
    let spec = checked(
        &small_pedestal_text("diameter 10 mm, height 6 mm"),
        &on_liggghts(1),
    );
    let req = run::request(&spec, "heap", &[("mur".into(), 0.2)], &[], 1, "full").expect("request");
    let e = liggghts::run(&spec, &req, &Default::default(), &cfg(&spec, "heap"))
        .expect_err("a crowded region must not pass")
        .to_string();
    assert!(
        e.contains("insertions placed fewer particles than requested") && e.contains("size mix"),
        "{e}"
    );
    // A failed run keeps its work folder for reading; this one was meant to fail.
    if let Some(dir) = e
        .split("(work folder ")
        .nth(1)
        .and_then(|r| r.strip_suffix(')'))
    {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// A small rough pedestal (a 16 mm disc of frozen 1 mm spheres) with a sink, run on
/// LIGGGHTS (about 2 s): the frozen atoms stay out of the particles read back, the sink
/// took what fell off (and only that), and the count adds up.
#[test]
fn a_rough_pedestal_with_a_sink_runs_on_liggghts() {
    if !liggghts_installed() {
        use std::io::Write as _;
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED a_rough_pedestal_with_a_sink_runs_on_liggghts: `liggghts` is not on the PATH"
        );
        return;
    }
    let text = small_pedestal_text("diameter 14 mm, height 6 mm");
    let spec = checked(&text, &on_liggghts(1));
    let req = run::request(&spec, "heap", &[("mur".into(), 0.2)], &[], 1, "full").expect("request");
    let out =
        liggghts::run(&spec, &req, &Default::default(), &cfg(&spec, "heap")).expect("LIGGGHTS run");
    let inp =
        liggghts::input(&spec, &req, &Default::default(), &cfg(&spec, "heap")).expect("input");
    // 1 g of the three sizes: 99 beads inserted; some roll off the 16 mm disc and fall.
    assert_eq!(inp.expected_particles, 99);
    assert!(out.removed > 0, "the sink removed nothing");
    assert_eq!(out.particles + out.removed, 99, "{} kept", out.particles);
    let snap = &out.final_snapshot;
    assert_eq!(snap.bodies.len(), out.particles);
    // Only beads (kinds 0-2, the size classes), none below the sink.
    assert!(
        snap.bodies.iter().all(|b| b.kind < 3),
        "a frozen atom was read back"
    );
    assert!(snap.bodies.iter().all(|b| b.position[2] >= 0.01));
    // The pile stands on the pedestal's floor at 20 mm (a 1 mm cup, `capped bottom`), in
    // whose plane the frozen spheres are centred: nothing sank through it (0.1 mm: far
    // more than a Hertz overlap under a small pile, far less than a bead).
    let lowest = snap
        .spheres
        .iter()
        .filter(|s| s.centre[0].hypot(s.centre[1]) < 0.006)
        .map(|s| s.centre[2] - s.radius)
        .fold(f64::INFINITY, f64::min);
    assert!(
        lowest > 0.0199,
        "a bead reaches {lowest} m, below the floor"
    );
    assert!(out.responses.contains_key("height"), "{:?}", out.failed);
}
