//! The reports' content as a small document (headings, paragraphs, tables, figures),
//! built once from a campaign and rendered to Markdown here and to HTML in `html.rs`.

use super::plots::Plot;
use super::{f4, opt, p_value, short, Provenance};
use crate::run::campaign::{Campaign, DesignRow, StageResult};
use crate::stats::Fit;
use std::fmt::Write;

/// A run of text.
#[derive(Clone, Debug)]
pub(crate) enum Inline {
    Text(String),
    Strong(String),
    Code(String),
}

/// A table: header cells, whether each column is numeric (right-aligned), rows.
#[derive(Clone, Debug)]
pub(crate) struct Table {
    pub header: Vec<String>,
    pub numeric: Vec<bool>,
    pub rows: Vec<Vec<String>>,
}

#[derive(Clone, Debug)]
pub(crate) enum Block {
    /// Level (1–3) and text.
    Heading(u8, String),
    Para(Vec<Inline>),
    /// Items of a bulleted list.
    List(Vec<Vec<Inline>>),
    Table(Table),
    /// A plot, by its index in the plot list.
    Figure(usize),
}

fn t(s: impl Into<String>) -> Inline {
    Inline::Text(s.into())
}

fn para(s: impl Into<String>) -> Block {
    Block::Para(vec![t(s)])
}

impl Table {
    fn new(first: &str) -> Table {
        Table {
            header: vec![first.to_string()],
            numeric: vec![false],
            rows: Vec::new(),
        }
    }
    fn col(&mut self, name: impl Into<String>) -> &mut Self {
        self.header.push(name.into());
        self.numeric.push(true);
        self
    }
}

fn coded_level(v: f64) -> String {
    if v > 0.5 {
        "1"
    } else if v < -0.5 {
        "−1"
    } else {
        "0"
    }
    .into()
}

/// A design with its responses (the study's Tables 2 and 5): one row per run, the factor
/// cells as `levels` prints them.
fn design_table(
    factors: &[String],
    design: &[DesignRow],
    response: &str,
    unit: &str,
    levels: impl Fn(&DesignRow) -> Vec<String>,
) -> Block {
    let mut tb = Table::new("run");
    for f in factors {
        tb.col(f.clone());
    }
    tb.col(format!("{response} ({unit})"));
    for r in design {
        let mut row = vec![r.run.to_string()];
        row.extend(levels(r));
        row.push(f4(r.response));
        tb.rows.push(row);
    }
    Block::Table(tb)
}

fn anova(out: &mut Vec<Block>, fit: &Fit) {
    let mut tb = Table::new("Source");
    tb.col("Sum of squares")
        .col("df")
        .col("Mean square")
        .col("F")
        .col("p");
    for r in &fit.anova {
        tb.rows.push(vec![
            r.source.clone(),
            f4(r.ss),
            r.df.to_string(),
            opt(r.ms),
            opt(r.f),
            p_value(r.p),
        ]);
    }
    out.push(Block::Table(tb));
    let f = &fit.fit;
    out.push(para(format!(
        "Std. dev. {} · mean {} · C.V. {} % · R² {} · adjusted R² {} · predicted R² {} · adequate precision {}",
        opt(f.std_dev),
        f4(f.mean),
        opt(f.cv_percent),
        opt(f.r2),
        opt(f.adj_r2),
        opt(f.pred_r2),
        opt(f.adeq_precision)
    )));
}

fn coefficients(out: &mut Vec<Block>, fit: &Fit) {
    let mut tb = Table::new("Term");
    tb.col("Coded estimate")
        .col("Std. error")
        .col("95 % CI low")
        .col("95 % CI high")
        .col("p")
        .col("VIF")
        .col("Natural");
    for c in &fit.coefficients {
        tb.rows.push(vec![
            c.term.clone(),
            f4(c.coded),
            opt(c.se),
            opt(c.ci_low),
            opt(c.ci_high),
            p_value(c.p),
            opt(c.vif),
            opt(c.natural),
        ]);
    }
    out.push(Block::Table(tb));
}

/// The coded and (with ranges) natural equations, as text lines.
pub(crate) fn equations(response: &str, fit: &Fit) -> Vec<String> {
    let mut coded = format!("Coded: {response} = {}", f4(fit.coefficients[0].coded));
    for c in &fit.coefficients[1..] {
        let _ = write!(
            coded,
            " {} {} {}",
            if c.coded < 0.0 { "−" } else { "+" },
            f4(c.coded.abs()),
            c.term
        );
    }
    let mut lines = vec![coded];
    if let Some(eq) = &fit.natural_equation {
        let mut s = format!("Natural: {response} =");
        for (i, t) in eq.iter().enumerate() {
            let sign = if t.coefficient < 0.0 {
                "−"
            } else if i == 0 {
                ""
            } else {
                "+"
            };
            let name = if t.term == "Intercept" {
                String::new()
            } else {
                format!(" {}", t.term)
            };
            let _ = write!(s, " {sign} {}{name}", f4(t.coefficient.abs()));
        }
        lines.push(s);
    }
    lines
}

