//! Reports of a campaign: `report.json` (the contract other tools read), `report.md`
//! (tables laid out like the reference study's), `report.html` (the same with the plots
//! inlined, one self-contained page), the SVG plots, `runs.csv`. Pure: each returns
//! text; the CLI writes the files.

pub mod diagnostics;
mod diagplots;
mod doc;
mod html;
pub mod pile;
pub mod plots;

pub use html::html;
pub use plots::{plots, Plot};

use crate::check::Spec;
use crate::run::campaign::{Campaign, StageResult};
use indexmap::IndexMap;
use serde::Serialize;
use std::fmt::Write;

pub const SCHEMA_VERSION: u32 = 1;

/// Where the numbers came from.
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    pub calib_version: String,
    pub engine_version: String,
    pub spec_file: String,
    /// SHA-256 of the spec text.
    pub spec_hash: String,
    pub study: String,
    pub seed: u64,
    pub fidelity: String,
    /// The git commit of the spec's repository, when it is in one.
    pub git_commit: Option<String>,
}

/// A parameter as the plots label it: its description and the unit of its values.
#[derive(Clone, Debug, Default)]
pub struct FactorInfo {
    pub label: String,
    pub unit: String,
}

/// Descriptions and units of the spec's parameters, for axis labels.
pub fn factor_info(spec: &Spec) -> IndexMap<String, FactorInfo> {
    spec.parameters
        .iter()
        .map(|(name, p)| {
            (
                name.clone(),
                FactorInfo {
                    label: p.label.clone(),
                    unit: crate::plan::parameter_unit(spec, name).0,
                },
            )
        })
        .collect()
}

/// `report.md`: the tables, equations and verification; figures link `plots` by file.
pub fn markdown(c: &Campaign, p: &Provenance, plots: &[Plot]) -> String {
    doc::to_markdown(&doc::document(c, p, plots), plots)
}

#[derive(Serialize)]
struct Report<'a> {
    schema_version: u32,
    provenance: &'a Provenance,
    objectives: &'a [crate::plan::Objective],
    stages: &'a [StageResult],
    stopped: &'a Option<String>,
    /// How the campaign ended: verified, failed, unverified, stopped, no verification.
    verdict: &'a crate::run::campaign::Verdict,
    runs: &'a [crate::run::campaign::RunRow],
    /// Design-Expert's diagnostics of the screen's and the surface's models.
    diagnostics: Vec<diagnostics::ModelDiagnostics>,
}

/// `report.json`.
pub fn json(c: &Campaign, p: &Provenance) -> Result<String, String> {
    let r = Report {
        schema_version: SCHEMA_VERSION,
        provenance: p,
        objectives: &c.objectives,
        stages: &c.stages,
        stopped: &c.stopped,
        verdict: &c.verdict,
        runs: &c.runs,
        diagnostics: diagnostics::diagnostics(c),
    };
    serde_json::to_string_pretty(&r)
        .map(|s| s + "\n")
        .map_err(|e| e.to_string())
}

/// The response names of the runs, in order of first appearance, with their analysis
/// units (from the objectives).
pub(crate) fn run_responses(c: &Campaign) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for r in &c.runs {
        for k in r.responses.keys() {
            if !out.iter().any(|(n, _)| n == k) {
                let unit = c
                    .objectives
                    .iter()
                    .find(|o| &o.response == k && o.test == r.test)
                    .map_or(String::new(), |o| o.unit.clone());
                out.push((k.clone(), unit));
            }
        }
    }
    out
}

/// Each run's number within its stage, in the order the stage ran them (a calibration's
/// rounds continue its numbering, as its table of runs does).
pub(crate) fn run_numbers(c: &Campaign) -> Vec<usize> {
    let mut seen: IndexMap<&str, usize> = IndexMap::new();
    c.runs
        .iter()
        .map(|r| {
            let n = seen.entry(r.stage.as_str()).or_insert(0);
            *n += 1;
            *n
        })
        .collect()
}

/// The stage factors of the runs, in order of first appearance.
pub(crate) fn run_factors(c: &Campaign) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in &c.runs {
        for k in r.factors.keys() {
            if !out.contains(k) {
                out.push(k.clone());
            }
        }
    }
    out
}

/// `name (unit)`, or the name alone without a unit.
fn with_unit(name: &str, unit: &str) -> String {
    if unit.is_empty() {
        name.to_string()
    } else {
        format!("{name} ({unit})")
    }
}

/// A number for a CSV: `digits` significant digits, trailing zeros dropped, ASCII.
pub(crate) fn sig(v: f64, digits: i32) -> String {
    if v.is_finite() {
        crate::units::sig(v, digits)
    } else {
        String::new()
    }
}

