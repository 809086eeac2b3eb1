//! `calib fmt` on every bundled spec, every UI case that parses, and mutated specs:
//! - formatting is idempotent: fmt(fmt(x)) == fmt(x);
//! - the formatted spec checks to the same typed spec (compared as JSON without spans,
//!   which move) or, for a spec with errors, to the same diagnostics (code, severity,
//!   message; blank lines collapse, so lines may move);
//! - comments survive: every comment line of the input appears in the output.

mod seeded;
use calib::check::{check, Files};
use calib::cli::check::DiskFiles;
use calib::syntax::format::{format, FormatError};
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn specs_in(dir: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("folder exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "calib"))
        .collect();
    files.sort();
    files
}

fn strip_spans(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| k != "span" && !k.ends_with("_span"));
            m.values_mut().for_each(strip_spans);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_spans),
        _ => {}
    }
}

/// What checking says about a text, independent of where things sit on their lines.
fn meaning(source: &str, files: &dyn Files) -> String {
    let (spec, diags) = check(source, files);
    let mut diags: Vec<String> = diags
        .into_sorted()
        .iter()
        .map(|d| format!("{:?}[{}] {}", d.severity, d.code.as_str(), d.message))
        .collect();
    diags.sort();
    let mut spec = serde_json::to_value(&spec).expect("the spec serializes");
    strip_spans(&mut spec);
    format!("{spec}\n{}", diags.join("\n"))
}

fn comments(s: &str) -> Vec<&str> {
    s.lines()
        .filter_map(|l| l.find('#').map(|i| l[i..].trim_end()))
        .collect()
}

/// Formats `source`, asserting idempotence, the same meaning and kept comments.
fn assert_formats(name: &str, source: &str, files: &dyn Files) -> String {
    let out = match format(source) {
        Ok(s) => s,
        Err(e) => panic!("{name}: {e}"),
    };
    let again = format(&out).expect("formatted text formats");
    assert_eq!(again, out, "{name}: formatting is not idempotent");
    assert_eq!(
        meaning(source, files),
        meaning(&out, files),
        "{name}: the formatted spec checks differently"
    );
    let (before, after) = (comments(source), comments(&out));
    assert_eq!(before, after, "{name}: comments changed");
    out
}

#[test]
fn bundled_specs_format_to_the_same_spec() {
    for dir in ["specs", "examples"] {
        for path in specs_in(dir) {
            let source = std::fs::read_to_string(&path).expect("readable");
            let files = DiskFiles::beside(&path);
            let name = path.display().to_string();
            assert_formats(&name, &source, &files);
            let (spec, _) = check(&source, &files);
            assert!(spec.is_some(), "{name} checks clean");
        }
    }
}

#[test]
fn ui_cases_that_parse_format_to_the_same_diagnostics() {
    let (mut formatted, mut refused) = (0, 0);
    for path in specs_in("tests/ui") {
        let source = std::fs::read_to_string(&path).expect("readable");
        let files = DiskFiles::beside(&path);
        match format(&source) {
            Err(FormatError::Syntax(d)) => {
                assert!(d.has_errors());
                refused += 1;
            }
            _ => {
                assert_formats(&path.display().to_string(), &source, &files);
                formatted += 1;
            }
        }
    }
    // Most UI cases are about checking, not syntax: they must be exercised here.
    assert!(formatted > 30, "{formatted} formatted, {refused} refused");
    assert!(refused > 0, "syntax-error cases are refused");
}

const SUGARCANE: &str = include_str!("../specs/sugarcane_stl.calib");
const QUICKSTART: &str = include_str!("../specs/quickstart.calib");

/// Text to insert: layout, comments and tokens that may or may not keep the spec valid.
const INSERTS: &[&str] = &[
    " ",
    "  ",
    "\t",
    "\n",
    "\n\n\n",
    "# note\n",
    " # note\n",
    "\r\n",
    ",",
    "(",
    ")",
    "{",
    "}",
];

proptest! {
    #![proptest_config(seeded::config(48))]
    #[test]
    fn formatting_mutated_specs_is_idempotent_and_keeps_their_meaning(
        which in 0..2usize,
        edits in proptest::collection::vec((any::<proptest::sample::Index>(), 0..INSERTS.len()), 1..6),
    ) {
        let mut s = String::from([SUGARCANE, QUICKSTART][which]);
        for (at, ins) in edits {
            let boundaries: Vec<usize> = (0..=s.len()).filter(|&i| s.is_char_boundary(i)).collect();
            let at = boundaries[at.index(boundaries.len())];
            s.insert_str(at, INSERTS[ins]);
        }
        let files = DiskFiles::beside(&Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/x.calib"));
        match format(&s) {
            Err(FormatError::Syntax(_)) => {}
            Err(e) => panic!("{e}"),
            Ok(_) => {
                assert_formats("mutated", &s, &files);
            }
        }
    }
}