fn figures(out: &mut Vec<Block>, plots: &[Plot], stage: &str) {
    for (i, p) in plots.iter().enumerate() {
        if p.stage == stage {
            out.push(Block::Figure(i));
        }
    }
}

/// The document of a campaign; `plots` are referred to by index.
pub(crate) fn document(c: &Campaign, p: &Provenance, plots: &[Plot]) -> Vec<Block> {
    let mut out = vec![Block::Heading(1, p.study.clone())];
    out.push(Block::Para(vec![
        t("Spec "),
        Inline::Code(p.spec_file.clone()),
        t(" (sha256 "),
        Inline::Code(p.spec_hash[..12.min(p.spec_hash.len())].to_string()),
        t(format!(
            "), {} fidelity, seed {}, {}{}.",
            p.fidelity,
            p.seed,
            p.engine_version,
            p.git_commit
                .as_ref()
                .map_or(String::new(), |g| format!(", commit {g}"))
        )),
    ]));
    out.push(Block::List(
        c.objectives
            .iter()
            .map(|o| {
                let m = o.target.map_or("no measurement".to_string(), |v| {
                    format!("measured {} {}", f4(v), o.unit)
                });
                vec![
                    t("objective: "),
                    Inline::Code(o.label()),
                    t(format!(" ({m})")),
                ]
            })
            .collect(),
    ));
    for st in &c.stages {
        match st {
            StageResult::Screen {
                response,
                unit,
                factors,
                design,
                alpha,
                significant,
                fit,
            } => {
                out.push(Block::Heading(
                    2,
                    format!("Screening (Plackett–Burman, {} runs)", design.len()),
                ));
                out.push(design_table(factors, design, response, unit, |r| {
                    r.coded.iter().map(|v| coded_level(*v)).collect()
                }));
                out.push(Block::Heading(3, "ANOVA of the main-effect model".into()));
                anova(&mut out, fit);
                out.push(Block::Para(vec![
                    t(format!("Significant at p < {alpha}: ")),
                    Inline::Strong(if significant.is_empty() {
                        "none".to_string()
                    } else {
                        significant.join(", ")
                    }),
                ]));
                figures(&mut out, plots, "screen");
            }
            StageResult::Climb {
                response,
                unit,
                factors,
                steps,
                best_step,
                ..
            } => {
                out.push(Block::Heading(2, "Steepest climb".into()));
                let mut tb = Table::new("step");
                for f in factors {
                    tb.col(f.clone());
                }
                tb.col(format!("{response} ({unit})"))
                    .col("relative error (%)");
                for st in steps {
                    let mut row = vec![st.step.to_string()];
                    row.extend(st.factors.values().map(|v| f4(*v)));
                    row.push(f4(st.response));
                    row.push(opt(st.relative_error_percent));
                    tb.rows.push(row);
                }
                out.push(Block::Table(tb));
                out.push(Block::Para(vec![
                    t("Best step: "),
                    Inline::Strong(best_step.to_string()),
                ]));
                figures(&mut out, plots, "climb");
            }
            StageResult::Surface {
                response,
                unit,
                factors,
                ranges,
                design,
                fit,
                reduced,
                removed,
                alpha,
            } => {
                out.push(Block::Heading(
                    2,
                    format!("Response surface ({} runs)", design.len()),
                ));
                let mut tb = Table::new("factor");
                tb.col("coded −1").col("coded +1");
                for (f, r) in factors.iter().zip(ranges) {
                    tb.rows.push(vec![f.clone(), f4(r.low), f4(r.high)]);
                }
                out.push(Block::Table(tb));
                out.push(design_table(factors, design, response, unit, |r| {
                    r.natural.iter().map(|v| f4(*v)).collect()
                }));
                out.push(Block::Heading(3, "ANOVA of the quadratic model".into()));
                anova(&mut out, fit);
                coefficients(&mut out, fit);
                out.extend(equations(response, fit).into_iter().map(para));
                out.push(Block::Heading(
                    3,
                    format!(
                        "Reduced model (backward, alpha {alpha}; removed: {})",
                        if removed.is_empty() {
                            "none".to_string()
                        } else {
                            removed.join(", ")
                        }
                    ),
                ));
                anova(&mut out, reduced);
                coefficients(&mut out, reduced);
                out.extend(equations(response, reduced).into_iter().map(para));
                figures(&mut out, plots, "surface");
            }
            StageResult::Optimise {
                factors,
                goals,
                solutions,
                solution_set_dimension,
                notes,
            } => {
                out.push(Block::Heading(2, "Optimisation".into()));
                let mut tb = Table::new("#");
                for f in factors.iter().chain(goals) {
                    tb.col(f.clone());
                }
                tb.col("desirability");
                for (i, sol) in solutions.iter().take(10).enumerate() {
                    let mut row = vec![(i + 1).to_string()];
                    row.extend(sol.factors.values().map(|v| f4(*v)));
                    row.extend(sol.predicted.values().map(|v| f4(*v)));
                    row.push(format!("{:.3}", sol.desirability));
                    tb.rows.push(row);
                }
                out.push(Block::Table(tb));
                if let Some(d) = solution_set_dimension {
                    out.push(para(format!("The targets are met on a {d}-dimensional set of parameter points: these solutions are samples of it, not a unique optimum.")));
                }
                out.extend(notes.iter().map(para));
            }
            StageResult::Verify {
                response,
                unit,
                factors,
                runs,
                mean,
                predicted,
                target,
                relative_error_percent,
                tolerance_percent,
                passed,
                prediction_level,
                prediction_interval,
                inside_prediction_interval,
            } => {
                out.push(Block::Heading(2, "Verification".into()));
                let fs: Vec<String> = factors
                    .iter()
                    .map(|(k, v)| format!("{k} = {}", f4(*v)))
                    .collect();
                out.push(para(format!(
                    "At {}: {} runs of {response}: {} {unit}.",
                    fs.join(", "),
                    runs.len(),
                    runs.iter().map(|v| f4(*v)).collect::<Vec<_>>().join(", ")
                )));
                out.push(Block::Para(vec![
                    t(format!(
                        "Mean {} {unit} (predicted {}, target {}); relative error {} % against a tolerance of {} %: ",
                        f4(*mean),
                        opt(*predicted),
                        opt(*target),
                        opt(*relative_error_percent),
                        f4(*tolerance_percent),
                    )),
                    Inline::Strong(
                        match passed {
                            Some(true) => "passed",
                            Some(false) => "failed",
                            None => "no target",
                        }
                        .into(),
                    ),
                    t("."),
                ]));
                let level = short(100.0 * prediction_level);
                out.push(match (prediction_interval, inside_prediction_interval) {
                    (Some([lo, hi]), Some(inside)) => Block::Para(vec![
                        t(format!(
                            "{level} % prediction interval of the reduced model for the mean of {} runs: {} .. {} {unit}; the mean is ",
                            runs.len(),
                            f4(*lo),
                            f4(*hi)
                        )),
                        Inline::Strong(if *inside { "inside" } else { "outside" }.into()),
                        t("."),
                    ]),
                    _ => para("No prediction interval: the reduced model has no residual degrees of freedom."),
                });
                figures(&mut out, plots, "verify");
            }
        }
    }
    if let Some(why) = &c.stopped {
        out.push(Block::Heading(2, "Stopped".into()));
        out.push(para(why.clone()));
    }
    // Runs that reached their maximum time unsettled: their responses may still be moving.
    let unsettled: Vec<Vec<Inline>> = c
        .runs
        .iter()
        .filter(|r| r.unsettled)
        .map(|r| {
            vec![
                t(format!(
                    "{} run {} ({}, seed {}): ",
                    r.stage, r.run, r.test, r.seed
                )),
                Inline::Code(r.hash[..r.hash.len().min(12)].to_string()),
            ]
        })
        .collect();
    if !unsettled.is_empty() {
        out.push(Block::Heading(2, "Unsettled runs".into()));
        out.push(para(format!(
            "{} run(s) reached their maximum time before settling (their `end settled(...)` or `converged(...)` criterion unmet): a longer `max`, a `sink`, or `settled(on ...)` over what is measured may let them settle.",
            unsettled.len()
        )));
        out.push(Block::List(unsettled));
    }
    out
}