/// A value to the precision its uncertainty supports: the uncertainty to 2 significant
/// digits and the value to the same decimal place; 6 significant digits without one.
pub(crate) fn with_uncertainty(v: f64, u: Option<f64>) -> (String, String) {
    match u.filter(|u| *u > 0.0 && u.is_finite()) {
        Some(u) => {
            let place = u.log10().floor() as i32 - 1;
            let d = (-place).max(0) as usize;
            (format!("{v:.d$}"), format!("{u:.d$}"))
        }
        None => (sig(v, 6), String::new()),
    }
}

/// `runs.csv`: one row per run, units in the header, values at their meaningful
/// precision (a response to its uncertainty, else 6 significant digits; report.json
/// keeps every value at full precision). Wall time and whether the store held the run
/// are here and only here: the other reports do not depend on them.
pub fn runs_csv(c: &Campaign, info: &IndexMap<String, FactorInfo>) -> String {
    let factors = run_factors(c);
    let responses = run_responses(c);
    let mut s = String::from("stage,run,test,seed");
    for f in &factors {
        let unit = info.get(f).map_or("", |i| i.unit.as_str());
        s += &format!(",{}", csv_cell(&with_unit(f, unit)));
    }
    for (r, unit) in &responses {
        s += &format!(
            ",{},{}",
            csv_cell(&with_unit(r, unit)),
            csv_cell(&with_unit(&format!("{r} uncertainty"), unit))
        );
    }
    s += ",particles,simulated_time (s),status,unsettled,cached,wall_time (s),hash\n";
    for (r, n) in c.runs.iter().zip(run_numbers(c)) {
        let _ = write!(s, "{},{n},{},{}", r.stage, r.test, r.seed);
        for f in &factors {
            s += &format!(
                ",{}",
                r.factors.get(f).map_or(String::new(), |v| sig(*v, 6))
            );
        }
        for (k, _) in &responses {
            let (v, u) = match r.responses.get(k).copied().flatten() {
                Some(v) => with_uncertainty(v, r.uncertainties.get(k).copied()),
                None => (String::new(), String::new()),
            };
            let _ = write!(s, ",{v},{u}");
        }
        // `unsettled` true: the run reached its maximum time unsettled.
        let _ = writeln!(
            s,
            ",{},{},{},{},{},{:.3},{}",
            r.particles.map_or(String::new(), |p| p.to_string()),
            r.simulated_s.map_or(String::new(), |t| sig(t, 6)),
            csv_cell(&r.status),
            r.unsettled,
            r.cached,
            r.wall_s,
            r.hash
        );
    }
    s
}

/// A CSV cell, quoted when it holds a comma or a quote.
fn csv_cell(v: &str) -> String {
    if v.contains([',', '"', '\n']) {
        format!("\"{}\"", v.replace('"', "\"\"").replace('\n', " "))
    } else {
        v.to_string()
    }
}

/// Four significant digits (scientific outside 1e-3 .. 1e4), negative numbers with the
/// typographic minus sign (U+2212) that the equations use. The number of decimals
/// follows the value rounded to four digits: 0.99999 is "1.000", as 1.0 is.
pub(crate) fn f4(v: f64) -> String {
    let s = if v == 0.0 {
        "0".to_string()
    } else if v.abs() >= 1e4 || v.abs() < 1e-3 {
        format!("{v:.3e}")
    } else {
        let digits = |x: f64| (4 - (x.abs().log10().floor() as i32 + 1)).max(0);
        let d = digits(v);
        let rounded: f64 = format!("{v:.*}", d as usize).parse().unwrap_or(v);
        let d = if rounded != 0.0 { digits(rounded) } else { d };
        format!("{v:.*}", d as usize)
    };
    minus(s)
}

/// Text of a number with U+2212 for the ASCII minus (also in an exponent).
pub(crate) fn minus(s: String) -> String {
    if s.contains('-') {
        s.replace('-', "\u{2212}")
    } else {
        s
    }
}

/// A round number (a tick, a level) printed short: up to 6 decimals, trailing zeros and
/// −0 dropped; [`f4`] when that is still long.
pub(crate) fn short(v: f64) -> String {
    let v = if v.abs() < 1e-12 { 0.0 } else { v };
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    if s.len() > 8 {
        f4(v)
    } else {
        minus(s)
    }
}

pub(crate) fn p_value(p: Option<f64>) -> String {
    match p {
        None => "".into(),
        Some(p) if p < 1e-4 => "< 0.0001".into(),
        Some(p) => format!("{p:.4}"),
    }
}

pub(crate) fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), f4)
}
