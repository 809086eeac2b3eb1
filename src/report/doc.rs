//! The reports' content as a small document (headings, paragraphs, tables, figures),
//! built once from a campaign and rendered to Markdown here and to HTML in `html.rs`.

use super::diagnostics::{self, ModelDiagnostics};
use super::plots::Plot;
use super::{f4, opt, p_value, short, Provenance};
use crate::run::campaign::{CalibrateOut, Campaign, DesignRow, StageResult};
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
    // An undefined statistic says why (the fit's note), never a blank.
    let or_why = |v: Option<f64>, keys: &[&str]| {
        v.map_or_else(
            || {
                fit.notes
                    .iter()
                    .find(|n| keys.iter().any(|k| n.contains(k)))
                    .map_or("undefined".to_string(), |n| format!("undefined ({n})"))
            },
            f4,
        )
    };
    let residual = ["degrees of freedom", "fits exactly"];
    out.push(para(format!(
        "Std. dev. {} · mean {} · C.V. {} % · R² {} · adjusted R² {} · predicted R² {} · adequate precision {}",
        or_why(f.std_dev, &residual),
        f4(f.mean),
        or_why(f.cv_percent, &residual),
        or_why(f.r2, &residual),
        or_why(f.adj_r2, &residual),
        or_why(f.pred_r2, &["predicted R²"]),
        or_why(f.adeq_precision, &residual)
    )));
    let notes: Vec<Vec<Inline>> = fit
        .notes
        .iter()
        .filter(|n| !n.contains("predicted R²"))
        .map(|n| vec![t(format!("Note: {n}."))])
        .collect();
    if !notes.is_empty() {
        out.push(Block::List(notes));
    }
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
            let sign = if sign.is_empty() {
                String::new()
            } else {
                format!(" {sign}")
            };
            let _ = write!(s, "{sign} {}{name}", f4(t.coefficient.abs()));
        }
        lines.push(s);
    }
    lines
}

/// How the relative errors are defined.
const RELATIVE_ERROR: &str = "Relative error: |y − target| / target, the distance to the measurement as a fraction of it (used to pick the best step and to pass the verification). The study's Table 4 divides by the simulated value instead, |y − target| / y; both are shown.";

/// The study's relative error (its Table 4): |y − target| / y, percent.
pub(crate) fn study_error(y: f64, target: Option<f64>) -> Option<f64> {
    target
        .map(|t| 100.0 * (y - t).abs() / y.abs())
        .filter(|v| v.is_finite())
}

/// Design-Expert's diagnostics report: the influence measures of each run, with the
/// limits the plots draw, and the Box–Cox advice.
fn influence(out: &mut Vec<Block>, fit: &Fit, d: Option<&ModelDiagnostics>) {
    out.push(Block::Heading(3, "Diagnostics of the reduced model".into()));
    let mut tb = Table::new("run");
    tb.col("actual")
        .col("predicted")
        .col("residual")
        .col("leverage")
        .col("int. studentized")
        .col("ext. studentized")
        .col("Cook's distance")
        .col("DFFITS");
    for r in &fit.runs {
        tb.rows.push(vec![
            r.run.to_string(),
            f4(r.actual),
            f4(r.predicted),
            f4(r.residual),
            f4(r.leverage),
            opt(r.student_int),
            opt(r.student_ext),
            opt(r.cooks),
            opt(r.dffits),
        ]);
    }
    out.push(Block::Table(tb));
    let Some(d) = d else { return };
    let flagged: Vec<String> = fit
        .runs
        .iter()
        .filter(|r| r.student_ext.is_some_and(|t| t.abs() > d.student_limit))
        .map(|r| r.run.to_string())
        .collect();
    out.push(para(format!(
        "Limits: |ext. studentized| {} ({}), leverage 2p/n = {}, Cook's distance {}, |DFFITS| 2√(p/n) = {}.",
        f4(d.student_limit),
        if flagged.is_empty() {
            "no run beyond".to_string()
        } else {
            format!("beyond: run {}", flagged.join(", "))
        },
        f4(d.leverage_limit),
        f4(d.cooks_limit),
        f4(d.dffits_limit)
    )));
    out.push(para(match &d.box_cox {
        Some(b) => format!(
            "Box–Cox: best λ {} ({} % interval {} .. {}); the model as fitted (λ = 1) is {}.",
            short(b.best),
            short(100.0 * b.level),
            short(b.ci[0]),
            short(b.ci[1]),
            if b.current_inside {
                "inside it: no transform recommended"
            } else {
                "outside it: a power transform of the response would fit better"
            }
        ),
        None => "Box–Cox: not computed (a response is not positive or the residual has no degrees of freedom).".into(),
    }));
}

