//! The good specs check clean, and the sugarcane spec meets the acceptance checks:
//! impossible numbers and misspelt names are caught on the right line (names with a
//! did-you-mean), a file cut short never passes inside a block and never panics, and
//! values arrive in SI.

use calib::check::{check, BodyShape, Files, Shape, Spec, Stage, Val};
use calib::diagnostics::{Code, Diagnostic, Severity};
use calib::span::LineIndex;
use std::path::{Path, PathBuf};

/// Files beside a spec, as the CLI resolves them.
struct Dir(PathBuf);

impl Files for Dir {
    fn exists(&self, path: &str) -> bool {
        self.0.join(path).is_file()
    }
    fn read(&self, path: &str) -> Option<String> {
        std::fs::read_to_string(self.0.join(path)).ok()
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn sugarcane() -> String {
    std::fs::read_to_string(root().join("specs/sugarcane_stl.calib")).expect("sugarcane spec")
}

fn run(source: &str) -> (Option<Spec>, Vec<Diagnostic>) {
    let (spec, diags) = check(source, &Dir(root().join("specs")));
    (spec, diags.into_sorted())
}

fn errors(diags: &[Diagnostic]) -> Vec<&Diagnostic> {
    diags
        .iter()
        .filter(|d| d.severity == Severity::Error)
        .collect()
}

/// 1-based line of a diagnostic's primary span.
fn line_of(source: &str, d: &Diagnostic) -> usize {
    LineIndex::new(source).position(d.span().start).line
}

/// Replace the first `from` on the first line (not a comment) containing `anchor`; returns
/// the text and the 1-based line number changed.
fn edit(source: &str, anchor: &str, from: &str, to: &str) -> (String, usize) {
    let mut lines: Vec<String> = source.lines().map(str::to_string).collect();
    let i = lines
        .iter()
        .position(|l| !l.trim_start().starts_with('#') && l.contains(anchor))
        .unwrap_or_else(|| panic!("no line contains {anchor:?}"));
    assert!(lines[i].contains(from), "line {i} has no {from:?}");
    lines[i] = lines[i].replacen(from, to, 1);
    (lines.join("\n") + "\n", i + 1)
}

fn spec_files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .flat_map(|p| if p.is_dir() { spec_files(&p) } else { vec![p] })
        .filter(|p| p.extension().is_some_and(|x| x == "calib"))
        .collect();
    out.sort();
    out
}

#[test]
fn every_spec_and_example_checks_without_errors() {
    let files: Vec<PathBuf> = ["specs", "examples"]
        .iter()
        .flat_map(|d| spec_files(&root().join(d)))
        .collect();
    assert!(files.len() >= 2, "specs/ holds the two reference specs");
    for path in files {
        let source = std::fs::read_to_string(&path).expect("readable");
        let dir = path.parent().expect("in a folder").to_path_buf();
        let (spec, diags) = check(&source, &Dir(dir));
        let diags = diags.into_sorted();
        assert!(
            spec.is_some() && errors(&diags).is_empty(),
            "{} has errors: {:#?}",
            path.display(),
            diags
        );
    }
}

#[test]
fn impossible_numbers_are_errors_on_their_line() {
    let src = sugarcane();
    // (anchor, from, to, code)
    let cases = [
        (
            "interaction default",
            "restitution 0.5",
            "restitution 1.4",
            Code::OutOfBounds,
        ),
        (
            "interaction default",
            "static_friction 0.5",
            "static_friction -0.5",
            Code::OutOfBounds,
        ),
        (
            "interaction default",
            "rolling_friction 0.05",
            "rolling_friction -0.05",
            Code::OutOfBounds,
        ),
        (
            "material dust",
            "poisson 0.3",
            "poisson 0.7",
            Code::OutOfBounds,
        ),
        (
            "material tail_stem",
            "density 600 kg/m3",
            "density 0 kg/m3",
            Code::OutOfBounds,
        ),
        (
            "material steel",
            "shear_modulus 79 GPa",
            "shear_modulus -79 GPa",
            Code::OutOfBounds,
        ),
        ("screen   ", "runs 20", "runs 18", Code::PlackettBurman),
        ("screen   ", "runs 20", "runs 12", Code::PlackettBurman),
        ("parameter x10", "0.75", "1.4", Code::OutOfBounds),
        (
            "parameter x1 ",
            "0.3 .. 0.7",
            "0.7 .. 0.3",
            Code::EmptyRange,
        ),
        ("particle grain", "0.5 mm", "0 mm", Code::OutOfBounds),
        ("feed grain", "4.15 g", "-4.15 g", Code::OutOfBounds),
        (
            "fidelity quick",
            "(grain 2.5)",
            "(grain 0.5)",
            Code::OutOfBounds,
        ),
        (
            "screen    plackett",
            "plackett_burman",
            "plackett_burmn",
            Code::DesignStage,
        ),
        (
            "material tail_leaf",
            "density 500 kg/m3",
            "density 500 kg/m2",
            Code::WrongDimension,
        ),
        ("body container", "28 mm", "28", Code::MissingUnit),
    ];
    for (anchor, from, to, code) in cases {
        let (text, line) = edit(&src, anchor, from, to);
        let (spec, diags) = run(&text);
        assert!(spec.is_none(), "{to:?}: a spec with an error was returned");
        let hit = errors(&diags)
            .into_iter()
            .any(|d| d.code == code && line_of(&text, d) == line);
        assert!(
            hit,
            "{to:?} on line {line}: expected {code} there, got {:#?}",
            diags
                .iter()
                .map(|d| (line_of(&text, d), d.code, d.message.as_str()))
                .collect::<Vec<_>>()
        );
    }
}

#[test]
fn misspelt_names_are_errors_with_did_you_mean_on_their_line() {
    let src = sugarcane();
    // (anchor, from, to, the name to suggest, kind)
    let cases = [
        (
            "particle stem",
            "material tail_stem",
            "material tail_stme",
            "tail_stem",
        ),
        (
            "interaction dust ~ dust",
            "dust ~ dust",
            "dust ~ dutst",
            "dust",
        ),
        ("feed stem", "feed stem(", "feed setm(", "stem"),
        ("surface_energy x8", "x8", "x88", "x8"),
        (
            "interaction steel",
            "restitution x11",
            "restitution x111",
            "x11",
        ),
        ("response", "on container", "on contaner", "container"),
        ("region", "funnel.top", "funel.top", "funnel"),
        (
            "measure funnel",
            "funnel.stacking_angle",
            "funnel.stacking_angel",
            "stacking_angle",
        ),
        (
            "measure funnel",
            "measure funnel.",
            "measure funnell.",
            "funnel",
        ),
        ("body funnel", "material steel", "material stele", "steel"),
        ("  fidelity full", "fidelity full", "fidelity ful", "full"),
        ("verify   ", "verify", "verfy", "verify"),
    ];
    for (anchor, from, to, suggest) in cases {
        let (text, line) = edit(&src, anchor, from, to);
        let (spec, diags) = run(&text);
        assert!(spec.is_none(), "{to:?}: a spec with an error was returned");
        let want = format!("did you mean `{suggest}`?");
        let hit = errors(&diags)
            .into_iter()
            .any(|d| line_of(&text, d) == line && d.help.as_deref() == Some(want.as_str()));
        assert!(
            hit,
            "{to:?} on line {line}: expected an error with {want:?}, got {:#?}",
            diags
                .iter()
                .map(|d| (line_of(&text, d), d.code, &d.message, &d.help))
                .collect::<Vec<_>>()
        );
    }
}

/// Brace depth of the text before each byte (the reference specs have no braces in
/// comments or strings).
fn depth_before(src: &str, at: usize) -> i32 {
    src[..at].chars().fold(0, |d, c| match c {
        '{' => d + 1,
        '}' => d - 1,
        _ => d,
    })
}

#[test]
fn cutting_the_sugarcane_spec_short_inside_a_block_is_an_error() {
    let src = sugarcane();
    let mut inside = 0;
    for (at, _) in src.char_indices().step_by(3) {
        let cut = &src[..at];
        let (spec, diags) = run(cut);
        assert_eq!(
            spec.is_some(),
            errors(&diags).is_empty(),
            "cut at {at}: a spec iff no errors"
        );
        for d in &diags {
            for l in &d.labels {
                assert!(l.span.end <= cut.len(), "cut at {at}: span past the end");
            }
        }
        if depth_before(&src, at) > 0 {
            inside += 1;
            assert!(
                !errors(&diags).is_empty(),
                "cut at {at} inside a block gives no error: ...{:?}",
                &cut[cut.len().saturating_sub(40)..]
            );
        }
    }
    assert!(inside > 300, "the cuts reach inside blocks ({inside})");
}

#[test]
fn values_arrive_in_si() {
    let (spec, diags) = run(&sugarcane());
    let spec = spec.unwrap_or_else(|| panic!("sugarcane checks: {diags:#?}"));
    let deg = std::f64::consts::PI / 180.0;
    let test = &spec.tests["funnel"];
    match &test.bodies["funnel"].shape {
        BodyShape::Cone {
            top,
            bottom,
            height,
        } => {
            // Exactly: 144 mm is 144 / 1000, not 144 × 0.001.
            assert_eq!(top, &Val::Fixed(0.144));
            assert_eq!(bottom, &Val::Fixed(0.0165));
            assert_eq!(height, &Val::Fixed(0.15));
        }
        other => panic!("the funnel is a cone, got {other:?}"),
    }
    assert_eq!(test.bodies["funnel"].position[2], Val::Fixed(0.124));
    let m = &spec.measurements[0];
    assert!((m.value - 41.27 * deg).abs() < 1e-15, "{}", m.value);
    assert_eq!(m.n, Some(10));
    assert_eq!(m.sd, None);
    assert_eq!(
        spec.materials["tail_stem"].shear_modulus,
        Val::Fixed(0.5e6),
        "0.5 MPa"
    );
    assert_eq!(spec.materials["steel"].shear_modulus, Val::Fixed(79e9));
    assert_eq!(spec.materials["dust"].density, Val::Fixed(2600.0));
    assert_eq!(spec.fidelities["quick"].mass_scale, 1.0);
    assert_eq!(spec.fidelities["quick"].coarse_grain_for("grain"), 2.5);
    assert_eq!(spec.fidelities["quick"].coarse_grain_for("stem"), 1.0);
    assert_eq!(
        test.run.timestep,
        calib::check::Timestep::Stable(0.2),
        "stable(max 20 %)"
    );
    assert_eq!(
        spec.particles["grain"].shape,
        Shape::Sphere { radius: 0.00025 }
    );
    let feed = &test.factories["feed"].feeds[2];
    assert_eq!(feed.mass, Val::Fixed(0.00415));
    assert_eq!(feed.rate, Val::Fixed(0.0365));
    assert_eq!(test.factories["feed"].velocity, [0.0, 0.0, -1.0]);
    assert_eq!(spec.parameters["x8"].low, 0.1);
    assert_eq!(spec.parameters["x8"].high, 0.8);
    assert_eq!(spec.parameters["x8"].unit, "J/m2");
    match spec.design.last() {
        Some(Stage::Verify {
            replicates,
            tolerance,
            ..
        }) => {
            assert_eq!(*replicates, 3);
            assert_eq!(*tolerance, 0.05, "5 %");
        }
        other => panic!("the last stage is verify, got {other:?}"),
    }
    // Every pair that meets has an interaction: 3 materials of particles among themselves
    // (6 pairs) and with steel (3).
    assert_eq!(spec.interactions.len(), 9);
}

#[test]
fn caret_exponent_help_suggests_the_digit_form() {
    let (text, _) = edit(&sugarcane(), "material dust", "kg/m3", "kg/m^3");
    let (_, diags) = run(&text);
    let d = diags
        .iter()
        .find(|d| d.code == Code::UnknownUnit)
        .expect("an unknown-unit error");
    assert_eq!(d.message, "unknown unit `kg/m^3`");
    assert_eq!(
        d.help.as_deref(),
        Some("write exponents as a digit, e.g. `kg/m3`")
    );
}

/// docs/diagnostics.md shows, for every code, what `calib check` prints for a UI spec: the
/// message shown must still be what the checker says for that file.
#[test]
fn diagnostics_doc_messages_match_the_checker() {
    let doc = std::fs::read_to_string(root().join("docs/diagnostics.md")).expect("doc");
    let ui = root().join("tests/ui");
    let mut sections = 0;
    for section in doc.split("\n## ").skip(1) {
        let code = &section[..5];
        let file = section
            .split("(../tests/ui/")
            .nth(1)
            .and_then(|s| s.split(')').next())
            .unwrap_or_else(|| panic!("{code}: no tests/ui file named"));
        let shown = section
            .lines()
            .find_map(|l| l.strip_prefix("  × ").or_else(|| l.strip_prefix("  ⚠ ")))
            .unwrap_or_else(|| panic!("{code}: no rendered message"));
        let source = std::fs::read_to_string(ui.join(file)).expect("ui file");
        let (_, diags) = check(&source, &Dir(ui.clone()));
        let hit = diags
            .iter()
            .any(|d| d.code.as_str() == code && d.message.starts_with(shown.trim_end()));
        assert!(
            hit,
            "{code}: docs show {shown:?}, {file} no longer gives it"
        );
        sections += 1;
    }
    assert_eq!(sections, Code::ALL.len());
}

/// The help of a syntax error, for a quickstart edited by `from` → `to`.
fn syntax_help(from: &str, to: &str) -> Option<String> {
    let quick = std::fs::read_to_string(root().join("specs/quickstart.calib")).expect("spec");
    assert!(quick.contains(from), "{from:?}");
    let (_, diags) = run(&quick.replacen(from, to, 1));
    let d = diags
        .iter()
        .find(|d| d.code == Code::Syntax)
        .unwrap_or_else(|| panic!("{to:?}: no syntax error in {diags:#?}"));
    d.help.clone()
}

#[test]
fn syntax_error_hints_fit_the_mistake() {
    // An unclosed block: the hint names the item that is not closed.
    let h = syntax_help("coarse_grain 1.5 }", "coarse_grain 1.5").unwrap_or_default();
    let quick = std::fs::read_to_string(root().join("specs/quickstart.calib")).expect("spec");
    let line = 1 + quick
        .lines()
        .position(|l| l.starts_with("fidelity quick"))
        .expect("preset");
    assert!(
        h.contains(&format!("the item on line {line} is not closed")),
        "unclosed block: {h:?}"
    );
    // A range with no high end is no unclosed block.
    let h = syntax_help("in 0.4 .. 0.8\n", "in 0.4 ..\n").unwrap_or_default();
    assert!(!h.contains("not closed"), "half range: {h:?}");
    // A `}` too many.
    assert_eq!(
        syntax_help("coarse_grain 1.5 }", "coarse_grain 1.5 } }").as_deref(),
        Some("this `}` closes nothing: delete it")
    );
    // `±` and nothing after it.
    assert_eq!(
        syntax_help("± 1.2 deg", "±").as_deref(),
        Some("`±` (or `+-`) takes a standard deviation: `= 41.27 deg ± 1.0 deg`")
    );
    // A pair without `~`.
    let h = syntax_help("glass ~ steel", "glass steel").unwrap_or_default();
    assert!(h.contains("`interaction a ~ b { ... }`"), "pair: {h:?}");
    // Two numbers where a range is meant: no claim that a unit was expected.
    let h = syntax_help("in 0.4 .. 0.8\n", "in 0.4 0.8\n").unwrap_or_default();
    assert!(h.contains("`..` in a range"), "range without dots: {h:?}");
}

/// `calib plan`'s bound on the study's steps: its `stable` step is the engine's step at the
/// stickiest, most damped corner of the ranges (x8 0.8 J/m², x10 0.15; the dust parcels'
/// surface energy ×2.5 for coarse-graining), not the 20 % share that gentle points run at;
/// and no point of the ranges takes a smaller step (the mid-range point and a few others).
#[test]
fn the_plan_bounds_the_study_steps_by_its_stickiest_corner() {
    let (spec, d) = run(&sugarcane());
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let plan = calib::plan::test_cost(&spec, "funnel", "quick").expect("a cost");
    let step = |set: &[(&str, f64)]| {
        let set: Vec<(String, f64)> = set.iter().map(|(n, v)| (n.to_string(), *v)).collect();
        let req = calib::run::request(&spec, "funnel", &set, &[], 1, "quick").expect("request");
        let scene = calib::run::builtin::scene(&spec, &req, &Default::default()).expect("scene");
        calib::dem::Simulation::new(&scene, &Default::default())
            .expect("sim")
            .time_step()
    };
    let corner = step(&[("x8", 0.8), ("x10", 0.15)]);
    assert!(
        (plan.timestep_s / corner - 1.0).abs() < 1e-9,
        "plan {} s, engine {corner} s",
        plan.timestep_s
    );
    for set in [
        &[][..],
        &[("x8", 0.8), ("x10", 0.75)][..],
        &[("x8", 0.1), ("x10", 0.15)][..],
        &[("x8", 0.6), ("x10", 0.2), ("x7", 1.16)][..],
    ] {
        assert!(
            step(set) >= plan.timestep_s,
            "{set:?}: a step below the plan's bound"
        );
    }
    assert!(
        step(&[("x8", 0.1), ("x10", 0.75)]) > 3.0 * corner,
        "gentle points run faster"
    );
    // W0511 at the study fidelity `quick` and a plain 20 % step names the share the engine
    // lowers that corner to (4.83 %, shown floored), the coarse-grained cohesion included.
    let src = sugarcane()
        .replace("  fidelity full", "  fidelity quick")
        .replace("timestep stable(max 20 %)", "timestep 20 %");
    let (_, diags) = run(&src);
    let w = diags
        .iter()
        .find(|d| d.code == Code::JkrDashpot)
        .expect("W0511 at quick fidelity");
    let pct = 100.0 * 0.2 * corner / step(&[("x8", 0.1), ("x10", 0.75)]);
    assert!((4.0..5.0).contains(&pct), "{pct}");
    let help = format!("{:?}", w.help);
    assert!(help.contains("to 4 %"), "{help}");
}
