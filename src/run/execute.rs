//! Executing run requests through the store: a finished run is taken from the store, the
//! rest are handed to an [`Executor`] (the local thread pool, or a cluster scheduler such as
//! [`super::slurm::Slurm`]) which gets each computed and its record into the store. A failed
//! run is retried with a derived seed when the study allows it. The campaign,
//! `calib compare` and the other commands that need simulations all go through
//! [`through_store`], so no run is ever computed twice.

use super::builtin::{self, Meshes};
use super::store::{run_hash, Lookup, Outcome, RunRecord, Store, ENGINE_VERSION};
use super::{external, recorded, RunRequest};
use crate::check::{Backend, Spec};
use crate::dem::Clock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Held while a computed run is written to the store and reported as finished.
static KEEPING: Mutex<()> = Mutex::new(());

/// Wait until no run is between its store write and its report, and hold off the next:
/// an interrupt that holds this sees the store and the runs reported kept agree.
pub fn hold_keeping() -> MutexGuard<'static, ()> {
    KEEPING
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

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

impl Job {
    /// The job of `req`, asked by `stage` as the `occurrence`-th replicate of its point
    /// there. A recorded backend's result also depends on its table's stage and row, so
    /// those enter its identity; a simulation's depends on the request alone.
    pub fn new(spec: &Spec, req: RunRequest, stage: &str, occurrence: usize) -> Job {
        let recorded = matches!(
            spec.tests.get(&req.test).map(|t| &t.backend),
            Some(Backend::Recorded { .. })
        );
        let extra = if recorded {
            format!("{stage}#{occurrence}")
        } else {
            String::new()
        };
        Job {
            hash: run_hash(spec, &req, &extra),
            req,
            stage: stage.to_string(),
            occurrence,
        }
    }

    /// The `attempt`-th retry (1-based) of this job: the same request with a seed derived
    /// from this one's, so it is the same on any thread count and any executor.
    pub fn retry(&self, spec: &Spec, attempt: u32) -> Job {
        let mut req = self.req.clone();
        req.seed = retry_seed(self.req.seed, attempt);
        Job::new(spec, req, &self.stage, self.occurrence)
    }
}

/// The seed of the `attempt`-th retry of a run with `seed`.
pub fn retry_seed(seed: u64, attempt: u32) -> u64 {
    // "retry" in ASCII, then the attempt: disjoint from the replicate seeds of
    // `plan::run_seed`, which mix small replicate indices.
    const SALT: u64 = 0x7265_7472_7900_0000;
    crate::rng::mix(seed, SALT | u64::from(attempt))
}

/// A job's record and whether it came from the store.
#[derive(Clone, Debug)]
pub struct Done {
    /// The record of the last attempt: the job's own, or its retry's (another seed, so
    /// another hash).
    pub record: RunRecord,
    pub cached: bool,
    /// Why the earlier attempts failed, in order (empty when the first attempt stood).
    pub retried: Vec<String>,
}

/// Progress events, for the CLI to show.
#[derive(Clone, Debug)]
pub enum Event {
    StageStarted {
        stage: String,
        runs: usize,
        cached: usize,
    },
    /// A run began here; `clock` (when the executor can see it) shows its simulated time.
    RunStarted {
        stage: String,
        hash: String,
        clock: Option<Clock>,
    },
    RunFinished {
        stage: String,
        hash: String,
        done: usize,
        /// Grows when failed runs are retried.
        total: usize,
        wall_s: f64,
        /// The run, or one of its responses, failed.
        failed: bool,
        /// What went wrong or is worth a look: the failure, or that the run reached its
        /// maximum time unsettled.
        note: Option<String>,
    },
    /// What the executor is doing (a job array submitted, runs retried, ...).
    Note {
        stage: String,
        message: String,
    },
    StageFinished {
        stage: String,
    },
}

/// What an executor works with: the spec, the store its records go to, and the progress
/// of the stage.
pub struct Batch<'a> {
    pub spec: &'a Spec,
    pub store: &'a dyn Store,
    pub meshes: &'a Meshes,
    pub stage: &'a str,
    progress: &'a (dyn Fn(Event) + Sync),
    done: AtomicUsize,
    total: AtomicUsize,
}

impl Batch<'_> {
    /// Report that `job` began (locally, with its clock; on a cluster, without).
    pub fn started(&self, job: &Job, clock: Option<Clock>) {
        (self.progress)(Event::RunStarted {
            stage: self.stage.into(),
            hash: job.hash.clone(),
            clock,
        });
    }
    /// Report that a run's record is in the store.
    pub fn finished(&self, rec: &RunRecord) {
        let done = self.done.fetch_add(1, Ordering::SeqCst) + 1;
        (self.progress)(Event::RunFinished {
            stage: self.stage.into(),
            hash: rec.hash.clone(),
            done,
            total: self.total.load(Ordering::SeqCst),
            wall_s: rec.wall_s,
            failed: rec.failure().is_some(),
            note: rec.failure().or_else(|| {
                rec.unsettled().then(|| match &rec.outcome {
                    Outcome::Ok { simulated_s, .. } => {
                        format!("unsettled at its maximum time, {simulated_s:.3} s")
                    }
                    Outcome::Failed { .. } => String::new(),
                })
            }),
        });
    }
    pub fn note(&self, message: String) {
        (self.progress)(Event::Note {
            stage: self.stage.into(),
            message,
        });
    }
}

