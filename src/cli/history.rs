//! `calib history FILE`: the misfit of a spec over its revisions (from the store's
//! history.jsonl), as a table and an SVG plot.

use super::compare::err_exit;
use super::files::{write_atomic, DiskFiles};
use super::Format;
use crate::diagnose::{history, plot};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spec (as given to compare / diagnose)
    pub file: PathBuf,
    /// The result store (default: .calib/ beside the spec)
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Where the SVG plot goes (default: out/<spec name>/history.svg)
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

pub fn run(args: &Args) -> ExitCode {
    let dir = DiskFiles::beside(&args.file).root;
    let root = args.store.clone().unwrap_or_else(|| dir.join(".calib"));
    let path = root.join("history.jsonl");
    let text = match std::fs::read(&path) {
        Ok(bytes) => {
            let (text, lossy) = history::text_of(&bytes);
            if lossy {
                eprintln!(
                    "warning: {} is not all valid UTF-8 (a line torn by a kill?): read with the broken characters replaced",
                    path.display()
                );
            }
            text
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return err_exit(format!("cannot read {}: {e}", path.display()), 2),
    };
    let (entries, bad) = history::parse(&text);
    if bad > 0 {
        eprintln!(
            "warning: {bad} malformed line(s) in {} skipped",
            path.display()
        );
    }
    let name = args.file.display().to_string();
    let mine = history::of_file(&entries, &name);
    let stem = args
        .file
        .file_stem()
        .map_or("spec".to_string(), |s| s.to_string_lossy().to_string());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&stem));
    let svg = plot::history(&mine, &format!("misfit of {name} over revisions"));
    if let Err(e) = std::fs::create_dir_all(&out)
        .and_then(|_| write_atomic(&out.join("history.svg"), svg.as_bytes()))
    {
        return err_exit(
            format!("cannot write {}: {e}", out.join("history.svg").display()),
            2,
        );
    }
    match args.format {
        Format::Json => match serde_json::to_string_pretty(&mine) {
            Ok(j) => println!("{j}"),
            Err(e) => return err_exit(e, 2),
        },
        Format::Human => {
            if mine.is_empty() {
                println!(
                    "no history for {name} in {} (run `calib compare {name}`)",
                    path.display()
                );
            } else {
                print!("{}", history::table(&mine));
                println!("plot: {}", out.join("history.svg").display());
            }
        }
    }
    ExitCode::SUCCESS
}
