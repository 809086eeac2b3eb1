//! `calib fmt FILE_OR_DIR... [--check]`: rewrite specs in the canonical layout
//! (see `syntax::format`). Folders are walked for `*.calib` files (hidden folders, such as
//! the `.calib` store, are skipped).

use crate::diagnostics::render;
use crate::syntax::format::{format, FormatError};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Spec files, or folders to search for `*.calib` files
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Change nothing; list the files that would change and exit 1 if there are any
    #[arg(long)]
    pub check: bool,
}

/// Every `*.calib` file under `path` (or `path` itself), sorted.
fn spec_files(path: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if !path.is_dir() {
        out.push(path.to_path_buf());
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(path)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    entries.sort();
    for p in entries {
        let hidden = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'));
        if p.is_dir() && !hidden {
            spec_files(&p, out)?;
        } else if p.is_file() && p.extension().is_some_and(|x| x == "calib") {
            out.push(p);
        }
    }
    Ok(())
}

pub fn run(args: &Args) -> ExitCode {
    let mut files = Vec::new();
    let mut failed_io = false;
    for p in &args.paths {
        if let Err(e) = spec_files(p, &mut files) {
            eprintln!("error: cannot read {}: {e}", p.display());
            failed_io = true;
        }
    }
    let color = std::io::stderr().is_terminal();
    let (mut changed, mut syntax_errors) = (Vec::new(), false);
    for path in &files {
        let name = path.display().to_string();
        let source = match std::fs::read_to_string(path) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("error: cannot read {name}: {e}");
                failed_io = true;
                continue;
            }
        };
        let formatted = match format(&source) {
            Ok(f) => f,
            Err(FormatError::Syntax(diags)) => {
                eprint!(
                    "{}",
                    render::to_terminal(&name, &source, &diags.into_sorted(), color)
                );
                eprintln!("{name}: not formatted (syntax errors)");
                syntax_errors = true;
                continue;
            }
            Err(e @ FormatError::Internal(_)) => {
                eprintln!("error: {name}: {e}");
                failed_io = true;
                continue;
            }
        };
        if formatted == source {
            continue;
        }
        if !args.check {
            if let Err(e) = super::files::write_atomic(path, formatted.as_bytes()) {
                eprintln!("error: cannot write {name}: {e}");
                failed_io = true;
                continue;
            }
        }
        changed.push(name);
    }
    for name in &changed {
        if args.check {
            println!("would reformat {name}");
        } else {
            println!("formatted {name}");
        }
    }
    if failed_io {
        ExitCode::from(2)
    } else if syntax_errors || (args.check && !changed.is_empty()) {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
