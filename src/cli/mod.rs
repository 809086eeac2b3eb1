//! Command-line interface: parses arguments, reads files, calls the core, prints.
//! Exit codes: 0 clean, 1 input has errors, 2 internal or I/O failure.

pub mod bench;
pub mod check;
pub mod compare;
pub mod csv;
pub mod design;
pub mod diagnose;
pub mod fit;
pub mod history;
pub mod plan;
pub mod run;
pub mod sim;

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
    /// Generate an experimental design (Plackett–Burman, Box–Behnken, CCD, factorial, Latin hypercube)
    Design(design::Args),
    /// Fit a response-surface model to a CSV of runs: ANOVA, fit statistics, coefficients, diagnostics
    Fit(fit::Args),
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
        Command::Design(a) => design::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Diagnose(a) => diagnose::run(a),
        Command::History(a) => history::run(a),
    }
}