/// Every simulation of the campaign: status, size, simulated time, responses with their
/// uncertainties. Wall time is in runs.csv only (this report must not depend on timing).
fn runs(out: &mut Vec<Block>, c: &Campaign) {
    if c.runs.is_empty() {
        return;
    }
    out.push(Block::Heading(2, format!("Runs ({})", c.runs.len())));
    let factors = super::run_factors(c);
    let responses = super::run_responses(c);
    let mut tb = Table::new("stage");
    tb.col("run");
    tb.numeric[1] = true;
    for f in &factors {
        tb.col(f.clone());
    }
    for (r, unit) in &responses {
        tb.col(if unit.is_empty() {
            r.clone()
        } else {
            format!("{r} ({unit})")
        });
    }
    tb.col("particles").col("simulated (s)");
    tb.header.push("status".into());
    tb.numeric.push(false);
    for (r, n) in c.runs.iter().zip(super::run_numbers(c)) {
        let mut row = vec![r.stage.clone(), n.to_string()];
        row.extend(
            factors
                .iter()
                .map(|f| r.factors.get(f).map_or(String::new(), |v| f4(*v))),
        );
        for (k, _) in &responses {
            row.push(match r.responses.get(k).copied().flatten() {
                None => String::new(),
                Some(v) => {
                    let (v, u) = super::with_uncertainty(v, r.uncertainties.get(k).copied());
                    let v = super::minus(v);
                    if u.is_empty() {
                        v
                    } else {
                        format!("{v} ± {u}")
                    }
                }
            });
        }
        row.push(r.particles.map_or("—".into(), |p| p.to_string()));
        row.push(r.simulated_s.map_or("—".into(), f4));
        row.push(r.status.clone());
        tb.rows.push(row);
    }
    out.push(Block::Table(tb));
    out.push(para("± is the response's standard uncertainty where its measurement gives one (the repose angle: the spread of its azimuth sectors and the flank fit's error). Particles and simulated time are those of the built-in engine's runs (— for recorded and external backends). The wall time of each run and whether it came from the store are in runs.csv; every value at full precision is in report.json."));
}

/// What the pile figures show.
const PILES: &str = "The final state of the centre run and of the verification runs. Above, every sphere seen from the side (projected on the vertical plane of the view through the pile axis; one disc per half-diameter cell), coloured by height, with the fitted flank line at the measured angle on both sides. Below, the mean radial profile the angle is measured on: the surface height in each radial bin, averaged over the azimuth sectors, the flank range the line was fitted over (from the end of the cap to the start of the foot), and the pile height (grey). The angle is the mean over the sectors, ± its standard uncertainty.";

fn figures(out: &mut Vec<Block>, plots: &[Plot], stage: &str) {
    for (i, p) in plots.iter().enumerate() {
        if p.stage == stage {
            out.push(Block::Figure(i));
        }
    }
}

