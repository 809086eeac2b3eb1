//! `calib run FILE`: the whole campaign, cached in the store, reports in `--out`.

/// Kept for cli/compare.rs, which still imports them from here.
pub use super::files::{load, load_meshes};
use super::files::{write_atomic, DiskFiles};
use super::progress::Progress;
use crate::report::{self, Provenance};
use crate::run::campaign::{self, Options};
use crate::run::execute::{Executor, LocalPool};
use crate::run::slurm::Slurm;
use crate::run::store::{DirStore, NoLock, StoreLock, ENGINE_VERSION};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub campaign: super::CampaignArgs,
    /// Where the reports go (default: out/<spec name>/)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress on stderr
    #[arg(long, short)]
    pub quiet: bool,
    /// Where the simulations run: this machine, or a SLURM cluster (one job array per
    /// stage; the store must be on a filesystem the nodes share)
    #[arg(long, value_enum, default_value_t = ExecutorKind::Local)]
    pub executor: ExecutorKind,
    /// SLURM partition (default: the cluster's)
    #[arg(long)]
    pub partition: Option<String>,
    /// SLURM time limit per run, e.g. 30:00 or 1-00:00:00 (default: the partition's)
    #[arg(long)]
    pub time: Option<String>,
    /// SLURM CPUs per run; each simulation runs on that many threads
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// SLURM: at most this many runs of a stage at once (default: no limit)
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Save each built-in run in progress into the store every this many minutes of wall
    /// time, so that a campaign stopped mid-run continues it on the next call with the
    /// same results (0: never; SLURM tasks save every 10 minutes)
    #[arg(long, value_name = "MINUTES", default_value_t = 10.0)]
    pub checkpoint_every: f64,
    #[command(flatten)]
    pub engine: super::BackendArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExecutorKind {
    /// Threads on this machine (`--jobs`)
    Local,
    /// A SLURM job array per stage
    Slurm,
}

/// The store's lock for a command that computes runs (`run`, `compare`, `diagnose`): one
/// at a time on a store. A read-only store takes no lock and still serves what it holds
/// (a note says so); a store in use is an error (exit 2).
pub fn hold_store(root: &Path) -> Result<Option<StoreLock>, ExitCode> {
    match crate::run::store::lock_store(root) {
        Ok(l) => Ok(Some(l)),
        Err(NoLock::Held(holder)) => {
            eprintln!(
                "error: another campaign is running on the store {} ({holder}): wait for it to end, or give this one another --store",
                root.display()
            );
            Err(ExitCode::from(2))
        }
        Err(NoLock::ReadOnly(why)) => {
            eprintln!(
                "note: the store cannot be written ({why}): runs it holds are read from it, a run it lacks cannot be kept"
            );
            Ok(None)
        }
    }
}

