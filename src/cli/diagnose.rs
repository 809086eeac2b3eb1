//! `calib diagnose FILE`: where the model fails, whether re-fitting its parameters is
//! enough, which catalogue effect removes the misfit, whether the data can tell the
//! explanations apart (and what to measure if not); `--apply N` writes candidate N's
//! lines into the spec.

use super::compare::{diagnosis_json, err_exit, record, setup, sim, table, write_plot, Common};
use super::Format;
use crate::diagnose::{self, recalibrate::Method};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// The refits' search: the calibrator (gp) or scan + Levenberg–Marquardt (lm)
    #[arg(long, value_enum, default_value_t)]
    pub search: Method,
    /// Levenberg–Marquardt iterations of each refit with --search lm, at most
    #[arg(long, default_value_t = 6)]
    pub iterations: usize,
    /// Write candidate N's lines (1 = the best) into the spec, formatted; the old spec is
    /// kept as FILE.bak and the diff printed
    #[arg(long, value_name = "N")]
    pub apply: Option<usize>,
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
    let started = std::time::Instant::now();
    let d = match diagnose::diagnose(&s.spec, &s.point, &sim, args.search, args.iterations) {
        Ok(d) => d,
        Err(e) => return err_exit(e, 1),
    };
    let wall = started.elapsed().as_secs_f64();
    for (cmp, kind) in [(&d.comparison, "compare"), (&d.recalibrated, "calibrate")] {
        if let Err(e) = record(&s, cmp, kind, &c.file) {
            return err_exit(e, 2);
        }
    }
    let plot = match write_plot(&s, &d.comparison, "compare.svg") {
        Ok(p) => p,
        Err(e) => return err_exit(e, 2),
    };
    let applied = match args.apply {
        Some(n) => match apply(&s.source, &c.file, &d, n) {
            Ok(a) => Some(a),
            Err(e) => return err_exit(e, 1),
        },
        None => None,
    };
    match c.format {
        Format::Json => {
            let mut v = match diagnosis_json(&s.spec, &d) {
                Ok(v) => v,
                Err(e) => return err_exit(e, 2),
            };
            v["wall_seconds"] = serde_json::json!((wall * 10.0).round() / 10.0);
            if let Some(a) = &applied {
                v["applied"] = serde_json::json!({
                    "candidate": a.candidate,
                    "backup": a.backup.display().to_string(),
                    "diff": a.diff,
                    "next": a.next,
                });
            }
            match serde_json::to_string_pretty(&v) {
                Ok(j) => println!("{j}"),
                Err(e) => return err_exit(e, 2),
            }
        }
        Format::Human => {
            print!("{}", human(&s.spec, &d, &plot.display().to_string(), wall));
            if let Some(a) = &applied {
                println!(
                    "\napplied candidate {} to {} (the old spec is {}):\n{}\nnext: {}",
                    a.candidate,
                    c.file.display(),
                    a.backup.display(),
                    a.diff,
                    a.next
                );
            }
        }
    }
    ExitCode::SUCCESS
}

fn human(spec: &crate::check::Spec, d: &diagnose::Diagnosis, plot: &str, wall: f64) -> String {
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
    let pts: Vec<String> = d
        .model_form
        .point
        .iter()
        .filter(|(k, _)| d.model_form.refitted.contains(k))
        .map(|(k, v)| format!("{k} = {}", diagnose::in_unit(spec, k, *v)))
        .collect();
    if !pts.is_empty() {
        s.push_str(&format!("re-calibrated: {}\n", pts.join(", ")));
    }
    for f in &d.flat {
        s.push_str(&format!("  {}\n", f.sentence));
    }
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
            "{}. {} ({}): χ² {:.2} → {:.2}{}\n   {}\n   add to the spec (a line with the same item head replaces the old one; `calib diagnose {} --apply {}` does it):\n",
            i + 1,
            c.effect,
            c.parameter,
            c.misfit_before,
            c.misfit_after,
            if c.removes_misfit {
                "  removes the misfit"
            } else if !c.converged {
                "  (refit not converged)"
            } else {
                ""
            },
            c.explanation,
            "FILE",
            i + 1
        ));
        for l in &c.spec_lines {
            s.push_str(&format!("     {l}\n"));
        }
    }
    for k in &d.skipped {
        s.push_str(&format!("   not probed: {} ({})\n", k.effect, k.reason));
    }
    s.push_str(&format!("\nverdict: {}\n", d.verdict));
    if let Some(r) = &d.recommendation {
        s.push_str(&format!("to tell them apart: {}\n", r.sentence));
    }
    s.push_str(&format!(
        "\n{} parameter points, {} simulations asked for ({} computed, the rest from the store: {}), {:.0} s; plot: {plot}\n",
        d.evaluations,
        d.runs,
        d.simulations,
        d.simulations_by_stage
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", "),
        wall
    ));
    s
}

/// What `--apply` did.
pub struct Applied {
    pub candidate: usize,
    pub backup: std::path::PathBuf,
    pub diff: String,
    /// The command that re-calibrates from the candidate's point (values in each range's unit).
    pub next: String,
}

/// The head of a spec line that identifies its item (`contact`, `parameter NAME`,
/// `particle NAME`, `interaction A ~ B`, `feed PARTICLE`).
fn head(l: &str) -> String {
    let w: Vec<&str> = l.split_whitespace().collect();
    match w.first().copied() {
        Some("contact") => "contact".into(),
        Some("interaction") if w.len() >= 4 => w[..4].join(" "),
        Some("feed") if w.len() >= 2 => {
            format!("feed {}", w[1].split('(').next().unwrap_or(""))
        }
        Some(k) if w.len() >= 2 => format!("{k} {}", w[1]),
        _ => l.trim().to_string(),
    }
}

