//! `calib run FILE`: the whole campaign, cached in the store, reports in `--out`.

use super::check::DiskFiles;
use super::sim::write_atomic;
use crate::check::{self, BodyShape, Spec};
use crate::diagnostics::render;
use crate::report::{self, Provenance};
use crate::run::campaign::{self, Event, Options};
use crate::run::store::{DirStore, ENGINE_VERSION};
use sha2::{Digest, Sha256};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spec
    pub file: PathBuf,
    /// Fidelity preset (default: the study's)
    #[arg(long)]
    pub fidelity: Option<String>,
    /// Simulations run at once, one thread each (default: all cores)
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Where the reports go (default: out/<spec name>/)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The result store (default: .calib/ beside the spec)
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// No progress on stderr
    #[arg(long, short)]
    pub quiet: bool,
}

/// Read and check a spec; diagnostics to stderr. Exit code 1 (errors) or 2 (I/O) on failure.
pub fn load(path: &Path) -> Result<(Spec, String), ExitCode> {
    let source = std::fs::read_to_string(path).map_err(|e| {
        eprintln!("error: cannot read {}: {e}", path.display());
        ExitCode::from(2)
    })?;
    let (spec, diags) = check::check(&source, &DiskFiles::beside(path));
    if diags.has_errors() {
        let color = std::io::stderr().is_terminal();
        eprint!(
            "{}",
            render::to_terminal(
                &path.display().to_string(),
                &source,
                &diags.into_sorted(),
                color
            )
        );
    }
    spec.map(|s| (s, source)).ok_or(ExitCode::from(1))
}

/// The STL files of the spec's mesh bodies.
pub fn load_meshes(spec: &Spec, path: &Path) -> Result<crate::run::builtin::Meshes, ExitCode> {
    let mut meshes = crate::run::builtin::Meshes::new();
    for t in spec.tests.values() {
        for b in t.bodies.values() {
            if let BodyShape::Mesh { path: p, .. } = &b.shape {
                let bytes = std::fs::read(DiskFiles::beside(path).root.join(p)).map_err(|e| {
                    eprintln!("error: cannot read mesh {p}: {e}");
                    ExitCode::from(2)
                })?;
                meshes.insert(p.clone(), bytes);
            }
        }
    }
    Ok(meshes)
}

pub(crate) fn git_commit(dir: &Path) -> Option<String> {
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

pub fn run(args: &Args) -> ExitCode {
    let (spec, source) = match load(&args.file) {
        Ok(s) => s,
        Err(c) => return c,
    };
    let meshes = match load_meshes(&spec, &args.file) {
        Ok(m) => m,
        Err(c) => return c,
    };
    let fidelity = args
        .fidelity
        .clone()
        .unwrap_or_else(|| spec.study.fidelity.clone());
    if !spec.fidelities.contains_key(&fidelity) {
        eprintln!(
            "error: unknown fidelity `{fidelity}`; presets: {}",
            spec.fidelities
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
        return ExitCode::from(1);
    }
    let dir = DiskFiles::beside(&args.file).root;
    let stem = args
        .file
        .file_stem()
        .map_or("spec".to_string(), |s| s.to_string_lossy().to_string());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&stem));
    let store = DirStore {
        root: args.store.clone().unwrap_or_else(|| dir.join(".calib")),
    };
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let quiet = args.quiet;
    let progress = move |e: Event| {
        if quiet {
            return;
        }
        match e {
            Event::StageStarted {
                stage,
                runs,
                cached,
            } => eprintln!("{stage}: {runs} runs ({cached} from the store)"),
            Event::RunFinished {
                stage,
                done,
                total,
                wall_s,
                failed,
            } => {
                eprintln!(
                    "  {stage} {done}/{total}{} ({wall_s:.1} s)",
                    if failed { " failed" } else { "" }
                )
            }
            Event::StageFinished { .. } => {}
        }
    };
    let campaign = match campaign::run(
        &spec,
        &Options {
            fidelity: fidelity.clone(),
            jobs,
        },
        &store,
        &meshes,
        &progress,
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let provenance = Provenance {
        calib_version: env!("CARGO_PKG_VERSION").into(),
        engine_version: ENGINE_VERSION.into(),
        spec_file: args.file.display().to_string(),
        spec_hash: Sha256::digest(source.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
        study: spec.study.name.clone(),
        seed: spec.study.seed,
        fidelity,
        git_commit: git_commit(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            &dir
        }),
    };
    let json = match report::json(&campaign, &provenance) {
        Ok(j) => j,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let files = [
        ("report.json", json),
        ("report.md", report::markdown(&campaign, &provenance)),
        ("runs.csv", report::runs_csv(&campaign)),
    ];
    if let Err(e) = std::fs::create_dir_all(&out) {
        eprintln!("error: cannot create {}: {e}", out.display());
        return ExitCode::from(2);
    }
    for (name, text) in &files {
        if let Err(e) = write_atomic(&out.join(name), text.as_bytes()) {
            eprintln!("error: cannot write {}: {e}", out.join(name).display());
            return ExitCode::from(2);
        }
    }
    if !quiet {
        eprintln!(
            "reports in {}/ (report.json, report.md, runs.csv)",
            out.display()
        );
    }
    match &campaign.stopped {
        Some(why) => {
            eprintln!("error: the campaign stopped early: {why}");
            ExitCode::from(1)
        }
        None => ExitCode::SUCCESS,
    }
}