/// The document of a campaign; `plots` are referred to by index.
pub(crate) fn document(c: &Campaign, p: &Provenance, plots: &[Plot]) -> Vec<Block> {
    let diag = diagnostics::diagnostics(c);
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
    let v = &c.verdict;
    let head = match v.status.as_str() {
        "verified" => "Verified",
        "failed" => "Verification failed",
        "unverified" => "Not verified",
        "stopped" => "Stopped early",
        _ => "No verification",
    };
    out.push(Block::Para(vec![
        Inline::Strong(format!("{head}.")),
        t(format!(" {}", v.message)),
    ]));
    for st in &c.stages {
        match st {
            StageResult::Calibrate(cal) => calibration(&mut out, cal, plots),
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
                target,
            } => {
                out.push(Block::Heading(2, "Steepest climb".into()));
                let mut tb = Table::new("step");
                for f in factors {
                    tb.col(f.clone());
                }
                tb.col(format!("{response} ({unit})"))
                    .col("|y − target| / target (%)")
                    .col("|y − target| / y (%)");
                for st in steps {
                    let mut row = vec![st.step.to_string()];
                    row.extend(st.factors.values().map(|v| f4(*v)));
                    row.push(f4(st.response));
                    row.push(opt(st.relative_error_percent));
                    row.push(opt(study_error(st.response, *target)));
                    tb.rows.push(row);
                }
                out.push(Block::Table(tb));
                out.push(para(RELATIVE_ERROR));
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
                warnings,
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
                if !warnings.is_empty() {
                    out.push(Block::Heading(3, "Model adequacy".into()));
                    out.push(Block::List(
                        warnings
                            .iter()
                            .map(|w| vec![Inline::Strong("Warning: ".into()), t(w.clone())])
                            .collect(),
                    ));
                }
                influence(
                    &mut out,
                    reduced,
                    diag.iter().find(|d| d.stage == "surface"),
                );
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
                // The optimiser's notes already say it when it found a set.
                if let Some(d) = solution_set_dimension
                    .filter(|_| !notes.iter().any(|n| n.contains("-dimensional set")))
                {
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
                measurement_u,
                noise_sd,
                consistent,
                from_calibration,
                others,
            } => {
                out.push(Block::Heading(2, "Verification".into()));
                if *from_calibration {
                    out.push(para(
                        "These are the calibration's own verifying runs (no new runs).",
                    ));
                }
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
                        "Mean {} {unit} (predicted {}, target {}); relative error |mean − target| / target {} % against a tolerance of {} % (the study's |mean − target| / mean: {} %): ",
                        f4(*mean),
                        opt(*predicted),
                        opt(*target),
                        opt(*relative_error_percent),
                        f4(*tolerance_percent),
                        opt(study_error(*mean, *target)),
                    )),
                    Inline::Strong(
                        match (passed, others.is_empty()) {
                            (None, _) => "no target",
                            (Some(p), true) => pass_word(*p),
                            // this target's own test; `passed` needs every target
                            (Some(_), false) => pass_word(
                                relative_error_percent.is_some_and(|r| r <= *tolerance_percent)
                                    && *consistent != Some(false),
                            ),
                        }
                        .into(),
                    ),
                    t("."),
                ]));
                if !others.is_empty() {
                    let mut tb = Table::new("target");
                    tb.col("runs")
                        .col("mean")
                        .col("measured")
                        .col("off (%)")
                        .col("band")
                        .col("result");
                    for o in others {
                        let c = &o.check;
                        tb.rows.push(vec![
                            c.label.clone(),
                            c.runs.iter().map(|v| f4(*v)).collect::<Vec<_>>().join(", "),
                            format!("{} {}", f4(c.mean), o.unit),
                            format!("{} {}", f4(c.target), o.unit),
                            f4(c.relative_error_percent),
                            format!("± {} {}", f4(c.band), o.unit),
                            pass_word(c.passed).into(),
                        ]);
                    }
                    out.push(para("The other measured targets, tested the same way (the verification passes only if every target does):"));
                    out.push(Block::Table(tb));
                    out.push(Block::Para(vec![
                        t("Every target: "),
                        Inline::Strong(pass_word(*passed == Some(true)).into()),
                        t("."),
                    ]));
                }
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
                    _ if *from_calibration => para("No prediction interval: the point comes from the calibration's surrogates, not a regression."),
                    _ => para("No prediction interval: the reduced model has no residual degrees of freedom."),
                });
                if let (Some(ok), Some(s)) = (consistent, noise_sd) {
                    out.push(para(format!(
                        "Against the measurement's uncertainty (u = {} {unit}, run-to-run sd {} {unit}): the mean is {}.",
                        f4(*measurement_u),
                        f4(*s),
                        if *ok { "consistent with it" } else { "significantly different (t-test, 95 %)" }
                    )));
                }
                figures(&mut out, plots, "verify");
            }
        }
    }
    if plots.iter().any(|p| p.stage == "pile") {
        out.push(Block::Heading(2, "Piles".into()));
        out.push(para(PILES));
        figures(&mut out, plots, "pile");
    }
    runs(&mut out, c);
    if let Some(why) = &c.stopped {
        out.push(Block::Heading(2, "Stopped".into()));
        out.push(para(why.clone()));
    }
    // Runs that reached their maximum time unsettled: their responses may still be moving.
    let unsettled: Vec<Vec<Inline>> = c
        .runs
        .iter()
        .zip(super::run_numbers(c))
        .filter(|(r, _)| r.unsettled)
        .map(|(r, n)| {
            vec![
                t(format!(
                    "{} run {n} ({}, seed {}): ",
                    r.stage, r.test, r.seed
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

/// A calibration: what it aimed at, each round's runs, each verification, the point and
/// the solution set.
fn calibration(out: &mut Vec<Block>, c: &CalibrateOut, plots: &[Plot]) {
    let title = if c.follow_up {
        "Follow-up calibration"
    } else {
        "Calibration"
    };
    out.push(Block::Heading(
        2,
        format!(
            "{title} (Gaussian-process surrogates, {} of {} runs)",
            c.runs_used, c.budget
        ),
    ));
    if c.follow_up {
        out.push(para("The verification failed, so the campaign went on: a calibration that starts from every run of the surface and the verification."));
    }
    let mut tb = Table::new("target");
    tb.col("measured")
        .col("u")
        .col("unit")
        .col("run-to-run sd")
        .col("predicted at the point");
    for (i, tg) in c.targets.iter().enumerate() {
        tb.rows.push(vec![
            tg.label.clone(),
            f4(tg.value),
            f4(tg.u),
            c.units.get(i).cloned().unwrap_or_default(),
            c.noise_sd.get_index(i).map_or("—".into(), |(_, v)| f4(*v)),
            c.predicted.get_index(i).map_or("—".into(), |(_, v)| f4(*v)),
        ]);
    }
    out.push(Block::Table(tb));
    let mut tb = Table::new("run");
    tb.col("round");
    tb.numeric.push(false);
    tb.header.push("purpose".into());
    for f in &c.factors {
        tb.col(f.clone());
    }
    for tg in &c.targets {
        tb.col(tg.label.clone());
    }
    for (i, r) in c.history.iter().enumerate() {
        let mut row = vec![(i + 1).to_string(), r.round.to_string()];
        row.push(
            match r.purpose {
                crate::calibrate::Purpose::Prior => "earlier stage",
                crate::calibrate::Purpose::Initial => "start design",
                crate::calibrate::Purpose::Search => "search",
                crate::calibrate::Purpose::Verify => "verification",
            }
            .into(),
        );
        row.extend(r.factors.values().map(|v| f4(*v)));
        row.extend(r.values.iter().map(|v| f4(*v)));
        tb.rows.push(row);
    }
    out.push(Block::Table(tb));
    for (k, v) in c.verifications.iter().enumerate() {
        let fs: Vec<String> = v
            .factors
            .iter()
            .map(|(n, x)| format!("{n} = {}", f4(*x)))
            .collect();
        let mut items = Vec::new();
        for (i, tc) in v.targets.iter().enumerate() {
            let unit = c.units.get(i).cloned().unwrap_or_default();
            items.push(vec![t(format!(
                "{}: runs {} {unit}, mean {} against {} (relative error {} %, band ± {} {unit}; within tolerance: {}, consistent with the measurement: {})",
                tc.label,
                tc.runs.iter().map(|x| f4(*x)).collect::<Vec<_>>().join(", "),
                f4(tc.mean),
                f4(tc.target),
                f4(tc.relative_error_percent),
                f4(tc.band),
                if tc.within_tolerance { "yes" } else { "no" },
                if tc.consistent { "yes" } else { "no" },
            ))]);
        }
        out.push(Block::Para(vec![
            t(format!(
                "Verification {} at {} (predicted probability to pass {}): ",
                k + 1,
                fs.join(", "),
                f4(v.predicted_probability)
            )),
            Inline::Strong(if v.passed { "passed" } else { "failed" }.into()),
            t("."),
        ]));
        out.push(Block::List(items));
    }
    out.push(Block::Para(vec![
        Inline::Strong(
            if c.verified {
                "Verified."
            } else {
                "Not verified."
            }
            .into(),
        ),
        t(format!(" {}.", c.reason)),
    ]));
    let mut tb = Table::new("factor");
    tb.col("calibrated")
        .col("range low")
        .col("range high")
        .col("solution set low")
        .col("solution set high")
        .col("importance");
    for (i, f) in c.factors.iter().enumerate() {
        let set = c.solution_set.ranges.get(f).copied().flatten();
        tb.rows.push(vec![
            f.clone(),
            c.point.get(f).map_or("—".into(), |v| f4(*v)),
            f4(c.ranges[i].low),
            f4(c.ranges[i].high),
            set.map_or("—".into(), |s| f4(s[0])),
            set.map_or("—".into(), |s| f4(s[1])),
            c.importance.get(f).map_or("—".into(), |v| f4(*v)),
        ]);
    }
    out.push(Block::Table(tb));
    out.push(para(format!(
        "With every run in, the surrogates give replicate runs at the calibrated point a probability of {} to pass (the slices below show it over two factors at a time; a verification's own probability above is the one predicted before its runs). The solution set (where the surrogates give a verification at least an even chance) covers {} % of the factor box; importance is each factor's first-order share of the surrogates' variance.{}",
        f4(c.probability),
        f4(100.0 * c.solution_set.fraction),
        if c.targets.len() < c.factors.len() {
            format!(
                " With {} target(s) and {} factors the measurements cannot identify a single point: any point of the set matches them.",
                c.targets.len(),
                c.factors.len()
            )
        } else {
            String::new()
        }
    )));
    figures(
        out,
        plots,
        if c.follow_up {
            "follow-up"
        } else {
            "calibrate"
        },
    );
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

fn pass_word(passed: bool) -> &'static str {
    if passed {
        "passed"
    } else {
        "failed"
    }
}