/// `lines` put into `text`: a line replaces the (first uncommented) line of the same head,
/// feeds of one particle replace its feed line together, the rest go after the last
/// `parameter` line (or at the end).
pub fn merge_lines(text: &str, lines: &[String]) -> String {
    let mut out: Vec<String> = text.lines().map(str::to_string).collect();
    let mut done: Vec<String> = Vec::new();
    for l in lines {
        let h = head(l);
        if done.contains(&h) {
            continue;
        }
        let group: Vec<String> = lines
            .iter()
            .filter(|o| h.starts_with("feed ") && head(o) == h)
            .map(|o| o.split("   #").next().unwrap_or(o).trim_end().to_string())
            .collect();
        let new: Vec<String> = if group.is_empty() {
            vec![l.clone()]
        } else {
            group
        };
        match out
            .iter()
            .position(|o| !o.trim_start().starts_with('#') && head(o) == h)
        {
            Some(i) => {
                let indent: String = out[i].chars().take_while(|c| c.is_whitespace()).collect();
                out.splice(i..=i, new.iter().map(|n| format!("{indent}{n}")));
            }
            None => {
                let after = out
                    .iter()
                    .rposition(|o| o.starts_with("parameter"))
                    .map_or(out.len(), |i| i + 1);
                out.splice(after..after, new);
            }
        }
        done.push(h);
    }
    out.join("\n") + "\n"
}

/// A line diff (longest common subsequence): `- old`, `+ new`, unchanged lines left out.
pub fn diff(a: &str, b: &str) -> String {
    let x: Vec<&str> = a.lines().collect();
    let y: Vec<&str> = b.lines().collect();
    let (n, m) = (x.len(), y.len());
    let mut l = vec![vec![0u32; m + 1]; n + 1];
    for i in (0..n).rev() {
        for j in (0..m).rev() {
            l[i][j] = if x[i] == y[j] {
                l[i + 1][j + 1] + 1
            } else {
                l[i + 1][j].max(l[i][j + 1])
            };
        }
    }
    let (mut i, mut j, mut out) = (0, 0, String::new());
    while i < n || j < m {
        if i < n && j < m && x[i] == y[j] {
            i += 1;
            j += 1;
        } else if j < m && (i == n || l[i][j + 1] >= l[i + 1][j]) {
            out.push_str(&format!("+ {}\n", y[j]));
            j += 1;
        } else {
            out.push_str(&format!("- {}\n", x[i]));
            i += 1;
        }
    }
    out
}

/// Write candidate `n` (1-based) into the spec: its lines merged, the result formatted
/// and checked, the old file kept as FILE.bak, both written atomically.
fn apply(
    source: &str,
    file: &std::path::Path,
    d: &diagnose::Diagnosis,
    n: usize,
) -> Result<Applied, String> {
    let c = n
        .checked_sub(1)
        .and_then(|i| d.candidates.get(i))
        .ok_or_else(|| {
            format!(
                "--apply {n}: there are {} candidates (1 is the best)",
                d.candidates.len()
            )
        })?;
    let merged = merge_lines(source, &c.spec_lines);
    let formatted = crate::syntax::format::format(&merged).map_err(|_| {
        "--apply: the spec with the candidate's lines does not parse; nothing written".to_string()
    })?;
    let (spec, diags) = crate::check::check(&formatted, &super::check::DiskFiles::beside(file));
    let Some(spec) = spec.filter(|_| !diags.has_errors()) else {
        return Err("--apply: the spec with the candidate's lines does not check; nothing written (run `calib check` on the printed lines)".into());
    };
    let mut backup = file.as_os_str().to_owned();
    backup.push(".bak");
    let backup = std::path::PathBuf::from(backup);
    super::sim::write_atomic(&backup, source.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", backup.display()))?;
    super::sim::write_atomic(file, formatted.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", file.display()))?;
    let sets: Vec<String> = c
        .point
        .iter()
        .filter(|(k, _)| spec.parameters.get(*k).is_some_and(|p| p.fixed.is_none()))
        .map(|(k, v)| {
            let (unit, f) = crate::plan::parameter_unit(&spec, k);
            format!("--set {k}={}{unit}", (v / f * 1e6).round() / 1e6)
        })
        .collect();
    Ok(Applied {
        candidate: n,
        backup,
        diff: diff(source, &formatted),
        next: format!("calib compare {} --fit {}", file.display(), sets.join(" ")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_replaces_items_and_splits_feeds() {
        let text = "contact hertz_mindlin\nparameter mu \"m\" in 0.2 .. 0.9\ntest t {\n  factory f {\n    feed g(mass 1 g, rate 1 g/s)\n  }\n}\n";
        let lines = vec![
            "contact hertz_mindlin + jkr".to_string(),
            "parameter gamma \"g\" in 0 .. 500 mJ/m2".to_string(),
            "feed g(mass 0.5 g, rate 0.5 g/s, scale 0.8)   # in test t, factory f".to_string(),
            "feed g(mass 0.5 g, rate 0.5 g/s, scale 1.2)   # in test t, factory f".to_string(),
        ];
        let m = merge_lines(text, &lines);
        assert_eq!(
            m,
            "contact hertz_mindlin + jkr\nparameter mu \"m\" in 0.2 .. 0.9\nparameter gamma \"g\" in 0 .. 500 mJ/m2\ntest t {\n  factory f {\n    feed g(mass 0.5 g, rate 0.5 g/s, scale 0.8)\n    feed g(mass 0.5 g, rate 0.5 g/s, scale 1.2)\n  }\n}\n"
        );
        assert_eq!(diff("a\nb\nc\n", "a\nx\nc\n"), "+ x\n- b\n");
    }
}
