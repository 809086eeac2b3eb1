//! `calib fit`: fit a response-surface model to a CSV of runs and print the
//! Design-Expert style analysis (ANOVA, fit statistics, coefficients, equation,
//! diagnostics) as text or JSON.

use crate::csv;
use crate::doe::{self, Range};
use crate::stats::{self, Curvature, Fit, FitOptions, Model};
use std::process::ExitCode;

/// Output formats.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Tables laid out like Design-Expert's ANOVA and fit summary
    Human,
    /// One JSON object: coefficients, anova, fit, runs, notes
    Json,
}

/// Curvature handling for two-level designs with centre points.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum CurvatureArg {
    /// Separate curvature when the model has no squares and the runs are ±1 plus centre points
    Auto,
    /// Always separate a centre-point curvature term
    On,
    /// Leave centre points in the residual
    Off,
}

/// Fit a response-surface model to a CSV of runs.
///
/// Factor levels are coded to −1…+1 with --low/--high, taken as already coded with
/// --coded, or otherwise coded from the smallest and largest value of each factor column.
/// Analysis follows Design-Expert: partial (type III) sums of squares, lack of fit against
/// pure error from replicated runs, and a separate curvature term for two-level designs
/// with centre points.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Exit codes: 0 ok, 1 bad input (the message names the column and line), 2 the file cannot be read."
)]
pub struct Args {
    /// CSV file with a header line; one row per run
    pub data: std::path::PathBuf,
    /// Column holding the response
    #[arg(long, short = 'r')]
    pub response: String,
    /// Factor columns, comma-separated; their names are used in term names (A*B, A^2)
    #[arg(long, short = 'f', value_delimiter = ',', required = true)]
    pub factors: Vec<String>,
    /// The factor columns are already in coded units (−1…+1)
    #[arg(long, conflicts_with_all = ["low", "high"])]
    pub coded: bool,
    /// Natural level of each factor at coded −1, comma-separated, in --factors order
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "high"
    )]
    pub low: Option<Vec<f64>>,
    /// Natural level of each factor at coded +1, comma-separated
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "low"
    )]
    pub high: Option<Vec<f64>>,
    /// Model: mean, linear, 2fi, quadratic, cubic, or a term list such as "A,B,A*B,A^2"
    #[arg(long, short = 'm', default_value = "linear")]
    pub model: String,
    /// Backward reduction: remove terms with p above this alpha-out, keeping the model hierarchical
    #[arg(long, value_name = "ALPHA")]
    pub reduce: Option<f64>,
    /// Curvature term for two-level designs with centre points
    #[arg(long, value_enum, default_value = "auto")]
    pub curvature: CurvatureArg,
    /// Confidence level of the coefficient intervals
    #[arg(long, default_value_t = 0.95)]
    pub confidence: f64,
    /// Optimise the fitted model toward this response value (Derringer–Suich target inside the
    /// coded cube; Nelder–Mead from every run plus 20 seeded random starts)
    #[arg(long, allow_hyphen_values = true)]
    pub target: Option<f64>,
    /// Acceptable response range for --target as LOW,HIGH (default: the observed range, widened to
    /// include the target)
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 2,
        allow_hyphen_values = true,
        requires = "target"
    )]
    pub target_range: Option<Vec<f64>>,
    /// Seed of the random optimiser starts
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output format
    #[arg(long, value_enum, default_value = "human")]
    pub format: Format,
}

/// A failure of the command: bad input (exit 1) or I/O (exit 2).
#[derive(Debug)]
pub enum Failure {
    /// Exit code 1.
    Input(String),
    /// Exit code 2.
    Io(String),
}

