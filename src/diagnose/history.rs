//! The misfit over revisions of a spec: one JSON line per compare or calibration, with the
//! spec's hash (SHA-256 of its source) and the git commit when in a repository. The CLI
//! appends the lines to `<store>/history.jsonl` (one write per line, then fsync); this
//! module builds, parses and tabulates them.

use super::compare::Comparison;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// Seconds since the Unix epoch.
    pub time: u64,
    /// `compare`, `calibrate` or `diagnose`.
    pub kind: String,
    pub spec_file: String,
    pub spec_hash: String,
    pub git_commit: Option<String>,
    pub measurements: usize,
    pub chi2: f64,
    pub nu: usize,
    pub chi2_nu: f64,
    pub rms_relative: f64,
    pub failures: usize,
    /// The parameter point, SI.
    pub point: Vec<(String, f64)>,
}

impl Entry {
    pub fn of(
        c: &Comparison,
        kind: &str,
        spec_file: &str,
        spec_hash: &str,
        git: Option<String>,
        time: u64,
    ) -> Entry {
        Entry {
            time,
            kind: kind.into(),
            spec_file: spec_file.into(),
            spec_hash: spec_hash.into(),
            git_commit: git,
            measurements: c.rows.len(),
            chi2: c.chi2,
            nu: c.nu,
            chi2_nu: c.chi2_nu,
            rms_relative: c.rms_relative,
            failures: c.failures,
            point: c.point.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        }
    }
}

/// The hash of a spec revision: SHA-256 of its source, then of each measurement file it
/// reads (`measure ... from "file"`), as `\0 path \0 length \0 content`, in the order the spec
/// names them. A spec without measurement files hashes as its source alone (the hash of
/// histories written before the files counted).
pub fn spec_hash(source: &str, files: &dyn crate::check::Files) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(source.as_bytes());
    let (file, _) = crate::syntax::parse(source);
    for item in &file.items {
        if let crate::syntax::ast::Item::Measure(m) = item {
            if let crate::syntax::ast::MeasureSource::File(path) = &m.source {
                let text = files.read(&path.value).unwrap_or_default();
                h.update(format!("\0{}\0{}\0", path.value, text.len()).as_bytes());
                h.update(text.as_bytes());
            }
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// A history file as text: a line torn inside a character (a kill during a write) is
/// read with that character replaced, and `true` says so.
pub fn text_of(bytes: &[u8]) -> (String, bool) {
    match String::from_utf8_lossy(bytes) {
        std::borrow::Cow::Borrowed(s) => (s.to_string(), false),
        std::borrow::Cow::Owned(s) => (s, true),
    }
}

/// The entries of a history file; malformed lines (a torn write) are skipped and counted.
pub fn parse(text: &str) -> (Vec<Entry>, usize) {
    let mut bad = 0;
    let entries = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let e = serde_json::from_str::<Entry>(l).ok();
            if e.is_none() {
                bad += 1;
            }
            e
        })
        .collect();
    (entries, bad)
}

/// The entries of one spec file (by its path as given), oldest first.
pub fn of_file<'a>(entries: &'a [Entry], spec_file: &str) -> Vec<&'a Entry> {
    entries
        .iter()
        .filter(|e| e.spec_file == spec_file)
        .collect()
}

/// A table for people: one row per entry, a revision number per distinct spec hash.
pub fn table(entries: &[&Entry]) -> String {
    let mut hashes: Vec<&str> = Vec::new();
    let mut s = format!(
        "{:>4}  {:<10}  {:<12}  {:<9}  {:>10}  {:>4}  {:>8}  {:>7}  {:>8}\n",
        "rev", "kind", "spec", "commit", "chi2", "nu", "chi2/nu", "rms rel", "failures"
    );
    for e in entries {
        if !hashes.contains(&e.spec_hash.as_str()) {
            hashes.push(&e.spec_hash);
        }
        let rev = hashes.iter().position(|h| *h == e.spec_hash).unwrap_or(0) + 1;
        s.push_str(&format!(
            "{:>4}  {:<10}  {:<12}  {:<9}  {:>10.2}  {:>4}  {:>8.2}  {:>6.1}%  {:>5}/{}\n",
            rev,
            e.kind,
            &e.spec_hash[..e.spec_hash.len().min(12)],
            e.git_commit
                .as_deref()
                .map_or("-", |c| &c[..c.len().min(9)]),
            e.chi2,
            e.nu,
            e.chi2_nu,
            100.0 * e.rms_relative,
            e.failures,
            e.measurements
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 16: a line cut inside a multi-byte character (a spec named `tést.calib`) is
    /// read lossily with a warning flag; the other lines still parse.
    #[test]
    fn a_line_torn_inside_a_character_reads_lossily() {
        let mut e = entry();
        e.spec_file = "tést.calib".into();
        let line = serde_json::to_string(&e).unwrap();
        let cut = line.find('é').unwrap() + 1; // inside the two bytes of `é`
        let mut bytes = line.as_bytes()[..cut].to_vec();
        bytes.push(b'\n');
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        assert!(std::str::from_utf8(&bytes).is_err());
        let (text, lossy) = text_of(&bytes);
        assert!(lossy);
        let (v, bad) = parse(&text);
        assert_eq!((v.len(), bad), (1, 1));
        assert_eq!(v[0].spec_file, "tést.calib");
        assert!(!text_of(line.as_bytes()).1);
    }

    struct OneFile(&'static str);
    impl crate::check::Files for OneFile {
        fn exists(&self, _: &str) -> bool {
            true
        }
        fn read(&self, _: &str) -> Option<String> {
            Some(self.0.to_string())
        }
    }

    /// Issue 16: another measurement CSV is another revision; a spec without one hashes as
    /// its source (SHA-256 of the empty text: e3b0c442...).
    #[test]
    fn the_measurement_file_is_part_of_the_spec_hash() {
        let spec = "measure t.y from \"m.csv\"\n";
        let a = spec_hash(spec, &OneFile("value [deg]\n30\n"));
        let b = spec_hash(spec, &OneFile("value [deg]\n31\n"));
        assert_ne!(a, b);
        assert_eq!(a, spec_hash(spec, &OneFile("value [deg]\n30\n")));
        assert!(spec_hash("", &OneFile("x")).starts_with("e3b0c44298fc1c14"));
    }

    fn entry() -> Entry {
        Entry {
            time: 1,
            kind: "compare".into(),
            spec_file: "a.calib".into(),
            spec_hash: "ab".repeat(32),
            git_commit: None,
            measurements: 4,
            chi2: 40.0,
            nu: 4,
            chi2_nu: 10.0,
            rms_relative: 0.1,
            failures: 2,
            point: vec![("mu".into(), 0.5)],
        }
    }

    #[test]
    fn a_torn_line_is_skipped() {
        let e = Entry {
            time: 1,
            kind: "compare".into(),
            spec_file: "a.calib".into(),
            spec_hash: "ab".repeat(32),
            git_commit: None,
            measurements: 4,
            chi2: 40.0,
            nu: 4,
            chi2_nu: 10.0,
            rms_relative: 0.1,
            failures: 2,
            point: vec![("mu".into(), 0.5)],
        };
        let line = serde_json::to_string(&e).unwrap();
        let text = format!("{line}\n{}\n{line}\n", &line[..10]);
        let (v, bad) = parse(&text);
        assert_eq!((v.len(), bad), (2, 1));
        assert!(table(&of_file(&v, "a.calib")).contains("10.00"));
    }
}
