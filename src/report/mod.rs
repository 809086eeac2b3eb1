//! Reports of a campaign: `report.json` (the contract other tools read), `report.md`
//! (tables laid out like the reference study's), `report.html` (the same with the plots
//! inlined, one self-contained page), the SVG plots, `runs.csv`. Pure: each returns
//! text; the CLI writes the files.

mod doc;
mod html;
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
    runs: &'a [crate::run::campaign::RunRow],
}

/// `report.json`.
pub fn json(c: &Campaign, p: &Provenance) -> Result<String, String> {
    let r = Report {
        schema_version: SCHEMA_VERSION,
        provenance: p,
        objectives: &c.objectives,
        stages: &c.stages,
        stopped: &c.stopped,
        runs: &c.runs,
    };
    serde_json::to_string_pretty(&r)
        .map(|s| s + "\n")
        .map_err(|e| e.to_string())
}

/// `runs.csv`: one row per run.
pub fn runs_csv(c: &Campaign) -> String {
    let mut factors: Vec<String> = Vec::new();
    let mut responses: Vec<String> = Vec::new();
    for r in &c.runs {
        for k in r.factors.keys() {
            if !factors.contains(k) {
                factors.push(k.clone());
            }
        }
        for k in r.responses.keys() {
            if !responses.contains(k) {
                responses.push(k.clone());
            }
        }
    }
    let mut s = String::from("stage,run,test,seed");
    for f in &factors {
        s += &format!(",{f}");
    }
    for r in &responses {
        s += &format!(",{r}");
    }
    s += ",status,unsettled,cached,wall_s,hash\n";
    for r in &c.runs {
        let _ = write!(s, "{},{},{},{}", r.stage, r.run, r.test, r.seed);
        for f in &factors {
            s += &format!(
                ",{}",
                r.factors.get(f).map_or(String::new(), |v| format!("{v}"))
            );
        }
        for k in &responses {
            s += &format!(
                ",{}",
                r.responses
                    .get(k)
                    .copied()
                    .flatten()
                    .map_or(String::new(), |v| format!("{v}"))
            );
        }
        let status = if r.status.contains(',') {
            format!("\"{}\"", r.status.replace('"', "'"))
        } else {
            r.status.clone()
        };
        // `true`: the run reached its maximum time unsettled.
        let _ = writeln!(
            s,
            ",{status},{},{},{:.3},{}",
            r.unsettled, r.cached, r.wall_s, r.hash
        );
    }
    s
}

/// Four significant digits (scientific outside 1e-3 .. 1e4).
pub(crate) fn f4(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-3 {
        format!("{v:.4e}")
    } else {
        let d = (4 - (v.abs().log10().floor() as i32 + 1)).max(0) as usize;
        format!("{v:.d$}")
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
        s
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