/// Gets runs computed. The local pool and each cluster scheduler are one implementation.
pub trait Executor: Sync {
    /// Compute every job (none is in the store yet, or only as a failure to compute
    /// again), put each record into `batch.store` as it finishes, report each through
    /// [`Batch::finished`], and return the records in job order. A run that fails is a
    /// record with its reason, not an error; errors are for an executor that cannot work
    /// (a store that cannot be written, a scheduler that refuses the jobs).
    fn run(&self, batch: &Batch, jobs: &[Job]) -> Result<Vec<RunRecord>, String>;
}

/// Runs on this machine: `workers` simulations at once, one thread each, each saving a
/// checkpoint into the store every `checkpoint_every` of wall time (none: never), from
/// which the next campaign continues it.
pub struct LocalPool {
    pub workers: usize,
    pub checkpoint_every: Option<Duration>,
}

/// How often a built-in run is checkpointed unless told otherwise: runs shorter than this
/// are never checkpointed at all.
pub const CHECKPOINT_EVERY: Duration = Duration::from_secs(600);

impl LocalPool {
    /// `workers` at once, checkpointing every [`CHECKPOINT_EVERY`].
    pub fn new(workers: usize) -> LocalPool {
        LocalPool {
            workers,
            checkpoint_every: Some(CHECKPOINT_EVERY),
        }
    }
}

/// Where and how often a run in progress is checkpointed, and where to say what became
/// of a checkpoint that could not be used or kept.
#[derive(Clone, Copy)]
pub struct Keep<'a> {
    pub store: &'a dyn Store,
    pub every: Duration,
    pub note: &'a (dyn Fn(String) + Sync),
}

impl Executor for LocalPool {
    fn run(&self, batch: &Batch, jobs: &[Job]) -> Result<Vec<RunRecord>, String> {
        // Plain worker threads pull runs from a shared counter. (Not a rayon pool: a rayon
        // worker waiting on the engine's own pool would start further runs on its stack,
        // running far more simulations at once than `workers` allows.)
        let next = AtomicUsize::new(0);
        let workers = self.workers.max(1).min(jobs.len().max(1));
        let mut computed: Vec<(usize, Result<RunRecord, String>)> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    scope.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let i = next.fetch_add(1, Ordering::SeqCst);
                            let Some(job) = jobs.get(i) else { break };
                            let clock = Clock::default();
                            batch.started(job, Some(clock.clone()));
                            let note =
                                |m: String| batch.note(format!("run {}: {m}", &job.hash[..12]));
                            let keep = self.checkpoint_every.map(|every| Keep {
                                store: batch.store,
                                every,
                                note: &note,
                            });
                            let rec = execute(batch.spec, job, batch.meshes, 1, &clock, keep);
                            let stored = {
                                let _keeping = hold_keeping();
                                let stored = batch.store.put(&rec).map(|_| rec);
                                if let Ok(r) = &stored {
                                    batch.finished(r);
                                }
                                stored
                            };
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
        if computed.len() != jobs.len() {
            return Err("a run was lost (a worker thread panicked)".into());
        }
        computed.into_iter().map(|(_, r)| r).collect()
    }
}

