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