fn md_inline(s: &mut String, parts: &[Inline]) {
    for p in parts {
        match p {
            Inline::Text(x) => s.push_str(x),
            Inline::Strong(x) => {
                let _ = write!(s, "**{x}**");
            }
            Inline::Code(x) => {
                let _ = write!(s, "`{x}`");
            }
        }
    }
}

/// Markdown of a document; figures link the plot files (relative to the report).
pub(crate) fn to_markdown(doc: &[Block], plots: &[Plot]) -> String {
    let mut s = String::new();
    for b in doc {
        match b {
            Block::Heading(level, text) => {
                let _ = writeln!(s, "{} {text}\n", "#".repeat(*level as usize));
            }
            Block::Para(parts) => {
                md_inline(&mut s, parts);
                s.push_str("\n\n");
            }
            Block::List(items) => {
                for it in items {
                    s.push_str("- ");
                    md_inline(&mut s, it);
                    s.push('\n');
                }
                s.push('\n');
            }
            Block::Table(tb) => {
                let cell = |c: &str| c.replace('|', "\\|");
                let _ = writeln!(
                    s,
                    "| {} |",
                    tb.header
                        .iter()
                        .map(|h| cell(h))
                        .collect::<Vec<_>>()
                        .join(" | ")
                );
                let _ = writeln!(
                    s,
                    "|{}",
                    tb.numeric
                        .iter()
                        .map(|n| if *n { "---:|" } else { "---|" })
                        .collect::<String>()
                );
                for r in &tb.rows {
                    let _ = writeln!(
                        s,
                        "| {} |",
                        r.iter().map(|c| cell(c)).collect::<Vec<_>>().join(" | ")
                    );
                }
                s.push('\n');
            }
            Block::Figure(i) => {
                if let Some(p) = plots.get(*i) {
                    let _ = writeln!(s, "![{}]({})\n", p.title, p.file);
                }
            }
        }
    }
    s
}