/// The record of every job, in job order: from the store when it holds a successful run,
/// else computed by `executor` and stored. A failed run is recorded with its reason but
/// computed again on the next attempt: the failure may have been the environment's (an
/// external command, a full disk, a cluster node). When the study allows `retries`, a
/// failed run is run again with a derived seed ([`Job::retry`]), itself looked up in the
/// store first. A run that measured some of its responses but not all counts as failed
/// here (its reasons are in [`RunRecord::failure`]). Errors only when the executor cannot
/// work.
pub fn through_store(
    spec: &Spec,
    store: &dyn Store,
    meshes: &Meshes,
    executor: &dyn Executor,
    stage: &str,
    jobs: &[Job],
    progress: &(dyn Fn(Event) + Sync),
) -> Result<Vec<Done>, String> {
    // A stored record is used when it is whole (its checksum), of this very run (its
    // request hashes to the job's hash again) and successful; one that cannot be trusted
    // is computed again, with a warning.
    let warn = |message: String| {
        progress(Event::Note {
            stage: stage.into(),
            message: format!("warning: {message}: computing it again"),
        })
    };
    let lookup = |j: &Job| match store.lookup(&j.hash) {
        Lookup::Found(r) => {
            let again = Job::new(spec, RunRequest::from(&r.request), &j.stage, j.occurrence);
            if again.hash != j.hash {
                warn(format!(
                    "stored run {}: its request is another run's",
                    &j.hash[..j.hash.len().min(12)]
                ));
                return None;
            }
            // A run whose responses were not all measured is computed again, like a
            // failed one.
            r.failure().is_none().then_some(r)
        }
        Lookup::Untrusted(why) => {
            warn(why);
            None
        }
        Lookup::Missing => None,
    };
    let mut slots: Vec<Option<Done>> = jobs
        .iter()
        .map(|j| {
            lookup(j).map(|record| Done {
                record,
                cached: true,
                retried: Vec::new(),
            })
        })
        .collect();
    let n_cached = slots.iter().filter(|c| c.is_some()).count();
    progress(Event::StageStarted {
        stage: stage.into(),
        runs: jobs.len(),
        cached: n_cached,
    });
    let batch = Batch {
        spec,
        store,
        meshes,
        stage,
        progress,
        done: AtomicUsize::new(n_cached),
        total: AtomicUsize::new(jobs.len()),
    };
    // (index of the original job, the job of this attempt, earlier failures)
    let mut todo: Vec<(usize, Job, Vec<String>)> = (0..jobs.len())
        .filter(|i| slots[*i].is_none())
        .map(|i| (i, jobs[i].clone(), Vec::new()))
        .collect();
    let mut attempt = 0;
    while !todo.is_empty() {
        let to_run: Vec<Job> = todo.iter().map(|(_, j, _)| j.clone()).collect();
        let records = executor.run(&batch, &to_run)?;
        if records.len() != to_run.len() {
            return Err(format!(
                "the executor returned {} records for {} runs",
                records.len(),
                to_run.len()
            ));
        }
        attempt += 1;
        let mut again = Vec::new();
        for ((i, _, mut failures), record) in todo.into_iter().zip(records) {
            match record.failure() {
                Some(reason) if attempt <= spec.study.retries => {
                    failures.push(reason);
                    let retry = jobs[i].retry(spec, attempt);
                    match lookup(&retry) {
                        Some(record) => {
                            batch.total.fetch_add(1, Ordering::SeqCst);
                            batch.finished(&record);
                            slots[i] = Some(Done {
                                record,
                                cached: true,
                                retried: failures,
                            });
                        }
                        None => again.push((i, retry, failures)),
                    }
                }
                _ => {
                    slots[i] = Some(Done {
                        record,
                        cached: false,
                        retried: failures,
                    })
                }
            }
        }
        if !again.is_empty() {
            batch.total.fetch_add(again.len(), Ordering::SeqCst);
            batch.note(format!(
                "{} run(s) failed; retrying with new seeds (attempt {} of {})",
                again.len(),
                attempt + 1,
                spec.study.retries + 1
            ));
        }
        todo = again;
    }
    slots
        .into_iter()
        .enumerate()
        .map(|(i, d)| d.ok_or_else(|| format!("run {} was lost", i + 1)))
        .collect()
}

/// Compute one run on its test's backend; a built-in simulation uses `threads` threads
/// (the results are the same for any count) and publishes its simulated time on `clock`.
pub fn execute(
    spec: &Spec,
    job: &Job,
    meshes: &Meshes,
    threads: usize,
    clock: &Clock,
    keep: Option<Keep>,
) -> RunRecord {
    let start = Instant::now();
    let (mut resumed, mut earlier_wall_s) = (Vec::new(), 0.0);
    let test = &spec.tests[&job.req.test];
    let names: Vec<String> = test.responses.keys().cloned().collect();
    let mut simulated = |r: Result<builtin::RunOutput, builtin::RunError>| match r {
        Ok(o) => {
            (resumed, earlier_wall_s) = (o.resumed, o.earlier_wall_s);
            Outcome::Ok {
                responses: o.responses.into_iter().collect(),
                particles: o.particles,
                steps: o.steps,
                simulated_s: o.simulated_s,
                uncertainties: o.uncertainties.into_iter().collect(),
                failed: o.failed.into_iter().collect(),
                ended: Some(o.ended),
                in_flight: o.in_flight,
                removed: o.removed,
            }
        }
        Err(e) => Outcome::Failed {
            reason: e.to_string(),
        },
    };
    let outcome = match &test.backend {
        Backend::Builtin => simulated(match keep {
            None => builtin::run_watched(spec, &job.req, meshes, threads, clock),
            Some(k) => {
                let save = |bytes: &[u8]| k.store.keep_partial(&job.hash, bytes);
                let ckpt = builtin::Checkpoints {
                    resume: k.store.partial(&job.hash),
                    every: k.every,
                    save: &save,
                    note: k.note,
                };
                builtin::run_resumable(spec, &job.req, meshes, threads, clock, &ckpt)
            }
        }),
        Backend::Liggghts(cfg) => simulated(super::liggghts::run(spec, &job.req, meshes, cfg)),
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
                        uncertainties: Vec::new(),
                        failed: Vec::new(),
                        ended: None,
                        in_flight: 0,
                        removed: 0,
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
                uncertainties: Vec::new(),
                failed: Vec::new(),
                ended: None,
                in_flight: 0,
                removed: 0,
            },
            Err(reason) => Outcome::Failed { reason },
        },
    };
    RunRecord {
        hash: job.hash.clone(),
        request: (&job.req).into(),
        outcome,
        wall_s: earlier_wall_s + start.elapsed().as_secs_f64(),
        engine: ENGINE_VERSION.into(),
        resumed,
    }
}
