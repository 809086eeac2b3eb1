//! Command-line interface: parses arguments, reads files, calls the core, prints.
//! Exit codes: 0 clean, 1 input has errors, 2 internal or I/O failure.

pub mod bench;
pub mod bench_calibrate;
pub mod check;
pub mod compare;
pub mod design;
pub mod diagnose;
pub mod files;
pub mod fit;
pub mod fmt;
pub mod history;
pub mod lsp;
pub mod plan;
pub mod progress;
pub mod report_piles;
pub mod run;
pub mod sim;
pub mod worker;

use clap::{Parser, Subcommand};

/// Output of the commands that print a result: for people, or one JSON object.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Aligned text for people
    #[default]
    Human,
    /// One JSON object
    Json,
}
use std::process::ExitCode;

/// Another engine for the tests the spec runs on the built-in engine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendArg {
    /// LIGGGHTS-PUBLIC (`liggghts` on the PATH; see docs/liggghts.md)
    Liggghts,
}

/// The spec and where its campaign's runs are kept, shared by `calib run` and
/// `calib plan`.
#[derive(clap::Args, Debug, Clone)]
pub struct CampaignArgs {
    /// The spec (a .calib file)
    pub file: std::path::PathBuf,
    /// Fidelity preset (default: the study's)
    #[arg(long)]
    pub fidelity: Option<String>,
    /// Simulations run at once, one thread each (default: all cores)
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The result store (default: .calib/ beside the spec)
    #[arg(long)]
    pub store: Option<std::path::PathBuf>,
}

impl CampaignArgs {
    /// The fidelity preset asked for (default: the study's); an unknown one is reported
    /// with the spec's presets (exit code 1).
    pub fn fidelity_of(&self, spec: &crate::check::Spec) -> Result<String, ExitCode> {
        let fidelity = self
            .fidelity
            .clone()
            .unwrap_or_else(|| spec.study.fidelity.clone());
        if spec.fidelities.contains_key(&fidelity) {
            return Ok(fidelity);
        }
        eprintln!(
            "error: unknown fidelity `{fidelity}`; presets: {}",
            spec.fidelities
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
        Err(ExitCode::from(1))
    }
}

/// `--backend liggghts [--processes N]`, shared by `calib sim` and `calib run`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct BackendArgs {
    /// Run the spec's built-in-engine tests on this engine instead (tests with another
    /// backend keep theirs); checked for what that engine cannot express
    #[arg(long, value_enum)]
    pub backend: Option<BackendArg>,
    /// MPI processes for `--backend liggghts` (`mpirun -np N`)
    #[arg(long, requires = "backend", value_parser = clap::value_parser!(u32).range(1..))]
    pub processes: Option<u32>,
}

impl BackendArgs {
    /// The same choice as command-line arguments (for the tasks of a cluster job).
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(BackendArg::Liggghts) = self.backend {
            out.extend(["--backend".to_string(), "liggghts".to_string()]);
        }
        if let Some(n) = self.processes {
            out.extend(["--processes".to_string(), n.to_string()]);
        }
        out
    }

    /// The checker's options for these arguments.
    pub fn check_options(&self) -> crate::check::Options {
        crate::check::Options {
            backend_override: self.backend.map(|b| match b {
                BackendArg::Liggghts => crate::check::Backend::Liggghts(crate::check::Liggghts {
                    processes: self.processes.unwrap_or(1),
                    executable: None,
                    cohesion: None,
                }),
            }),
        }
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "calib",
    version,
    about = "Declarative, reproducible DEM parameter calibration"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Parse and check specs; print their diagnostics
    Check(check::Args),
    /// Show the campaign's stages, runs and estimated cost without running it
    Plan(plan::Args),
    /// Run the spec's whole campaign; reports in out/<spec>/
    Run(run::Args),
    /// Run one simulation of a spec's test and print its responses
    Sim(sim::Args),
    /// Benchmark the built-in DEM engine on the standard pour case
    Bench(bench::Args),
    /// Benchmark the calibrators: simulations to a verified point on synthetic simulators
    BenchCalibrate(bench_calibrate::Args),
    /// One run of a synthetic simulator (for `bench-calibrate`'s external backend)
    #[command(hide = true)]
    Synth(bench_calibrate::SynthArgs),
    /// Generate an experimental design (Plackett–Burman, Box–Behnken, CCD, factorial, Latin hypercube)
    Design(design::Args),
    /// Rewrite specs in the canonical layout (`--check`: only list the files that would change)
    Fmt(fmt::Args),
    /// Serve the language server protocol on stdin/stdout, for editors
    Lsp(lsp::Args),
    /// Fit a response-surface model to a CSV of runs: ANOVA, fit statistics, coefficients, diagnostics
    Fit(fit::Args),
    /// One run of a job list into a store: the task of a cluster job array
    #[command(hide = true)]
    Worker(worker::Args),
    /// The calibrated model against every measurement: residuals, z, χ²/ν, plot
    Compare(compare::Args),
    /// Where the model fails, whether it is the parameters or the model, which effect is missing
    Diagnose(diagnose::Args),
    /// The misfit of a spec over its revisions
    History(history::Args),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match &cli.command {
        Command::Check(a) => check::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Run(a) => run::run(a),
        Command::Sim(a) => sim::run(a),
        Command::Bench(a) => bench::run(a),
        Command::BenchCalibrate(a) => bench_calibrate::run(a),
        Command::Synth(a) => bench_calibrate::synth(a),
        Command::Design(a) => design::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Fmt(a) => fmt::run(a),
        Command::Lsp(a) => lsp::run(a),
        Command::Worker(a) => worker::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Diagnose(a) => diagnose::run(a),
        Command::History(a) => history::run(a),
    }
}
