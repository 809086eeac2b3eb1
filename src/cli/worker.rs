//! `calib worker`: the task of a cluster job array. It computes one run of a job list that
//! `calib run --executor slurm` wrote and puts its record into the store. Hidden: only the
//! generated batch scripts call it.

use crate::run::slurm;
use crate::run::store::DirStore;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spec the runs belong to
    #[arg(long)]
    pub spec: PathBuf,
    /// The job list (`<store>/slurm/<stage>-<id>.jobs.json`)
    #[arg(long)]
    pub jobs: PathBuf,
    /// Which run of the list (the array task id, from 0)
    #[arg(long)]
    pub index: usize,
    /// The store the record goes to
    #[arg(long)]
    pub store: PathBuf,
    /// Threads of the simulation (results are the same for any count)
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[command(flatten)]
    pub engine: super::BackendArgs,
}

pub fn run(args: &Args) -> ExitCode {
    let (mut spec, _) = match super::files::load(&args.spec, &args.engine.check_options()) {
        Ok(s) => s,
        Err(c) => return c,
    };
    let meshes = match super::files::load_meshes(&mut spec, &args.spec) {
        Ok(m) => m,
        Err(c) => return c,
    };
    let store = DirStore {
        root: args.store.clone(),
    };
    match slurm::work(
        &spec,
        &meshes,
        &args.jobs,
        args.index,
        &store,
        args.threads.max(1),
    ) {
        Ok(rec) => {
            // The outcome is in the record; a failed run is still a finished task.
            println!(
                "{} {}",
                rec.hash,
                serde_json::to_string(&rec.outcome).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
