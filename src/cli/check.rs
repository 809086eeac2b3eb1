//! `calib check FILE...`: parse and check specs, print their diagnostics.

use crate::check;
use crate::diagnostics::render;
use clap::ValueEnum;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Clone, Copy, Debug, Default, ValueEnum)]
pub enum Format {
    /// Rendered diagnostics with source excerpts (colour on a terminal)
    #[default]
    Human,
    /// One line per diagnostic: file:line:column: severity[code]: message
    Short,
    /// A JSON array of {file, severity, code, message, line, column, end_line, end_column, labels, help}
    Json,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Spec files to check
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Output format
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
    /// Also print the checked spec (SI units, names resolved) as JSON, one object per file
    /// without errors
    #[arg(long)]
    pub print_spec: bool,
}

pub use super::files::DiskFiles;

pub fn run(args: &Args) -> ExitCode {
    let mut json = Vec::new();
    let mut out = String::new();
    let mut io_error = false;
    let mut has_errors = false;
    let color = std::io::stdout().is_terminal();
    for path in &args.files {
        let name = path.display().to_string();
        let source = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: cannot read {name}: {e}");
                io_error = true;
                continue;
            }
        };
        let (spec, diags) = check::check(&source, &DiskFiles::beside(path));
        if let (true, Some(spec)) = (args.print_spec, &spec) {
            match serde_json::to_string_pretty(spec) {
                Ok(s) => println!("{s}"),
                Err(e) => {
                    eprintln!("error: {e}");
                    io_error = true;
                }
            }
        }
        has_errors |= diags.has_errors();
        let (errors, warnings) = (diags.error_count(), diags.len() - diags.error_count());
        let diags = diags.into_sorted();
        match args.format {
            Format::Json => json.extend(render::to_json(&name, &source, &diags)),
            Format::Short => out.push_str(&render::to_short(&name, &source, &diags)),
            Format::Human => {
                out.push_str(&render::to_terminal(&name, &source, &diags, color));
                let verdict = if errors > 0 { "failed" } else { "ok" };
                out.push_str(&format!(
                    "{name}: {verdict} ({errors} errors, {warnings} warnings)\n"
                ));
            }
        }
    }
    if let Format::Json = args.format {
        match serde_json::to_string_pretty(&json) {
            Ok(s) => out = s + "\n",
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let mut stdout = std::io::stdout().lock();
    if stdout.write_all(out.as_bytes()).is_err() {
        return ExitCode::from(2);
    }
    if io_error {
        ExitCode::from(2)
    } else if has_errors {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