/// The SLURM executor of the command line: absolute paths, as the nodes will see them.
fn slurm(args: &Args, store: &Path) -> Result<Slurm, String> {
    let abs = |p: &Path| {
        std::path::absolute(p).map_err(|e| format!("cannot resolve {}: {e}", p.display()))
    };
    if args.cpus_per_task == 0 || args.max_parallel == Some(0) {
        return Err("--cpus-per-task and --max-parallel must be at least 1".into());
    }
    Ok(Slurm {
        spec_file: abs(&args.campaign.file)?,
        store_root: abs(store)?,
        calib: std::env::current_exe()
            .map_err(|e| format!("cannot find the calib binary for the tasks: {e}"))?,
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus_per_task: args.cpus_per_task,
        max_parallel: args.max_parallel,
        max_poll: std::time::Duration::from_secs(30),
        worker_args: args.engine.to_args(),
    })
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

/// Runs this campaign put into the store (for the message on an interrupt).
static KEPT: AtomicUsize = AtomicUsize::new(0);

/// On Ctrl-C (or SIGTERM): say what is kept, and exit 130. Every finished run is already
/// in the store (written whole), so a rerun goes on from there.
fn interrupt_notice() {
    let set = ctrlc::set_handler(|| {
        // held until the exit: no run is stored after the count is read
        let _keeping = crate::run::execute::hold_keeping();
        eprintln!(
            "\ninterrupted: {} runs kept in the store; run again to go on from there (a run in \
             flight from its last checkpoint, if it had one)",
            KEPT.load(Ordering::SeqCst)
        );
        std::process::exit(130);
    });
    if let Err(e) = set {
        eprintln!("warning: cannot catch Ctrl-C ({e})");
    }
}

/// Can files be written in `dir` (created when missing, with `plots/`)?
fn writable(dir: &Path) -> Result<(), String> {
    for d in [dir.to_path_buf(), dir.join("plots")] {
        std::fs::create_dir_all(&d).map_err(|e| format!("cannot create {}: {e}", d.display()))?;
    }
    let probe = dir.join(format!(".calib-write-test.{}", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|_| std::fs::remove_file(&probe))
        .map_err(|e| format!("cannot write in {}: {e}", dir.display()))
}

pub fn run(args: &Args) -> ExitCode {
    let (mut spec, source) = match load(&args.campaign.file, &args.engine.check_options()) {
        Ok(s) => s,
        Err(c) => return c,
    };
    let meshes = match load_meshes(&mut spec, &args.campaign.file) {
        Ok(m) => m,
        Err(c) => return c,
    };
    let fidelity = match args.campaign.fidelity_of(&spec) {
        Ok(f) => f,
        Err(c) => return c,
    };
    let dir = DiskFiles::beside(&args.campaign.file).root;
    let stem = args
        .campaign
        .file
        .file_stem()
        .map_or("spec".to_string(), |s| s.to_string_lossy().to_string());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&stem));
    let store = DirStore {
        root: args
            .campaign
            .store
            .clone()
            .unwrap_or_else(|| dir.join(".calib")),
    };
    let _lock = match hold_store(&store.root) {
        Ok(l) => l,
        Err(code) => return code,
    };
    // The reports' folder must take files before any simulation is run.
    if let Err(e) = writable(&out) {
        eprintln!("error: {e} (checked before running anything)");
        return ExitCode::from(2);
    }
    interrupt_notice();
    let jobs = args
        .campaign
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let quiet = args.quiet;
    let bars = Progress::new(quiet);
    let progress = |e: crate::run::execute::Event| {
        match &e {
            crate::run::execute::Event::RunFinished { .. } => {
                KEPT.fetch_add(1, Ordering::SeqCst);
            }
            // A warning (a stored record not trusted) is shown even with --quiet.
            crate::run::execute::Event::Note { stage, message }
                if quiet && message.starts_with("warning:") =>
            {
                eprintln!("{stage}: {message}")
            }
            _ => {}
        }
        bars.event(e)
    };
    let opts = Options {
        fidelity: fidelity.clone(),
        jobs,
    };
    let slurm_only = args.partition.is_some()
        || args.time.is_some()
        || args.max_parallel.is_some()
        || args.cpus_per_task != 1;
    if !(args.checkpoint_every.is_finite() && (0.0..=1e6).contains(&args.checkpoint_every)) {
        eprintln!(
            "error: --checkpoint-every takes minutes, 0 or more (0: never), not {}",
            args.checkpoint_every
        );
        return ExitCode::from(2);
    }
    if args.executor == ExecutorKind::Local && slurm_only {
        eprintln!(
            "error: --partition, --time, --cpus-per-task and --max-parallel need --executor slurm"
        );
        return ExitCode::from(2);
    }
    let executor: Box<dyn Executor> = match args.executor {
        ExecutorKind::Local => Box::new(LocalPool {
            workers: jobs,
            checkpoint_every: (args.checkpoint_every > 0.0)
                .then(|| std::time::Duration::from_secs_f64(60.0 * args.checkpoint_every)),
        }),
        ExecutorKind::Slurm => match slurm(args, &store.root) {
            Ok(s) => Box::new(s),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        },
    };
    let campaign =
        match campaign::run_on(&spec, &opts, &store, &meshes, executor.as_ref(), &progress) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        };
    let provenance = Provenance {
        calib_version: env!("CARGO_PKG_VERSION").into(),
        engine_version: ENGINE_VERSION.into(),
        spec_file: args.campaign.file.display().to_string(),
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
    let info = report::factor_info(&spec);
    let (mut plots, mut skipped) = report::plots(&campaign, &info);
    let (piles, not_drawn) =
        super::report_piles::piles(&spec, &campaign, &store, &meshes, jobs, &|m| {
            bars.println(m)
        });
    plots.extend(piles);
    skipped.extend(not_drawn);
    for why in &skipped {
        eprintln!("warning: plot not drawn: {why}");
    }
    let mut files = vec![
        ("report.json".to_string(), json),
        (
            "report.md".to_string(),
            report::markdown(&campaign, &provenance, &plots),
        ),
        (
            "report.html".to_string(),
            report::html(&campaign, &provenance, &plots),
        ),
        ("runs.csv".to_string(), report::runs_csv(&campaign, &info)),
    ];
    files.extend(plots.iter().map(|p| (p.file.clone(), p.svg.clone())));
    for dir in [out.clone(), out.join("plots")] {
        if let Err(e) = std::fs::create_dir_all(&dir) {
            eprintln!("error: cannot create {}: {e}", dir.display());
            return ExitCode::from(2);
        }
    }
    for (name, text) in &files {
        if let Err(e) = write_atomic(&out.join(name), text.as_bytes()) {
            eprintln!("error: cannot write {}: {e}", out.join(name).display());
            return ExitCode::from(2);
        }
    }
    // Plots of an earlier run that this one did not make (another interaction, a stage
    // that no longer runs) would be mistaken for current ones.
    if let Ok(entries) = std::fs::read_dir(out.join("plots")) {
        for e in entries.flatten() {
            let name = format!("plots/{}", e.file_name().to_string_lossy());
            if name.ends_with(".svg") && !files.iter().any(|(f, _)| *f == name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    bars.println(&format!(
        "reports in {}/: report.html, report.md, report.json, runs.csv, and {} plot(s) in plots/",
        out.display(),
        plots.len()
    ));
    for st in &campaign.stages {
        if let campaign::StageResult::Surface { warnings, .. } = st {
            for w in warnings {
                eprintln!("warning: surface model: {w}");
            }
        }
    }
    let unsettled = campaign.runs.iter().filter(|r| r.unsettled).count();
    if unsettled > 0 {
        eprintln!(
            "warning: {unsettled} of {} run(s) reached their maximum time unsettled (column `unsettled` of runs.csv)",
            campaign.runs.len()
        );
    }
    // The verdict, as a banner: the last thing a user sees, and the exit code says it.
    let v = &campaign.verdict;
    let rule = "=".repeat(72);
    let head = match v.status.as_str() {
        "verified" => "VERIFIED",
        "failed" => "VERIFICATION FAILED",
        "unverified" => "NOT VERIFIED",
        "stopped" => "STOPPED EARLY",
        _ => "NO VERIFICATION",
    };
    eprintln!("{rule}\n{head}: {}\n{rule}", v.message);
    if v.ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
