//! `calib diagnose FILE`: where the model fails, whether re-fitting its parameters is
//! enough, and which catalogue effect removes most of the misfit.

use super::compare::{err_exit, record, setup, sim, table, write_plot, Common};
use super::Format;
use crate::diagnose;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Levenberg–Marquardt iterations of each refit (the re-calibration and every candidate), at most
    #[arg(long, default_value_t = 6)]
    pub iterations: usize,
}

pub fn run(args: &Args) -> ExitCode {
    let c = &args.common;
    let s = match setup(c) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let bars = super::progress::Progress::new(c.quiet);
    let prog = |e| bars.event(e);
    let sim = sim(&s, c, &prog);
    let d = match diagnose::diagnose(&s.spec, &s.point, &sim, args.iterations) {
        Ok(d) => d,
        Err(e) => return err_exit(e, 1),
    };
    for (cmp, kind) in [(&d.comparison, "compare"), (&d.recalibrated, "calibrate")] {
        if let Err(e) = record(&s, cmp, kind, &c.file) {
            return err_exit(e, 2);
        }
    }
    let plot = match write_plot(&s, &d.comparison, "compare.svg") {
        Ok(p) => p,
        Err(e) => return err_exit(e, 2),
    };
    match c.format {
        Format::Json => match serde_json::to_string_pretty(&d) {
            Ok(j) => println!("{j}"),
            Err(e) => return err_exit(e, 2),
        },
        Format::Human => print!("{}", human(&s.spec, &d, &plot.display().to_string())),
    }
    ExitCode::SUCCESS
}

fn human(spec: &crate::check::Spec, d: &diagnose::Diagnosis, plot: &str) -> String {
    let mut s = String::from("1. Where it fails\n\n");
    s.push_str(&table(spec, &d.comparison));
    if d.trends.is_empty() {
        s.push_str("no condition with three or more values: no trend to test\n");
    }
    for t in &d.trends {
        s.push_str(&format!(
            "trend of z in {}.{} vs {}: slope {:.4} ± {:.4} per SI unit (t = {:.2}, p = {:.3e}){}\n",
            t.test,
            t.response,
            t.condition,
            t.slope,
            t.slope_se,
            t.t,
            t.p_value,
            if t.significant { "  significant" } else { "" }
        ));
    }
    for r in &d.readings {
        s.push_str(&format!("  → {r}\n"));
    }
    s.push_str("\n2. Is it the parameters or the model?\n\n");
    s.push_str(&format!("{}\n", d.model_form.evidence));
    s.push_str(&format!(
        "model form error: {}\n",
        if d.model_form.model_form_error {
            "yes"
        } else {
            "no"
        }
    ));
    s.push_str("\n3. Which effect is missing? (best first)\n\n");
    for (i, c) in d.candidates.iter().enumerate() {
        s.push_str(&format!(
            "{}. {} ({}): χ² {:.2} → {:.2}\n   {}\n   add to the spec (a line with the same item head replaces the old one):\n",
            i + 1,
            c.effect,
            c.parameter,
            c.misfit_before,
            c.misfit_after,
            c.explanation
        ));
        for l in &c.spec_lines {
            s.push_str(&format!("     {l}\n"));
        }
    }
    for k in &d.skipped {
        s.push_str(&format!("   not probed: {} ({})\n", k.effect, k.reason));
    }
    s.push_str(&format!(
        "\n{} parameter points simulated; plot: {plot}\n",
        d.evaluations
    ));
    s
}
