//! Executing run requests through the store: a finished run is taken from the store, the
//! rest are computed in parallel on their tests' backends and stored as they finish. The
//! campaign, `calib compare` and the other commands that need simulations all go through
//! [`through_store`], so no run is ever computed twice.

use super::builtin::{self, Meshes};
use super::store::{Outcome, RunRecord, Store, ENGINE_VERSION};
use super::{external, recorded, RunRequest};
use crate::check::{Backend, Spec};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// One simulation to run, with its identity in the store.
#[derive(Clone, Debug)]
pub struct Job {
    pub req: RunRequest,
    /// [`super::store::run_hash`] of the request.
    pub hash: String,
    /// The stage that asked for it; recorded backends read this stage's table.
    pub stage: String,
    /// Recorded backends: the replicate index of this point within the stage.
    pub occurrence: usize,
}

/// A job's record and whether it came from the store.
#[derive(Clone, Debug)]
pub struct Done {
    pub record: RunRecord,
    pub cached: bool,
}

/// Progress events, for the CLI to show.
#[derive(Clone, Debug)]
pub enum Event {
    StageStarted {
        stage: String,
        runs: usize,
        cached: usize,
    },
    RunFinished {
        stage: String,
        done: usize,
        total: usize,
        wall_s: f64,
        failed: bool,
    },
    StageFinished {
        stage: String,
    },
}

/// The record of every job, in job order: from the store when it holds a successful run,
/// else computed by `workers` threads at once and stored. A failed run is recorded with
/// its reason but computed again on the next attempt: the failure may have been the
/// environment's (an external command, a full disk). Errors only when the store cannot be
/// written.
pub fn through_store(
    spec: &Spec,
    store: &dyn Store,
    meshes: &Meshes,
    workers: usize,
    stage: &str,
    jobs: &[Job],
    progress: &(dyn Fn(Event) + Sync),
) -> Result<Vec<Done>, String> {
    let cached: Vec<Option<RunRecord>> = jobs
        .iter()
        .map(|j| {
            store
                .get(&j.hash)
                .filter(|r| matches!(r.outcome, Outcome::Ok { .. }))
        })
        .collect();
    let n_cached = cached.iter().filter(|c| c.is_some()).count();
    progress(Event::StageStarted {
        stage: stage.into(),
        runs: jobs.len(),
        cached: n_cached,
    });
    let todo: Vec<usize> = (0..jobs.len()).filter(|i| cached[*i].is_none()).collect();
    let done = AtomicUsize::new(n_cached);
    let total = jobs.len();
    // Plain worker threads pull runs from a shared counter. (Not a rayon pool: a rayon
    // worker waiting on the engine's own pool would start further runs on its stack,
    // running far more simulations at once than `workers` allows.)
    let next = AtomicUsize::new(0);
    let workers = workers.max(1).min(todo.len().max(1));
    let mut computed: Vec<(usize, Result<RunRecord, String>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::SeqCst);
                        let Some(&i) = todo.get(k) else { break };
                        let rec = execute(spec, &jobs[i], meshes);
                        let stored = store.put(&rec).map(|_| rec);
                        let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                        if let Ok(r) = &stored {
                            progress(Event::RunFinished {
                                stage: jobs[i].stage.clone(),
                                done: d,
                                total,
                                wall_s: r.wall_s,
                                failed: matches!(r.outcome, Outcome::Failed { .. }),
                            });
                        }
                        out.push((i, stored));
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    computed.sort_by_key(|(i, _)| *i);
    let mut out: Vec<Option<Done>> = cached
        .into_iter()
        .map(|c| {
            c.map(|record| Done {
                record,
                cached: true,
            })
        })
        .collect();
    for (i, r) in computed {
        out[i] = Some(Done {
            record: r?,
            cached: false,
        });
    }
    out.into_iter()
        .enumerate()
        .map(|(i, d)| d.ok_or_else(|| format!("run {} was lost (a worker thread panicked)", i + 1)))
        .collect()
}

/// Compute one run on its test's backend.
pub fn execute(spec: &Spec, job: &Job, meshes: &Meshes) -> RunRecord {
    let start = Instant::now();
    let test = &spec.tests[&job.req.test];
    let names: Vec<String> = test.responses.keys().cloned().collect();
    let outcome = match &test.backend {
        Backend::Builtin => match builtin::run(spec, &job.req, meshes, 1) {
            Ok(o) => Outcome::Ok {
                responses: o.responses.into_iter().collect(),
                particles: o.particles,
                steps: o.steps,
                simulated_s: o.simulated_s,
            },
            Err(e) => Outcome::Failed {
                reason: e.to_string(),
            },
        },
        Backend::Recorded { tables, column } => match tables.get(&job.stage) {
            None => Outcome::Failed {
                reason: format!("the recorded backend has no `{}` table", job.stage),
            },
            Some(t) => {
                let mut responses = Vec::new();
                let mut err = None;
                for n in &names {
                    match recorded::lookup(
                        spec,
                        t,
                        column.as_deref().unwrap_or(n),
                        &job.req,
                        n,
                        job.occurrence,
                    ) {
                        Ok(v) => responses.push((n.clone(), v)),
                        Err(e) => err = Some(e),
                    }
                }
                match err {
                    Some(reason) => Outcome::Failed { reason },
                    None => Outcome::Ok {
                        responses,
                        particles: 0,
                        steps: 0,
                        simulated_s: 0.0,
                    },
                }
            }
        },
        Backend::External { command } => match external::run(command, &job.req, &names) {
            Ok(v) => Outcome::Ok {
                responses: v.into_iter().collect(),
                particles: 0,
                steps: 0,
                simulated_s: 0.0,
            },
            Err(reason) => Outcome::Failed { reason },
        },
    };
    RunRecord {
        hash: job.hash.clone(),
        request: (&job.req).into(),
        outcome,
        wall_s: start.elapsed().as_secs_f64(),
        engine: ENGINE_VERSION.into(),
    }
}