/// Runs the command.
pub fn run(args: &Args) -> ExitCode {
    let text = match std::fs::read_to_string(&args.data) {
        Ok(t) => t,
        Err(e) => {
            eprintln!(
                "error: cannot read {}: {}",
                args.data.display(),
                e.to_string().to_lowercase()
            );
            return ExitCode::from(2);
        }
    };
    match analyse(args, &text) {
        Ok(s) => {
            print!("{s}");
            ExitCode::SUCCESS
        }
        Err(Failure::Input(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
        Err(Failure::Io(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// The analysis of CSV `text` as the command prints it (no I/O).
pub fn analyse(args: &Args, text: &str) -> Result<String, Failure> {
    let bad = Failure::Input;
    let table = csv::parse(text).map_err(|e| bad(format!("{}: {e}", args.data.display())))?;
    if table.rows.is_empty() {
        return Err(bad(format!("{}: no data rows", args.data.display())));
    }
    for (i, f) in args.factors.iter().enumerate() {
        if args.factors[..i].contains(f) {
            return Err(bad(format!("--factors names '{f}' twice")));
        }
        if *f == args.response {
            return Err(bad(format!(
                "'{f}' is the response (--response): it cannot also be a factor"
            )));
        }
    }
    let y = csv::column(&table, &args.response).map_err(bad)?;
    let cols: Vec<Vec<f64>> = args
        .factors
        .iter()
        .map(|f| csv::column(&table, f))
        .collect::<Result<_, _>>()
        .map_err(bad)?;
    let k = cols.len();
    let ranges: Option<Vec<Range>> = if args.coded {
        None
    } else if let (Some(l), Some(h)) = (&args.low, &args.high) {
        if l.len() != k || h.len() != k {
            return Err(bad(format!(
                "--low and --high need {k} values each, one per factor"
            )));
        }
        Some(
            l.iter()
                .zip(h)
                .map(|(&low, &high)| Range { low, high })
                .collect(),
        )
    } else {
        let r: Vec<Range> = cols
            .iter()
            .map(|c| Range {
                low: c.iter().copied().fold(f64::INFINITY, f64::min),
                high: c.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            })
            .collect();
        Some(r)
    };
    if let Some(r) = &ranges {
        for (i, rg) in r.iter().enumerate() {
            if !(rg.low.is_finite() && rg.high.is_finite()) || rg.low == rg.high {
                return Err(bad(format!(
                    "factor column '{}' has no range (low = high = {})",
                    args.factors[i], rg.low
                )));
            }
        }
    }
    let x: Vec<Vec<f64>> = (0..y.len())
        .map(|i| {
            let nat: Vec<f64> = cols.iter().map(|c| c[i]).collect();
            match &ranges {
                Some(r) => doe::to_coded(&nat, r),
                None => nat,
            }
        })
        .collect();
    let model = Model::parse(&args.model, &args.factors).map_err(|e| bad(e.to_string()))?;
    // Fewer runs than coefficients: the fit would drop terms silently (aliased) and show
    // R² = 1; the data cannot support the model.
    let coefficients = model.terms.len() + 1;
    if y.len() < coefficients {
        return Err(bad(format!(
            "{} runs cannot fit the model's {} coefficients ({} terms + intercept): use a smaller model or more runs",
            y.len(),
            coefficients,
            model.terms.len()
        )));
    }
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        return Err(bad(format!(
            "--confidence must lie in (0, 1), not {}",
            args.confidence
        )));
    }
    let opts = FitOptions {
        ranges: ranges.clone(),
        curvature: match args.curvature {
            CurvatureArg::Auto => Curvature::Auto,
            CurvatureArg::On => Curvature::On,
            CurvatureArg::Off => Curvature::Off,
        },
        confidence: args.confidence,
        ..FitOptions::default()
    };
    let (fit, removed) = match args.reduce {
        Some(a) => {
            let r = stats::backward(&x, &y, &model, &opts, a).map_err(|e| bad(e.to_string()))?;
            (r.fit, Some(r.removed))
        }
        None => (
            stats::fit(&x, &y, &model, &opts).map_err(|e| bad(e.to_string()))?,
            None,
        ),
    };
    // Terms one degree up that the data ask for (curvature, an interaction): docs/diagnose.md
    let missing =
        crate::diagnose::surface::missing_terms(&x, &y, &fit.model, &opts).unwrap_or_default();
    let mut fit = fit;
    if crate::diagnose::surface::is_exact(&fit, &y) {
        fit.notes.push(
            "the model goes through every run (residual sum of squares 0): no F-test is possible, and no missing term can be tested".into(),
        );
    }
    let optimization = match args.target {
        Some(t) => Some(optimise(args, &fit, &x, &y, t, ranges.clone())?),
        None => None,
    };
    match args.format {
        Format::Json => {
            let j = serde_json::json!({
                "optimization": optimization,
                "response": args.response,
                "factors": args.factors,
                "ranges": ranges,
                "model": fit.model.term_names(),
                "removed": removed,
                "aliased": fit.aliased,
                "coefficients": fit.coefficients,
                "natural_equation": fit.natural_equation,
                "anova": fit.anova,
                "fit": fit.fit,
                "runs": fit.runs,
                "residual_df": fit.residual_df,
                "curvature": fit.curvature,
                "notes": fit.notes,
                "missing_terms": missing,
            });
            serde_json::to_string_pretty(&j)
                .map(|s| s + "\n")
                .map_err(|e| Failure::Io(e.to_string()))
        }
        Format::Human => {
            let mut s = human(args, &fit, removed.as_deref());
            s += &human_missing(&missing);
            if let Some(o) = &optimization {
                s += &human_optimization(args, o);
            }
            Ok(s)
        }
    }
}

fn optimise(
    args: &Args,
    fit: &Fit,
    x: &[Vec<f64>],
    y: &[f64],
    target: f64,
    ranges: Option<Vec<Range>>,
) -> Result<stats::Optimization, Failure> {
    let (lo, hi) = match &args.target_range {
        Some(r) => (r[0], r[1]),
        None => {
            let lo = y.iter().copied().fold(f64::INFINITY, f64::min).min(target);
            let hi = y
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                .max(target);
            (lo, hi)
        }
    };
    let goal = stats::ResponseGoal::new(
        &args.response,
        stats::Surface::of(fit),
        stats::Goal::Target(target),
        lo,
        hi,
    );
    let opts = stats::OptimizeOptions {
        starts: x.to_vec(),
        seed: args.seed,
        ranges,
        ..Default::default()
    };
    stats::optimize(&[goal], args.factors.len(), &opts).map_err(|e| Failure::Input(e.to_string()))
}

fn human_optimization(args: &Args, o: &stats::Optimization) -> String {
    let mut s = format!(
        "\nOptimisation toward the target ({} solutions)\n",
        o.solutions.len()
    );
    s += &format!(
        "{:>3} {} {:>12} {:>12}\n",
        "#",
        args.factors
            .iter()
            .map(|f| format!("{f:>10}"))
            .collect::<String>(),
        "Predicted",
        "Desirability"
    );
    for (i, sol) in o.solutions.iter().enumerate() {
        let vals = sol.natural.as_ref().unwrap_or(&sol.coded);
        s += &format!(
            "{:>3} {} {:>12} {:>12.4}\n",
            i + 1,
            vals.iter()
                .map(|v| format!("{:>10}", num(*v)))
                .collect::<String>(),
            num(sol.predicted[0]),
            sol.desirability
        );
    }
    for n in &o.notes {
        s += &format!("- {n}\n");
    }
    s
}

/// The terms whose partial F-test is significant (Holm-adjusted p < 0.05), best first;
/// without one, a line when some raw p-value was below 0.05.
fn human_missing(m: &[crate::diagnose::surface::TermProbe]) -> String {
    let sig: Vec<_> = m.iter().filter(|t| t.p_adjusted < 0.05).collect();
    if sig.is_empty() {
        let raw = m.iter().filter(|t| t.p_value < 0.05).count();
        return match m.first() {
            Some(best) if raw > 0 => format!(
                "\nMissing terms: none after adjusting for {} candidate(s) (Holm); {raw} had a raw p below 0.05, the best {} with adjusted p = {}\n",
                m.len(),
                best.term,
                pval(Some(best.p_adjusted))
            ),
            _ => String::new(),
        };
    }
    let mut s = String::from(
        "\nMissing terms (partial F-test of adding each to the model; p adjusted for every candidate, Holm)\n",
    );
    for t in sig.iter().take(3) {
        let name = if t.aliases.is_empty() {
            t.term.clone()
        } else {
            format!("{} = {}", t.term, t.aliases.join(" = "))
        };
        s += &format!(
            "  {:<10} F = {:>10}  p = {:<10}  residual SS {} -> {}  adj R² {} -> {}\n",
            name,
            t.f.map_or_else(|| "inf".to_string(), num),
            pval(Some(t.p_adjusted)),
            num(t.rss_before),
            num(t.rss_after),
            opt(t.adj_r2_before),
            opt(t.adj_r2_after)
        );
    }
    s
}

/// A number in about four significant digits, as Design-Expert prints.
fn num(v: f64) -> String {
    if v == 0.0 {
        return "0.0000".into();
    }
    let a = v.abs();
    if !(1e-4..1e6).contains(&a) {
        return format!("{v:.3e}");
    }
    let digits = a.log10().floor() as i32 + 1;
    let dec = (4 - digits).clamp(0, 4) as usize;
    format!("{v:.dec$}")
}

fn signed(v: f64) -> String {
    let t = num(v);
    if t.starts_with('-') {
        t
    } else {
        format!("+{t}")
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), num)
}

fn pval(p: Option<f64>) -> String {
    match p {
        None => "-".into(),
        Some(p) if p < 1e-4 => "< 0.0001".into(),
        Some(p) => format!("{p:.4}"),
    }
}

fn human(args: &Args, fit: &Fit, removed: Option<&[stats::RemovedTerm]>) -> String {
    let mut s = String::new();
    let w = fit
        .anova
        .iter()
        .map(|r| r.source.len())
        .max()
        .unwrap_or(6)
        .max(10);
    s += &format!(
        "Response: {}\nModel: {} ({} terms + intercept)\n",
        args.response,
        args.model,
        fit.model.terms.len()
    );
    if let Some(r) = removed {
        if r.is_empty() {
            s += "Backward reduction: no term removed\n";
        } else {
            let list: Vec<String> = r
                .iter()
                .map(|t| format!("{} (p = {})", t.term, pval(Some(t.p))))
                .collect();
            s += &format!("Backward reduction removed: {}\n", list.join(", "));
        }
    }
    s += "\nANOVA (partial sum of squares, type III)\n";
    s += &format!(
        "{:<w$} {:>14} {:>4} {:>12} {:>10} {:>10}\n",
        "Source", "Sum of Squares", "df", "Mean Square", "F-value", "p-value"
    );
    for r in &fit.anova {
        let verdict = match (r.source.as_str(), r.p) {
            ("Lack of Fit", Some(p)) => {
                if p < 0.05 {
                    "significant"
                } else {
                    "not significant"
                }
            }
            (_, Some(p)) if r.source == "Model" || r.source == "Curvature" => {
                if p < 0.05 {
                    "significant"
                } else {
                    "not significant"
                }
            }
            _ => "",
        };
        let name = if r.source == "Total" {
            "Cor Total"
        } else {
            r.source.as_str()
        };
        s += &format!(
            "{:<w$} {:>14} {:>4} {:>12} {:>10} {:>10}  {}\n",
            name,
            num(r.ss),
            r.df,
            opt(r.ms),
            opt(r.f),
            pval(r.p),
            verdict
        );
    }
    let f = &fit.fit;
    s += "\nFit Statistics\n";
    s += &format!(
        "{:<10} {:>10}   {:<16} {:>10}\n",
        "Std. Dev.",
        opt(f.std_dev),
        "R²",
        opt(f.r2)
    );
    s += &format!(
        "{:<10} {:>10}   {:<16} {:>10}\n",
        "Mean",
        num(f.mean),
        "Adjusted R²",
        opt(f.adj_r2)
    );
    s += &format!(
        "{:<10} {:>10}   {:<16} {:>10}\n",
        "C.V. %",
        opt(f.cv_percent),
        "Predicted R²",
        opt(f.pred_r2)
    );
    s += &format!(
        "{:<10} {:>10}   {:<16} {:>10}\n",
        "PRESS",
        opt(f.press),
        "Adeq Precision",
        opt(f.adeq_precision)
    );
    let pc = format!("{}%", (args.confidence * 100.0).round());
    s += "\nCoefficients in Terms of Coded Factors\n";
    let tw = fit
        .coefficients
        .iter()
        .map(|c| c.term.len())
        .max()
        .unwrap_or(9)
        .max(9);
    s += &format!(
        "{:<tw$} {:>12} {:>4} {:>10} {:>12} {:>12} {:>8}\n",
        "Factor",
        "Coefficient",
        "df",
        "Std. Error",
        format!("{pc} CI Low"),
        format!("{pc} CI High"),
        "VIF"
    );
    for c in &fit.coefficients {
        s += &format!(
            "{:<tw$} {:>12} {:>4} {:>10} {:>12} {:>12} {:>8}\n",
            c.term,
            num(c.coded),
            1,
            opt(c.se),
            opt(c.ci_low),
            opt(c.ci_high),
            opt(c.vif)
        );
    }
    s += &format!(
        "\nFinal Equation in Terms of Coded Factors\n{} =\n",
        args.response
    );
    for c in &fit.coefficients {
        s += &format!(
            "  {:>12} {}\n",
            signed(c.coded),
            if c.term == "Intercept" { "" } else { &c.term }
        );
    }
    if let Some(eq) = &fit.natural_equation {
        s += &format!(
            "\nFinal Equation in Terms of Actual Factors\n{} =\n",
            args.response
        );
        for t in eq {
            s += &format!(
                "  {:>+16.6e} {}\n",
                t.coefficient,
                if t.term == "Intercept" { "" } else { &t.term }
            );
        }
    }
    s += "\nDiagnostics\n";
    s += &format!(
        "{:>4} {:>10} {:>10} {:>10} {:>8} {:>10} {:>8} {:>9}\n",
        "Run", "Actual", "Predicted", "Residual", "Leverage", "Ext. t", "Cook's", "DFFITS"
    );
    for r in &fit.runs {
        s += &format!(
            "{:>4} {:>10} {:>10} {:>10} {:>8} {:>10} {:>8} {:>9}{}\n",
            r.run,
            num(r.actual),
            num(r.predicted),
            num(r.residual),
            format!("{:.3}", r.leverage),
            opt(r.student_ext),
            opt(r.cooks),
            opt(r.dffits),
            if r.outlier { "  outlier" } else { "" }
        );
    }
    if !fit.notes.is_empty() {
        s += "\nNotes\n";
        for n in &fit.notes {
            s += &format!("- {n}\n");
        }
    }
    s
}
