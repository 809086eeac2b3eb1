//! The SLURM executor: a stage's missing runs become one job array; each task runs
//! `calib worker` on one run and writes its record into the same store (which must be on
//! a filesystem the nodes share). The driver waits for the records, asking the controller
//! only with a back-off, so adaptive stages still see every result before the next stage
//! is planned.
//!
//! Files, in `<store>/slurm/`: for each submission `<stage>-<id>.jobs.json` (the runs, one
//! per task index), `<stage>-<id>.sh` (the batch script), `<stage>-<id>.submitted.json`
//! (the array's job id) and `<stage>-<id>/<task>.out|.err` (the tasks' output). A driver
//! started again first looks for submissions whose array is still queued or running and
//! waits for those instead of submitting their runs twice.
//!
//! Only `sbatch`, `squeue` and `scontrol` are needed (no accounting daemon); `sacct` is
//! asked for a failed task's reason only when `scontrol` no longer knows the task.

use super::builtin::Meshes;
use super::execute::{execute, Batch, Executor, Job, Keep, CHECKPOINT_EVERY};
use super::store::{write_atomic, Outcome, RunRecord, RunRequestRecord, Store, ENGINE_VERSION};
use crate::check::Spec;
use crate::dem::Clock;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// How the driver submits and waits.
#[derive(Clone, Debug)]
pub struct Slurm {
    /// The spec, as the nodes see it (absolute).
    pub spec_file: PathBuf,
    /// The store's root, as the nodes see it (absolute, on a shared filesystem).
    pub store_root: PathBuf,
    /// The calib binary the tasks run (the same path on the nodes).
    pub calib: PathBuf,
    pub partition: Option<String>,
    /// A SLURM time limit per task (`--time`, e.g. `30:00`).
    pub time: Option<String>,
    /// CPUs per task; a task's simulation runs on that many threads.
    pub cpus_per_task: usize,
    /// At most this many tasks of an array at once (`--array=0-K%M`).
    pub max_parallel: Option<usize>,
    /// Longest pause between two `squeue` queries (they start 2 s apart and double).
    pub max_poll: Duration,
    /// Further arguments of every `calib worker` (e.g. `--backend liggghts`), so the
    /// tasks check the spec exactly as the driver did.
    pub worker_args: Vec<String>,
}

/// The runs of one array, one per task index.
#[derive(Serialize, Deserialize)]
struct JobList {
    spec: String,
    jobs: Vec<ListedJob>,
}

#[derive(Serialize, Deserialize)]
struct ListedJob {
    hash: String,
    stage: String,
    occurrence: usize,
    request: RunRequestRecord,
}

/// A submitted array.
#[derive(Clone, Serialize, Deserialize)]
struct Submission {
    job_id: String,
    name: String,
    /// The run hash of each task index.
    hashes: Vec<String>,
}

/// A run the driver waits for: its array and task index.
struct Pending {
    job: Job,
    sub: Submission,
    task: usize,
}

/// After the controller says a task is over, how long its record may take to appear
/// (written on another node of a shared filesystem).
const GRACE: Duration = Duration::from_secs(5);

impl Slurm {
    fn dir(&self) -> PathBuf {
        self.store_root.join("slurm")
    }

    /// Submissions whose array still has tasks queued or running.
    fn active_submissions(&self) -> Vec<(Submission, Vec<usize>)> {
        let Ok(entries) = std::fs::read_dir(self.dir()) else {
            return Vec::new();
        };
        let mut subs: Vec<Submission> = entries
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".submitted.json"))
            .filter_map(|e| std::fs::read_to_string(e.path()).ok())
            .filter_map(|t| serde_json::from_str(&t).ok())
            .collect();
        subs.sort_by(|a, b| a.name.cmp(&b.name));
        subs.into_iter()
            .filter_map(|s| match active_tasks(&s.job_id) {
                Ok(t) if !t.is_empty() => Some((s, t)),
                _ => None,
            })
            .collect()
    }

    /// Submit `jobs` as one array.
    fn submit(&self, batch: &Batch, jobs: &[Job]) -> Result<Submission, String> {
        let dir = self.dir();
        let hashes: Vec<String> = jobs.iter().map(|j| j.hash.clone()).collect();
        let digest = Sha256::digest(hashes.join("\n").as_bytes());
        let id: String = digest.iter().take(6).map(|b| format!("{b:02x}")).collect();
        let name = format!("{}-{id}", batch.stage);
        let logs = dir.join(&name);
        std::fs::create_dir_all(&logs)
            .map_err(|e| format!("cannot create {}: {e}", logs.display()))?;
        let list = JobList {
            spec: self.spec_file.display().to_string(),
            jobs: jobs
                .iter()
                .map(|j| ListedJob {
                    hash: j.hash.clone(),
                    stage: j.stage.clone(),
                    occurrence: j.occurrence,
                    request: (&j.req).into(),
                })
                .collect(),
        };
        let list_path = dir.join(format!("{name}.jobs.json"));
        let text = serde_json::to_string_pretty(&list).map_err(|e| e.to_string())?;
        write(&list_path, &text)?;
        // A stale failure must not pass for the new result.
        for j in jobs {
            batch.store.forget(&j.hash)?;
        }
        let mut opts = vec![
            "--parsable".to_string(),
            format!("--job-name=calib-{}", batch.stage),
            format!(
                "--array=0-{}{}",
                jobs.len() - 1,
                self.max_parallel.map_or(String::new(), |m| format!("%{m}"))
            ),
            format!("--output={}", logs.join("%a.out").display()),
            format!("--error={}", logs.join("%a.err").display()),
            format!("--cpus-per-task={}", self.cpus_per_task.max(1)),
        ];
        if let Some(p) = &self.partition {
            opts.push(format!("--partition={p}"));
        }
        if let Some(t) = &self.time {
            opts.push(format!("--time={t}"));
        }
        let script = format!(
            "#!/bin/sh\n\
             # calib: {} run(s) of stage `{}` of {}, one per array task.\n\
             # Submitted as: sbatch {} {name}.sh\n\
             exec {} worker --spec {} --jobs {} --index \"$SLURM_ARRAY_TASK_ID\" --store {} --threads {}{}\n",
            jobs.len(),
            batch.stage,
            self.spec_file.display(),
            opts.join(" "),
            quote(&self.calib),
            quote(&self.spec_file),
            quote(&list_path),
            quote(&self.store_root),
            self.cpus_per_task.max(1),
            self.worker_args
                .iter()
                .map(|a| format!(" {}", quote(std::path::Path::new(a))))
                .collect::<String>(),
        );
        let script_path = dir.join(format!("{name}.sh"));
        write(&script_path, &script)?;
        let out = Command::new("sbatch")
            .args(&opts)
            .arg(&script_path)
            .output()
            .map_err(|e| format!("cannot run sbatch (is SLURM installed here?): {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "sbatch refused the array ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        let job_id = stdout
            .lines()
            .next()
            .and_then(|l| l.split(';').next())
            .map(str::trim)
            .filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit()))
            .ok_or_else(|| format!("sbatch printed no job id: {}", stdout.trim()))?
            .to_string();
        let sub = Submission {
            job_id,
            name: name.clone(),
            hashes,
        };
        let text = serde_json::to_string_pretty(&sub).map_err(|e| e.to_string())?;
        write(&dir.join(format!("{name}.submitted.json")), &text)?;
        batch.note(format!(
            "submitted SLURM array {} ({} run(s){}); logs in {}",
            sub.job_id,
            jobs.len(),
            self.max_parallel
                .map_or(String::new(), |m| format!(", at most {m} at once")),
            logs.display()
        ));
        Ok(sub)
    }

    /// Wait until every pending run has a record: the worker's, or a failure with SLURM's
    /// reason once the controller says its task is over.
    fn wait(&self, batch: &Batch, mut pending: Vec<Pending>) {
        let mut interval = Duration::from_secs(2).min(self.max_poll);
        let mut next_query = Instant::now() + interval;
        let mut over_since: Option<Instant> = None;
        let mut warned = false;
        loop {
            pending.retain(|p| match batch.store.get(&p.job.hash) {
                Some(rec) => {
                    batch.finished(&rec);
                    false
                }
                None => true,
            });
            if pending.is_empty() {
                return;
            }
            let now = Instant::now();
            if now >= next_query {
                let mut active: BTreeMap<String, Vec<usize>> = BTreeMap::new();
                let mut ok = true;
                for p in &pending {
                    if !active.contains_key(&p.sub.job_id) {
                        match active_tasks(&p.sub.job_id) {
                            Ok(t) => {
                                active.insert(p.sub.job_id.clone(), t);
                            }
                            Err(e) => {
                                ok = false;
                                if !warned {
                                    batch.note(format!("cannot ask squeue ({e}); still waiting"));
                                    warned = true;
                                }
                                break;
                            }
                        }
                    }
                }
                let over = ok
                    && pending
                        .iter()
                        .any(|p| !active[&p.sub.job_id].contains(&p.task));
                match (over, over_since) {
                    (false, _) => over_since = None,
                    (true, None) => over_since = Some(now),
                    (true, Some(t)) if now - t >= GRACE => {
                        pending.retain(|p| {
                            if active[&p.sub.job_id].contains(&p.task) {
                                return true;
                            }
                            let rec = batch.store.get(&p.job.hash).unwrap_or_else(|| {
                                let rec = failure(self, p);
                                if let Err(e) = batch.store.put(&rec) {
                                    batch.note(format!("cannot record a failure: {e}"));
                                }
                                rec
                            });
                            batch.finished(&rec);
                            false
                        });
                        over_since = None;
                    }
                    (true, Some(_)) => {}
                }
                interval = (interval * 2).min(self.max_poll);
                // While a finished task's record may still be on its way, look again soon.
                next_query = now
                    + if over_since.is_some() {
                        Duration::from_secs(1)
                    } else {
                        interval
                    };
            }
            std::thread::sleep(Duration::from_secs(1));
        }
    }
}

impl Executor for Slurm {
    fn run(&self, batch: &Batch, jobs: &[Job]) -> Result<Vec<RunRecord>, String> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        std::fs::create_dir_all(self.dir())
            .map_err(|e| format!("cannot create {}: {e}", self.dir().display()))?;
        // Runs already queued or running in an array of an earlier driver are waited for.
        let mut pending = Vec::new();
        let mut fresh = Vec::new();
        let active = self.active_submissions();
        for job in jobs {
            let found = active.iter().find_map(|(s, _)| {
                s.hashes
                    .iter()
                    .position(|h| *h == job.hash)
                    .map(|task| (s.clone(), task))
            });
            match found {
                Some((sub, task)) => pending.push(Pending {
                    job: job.clone(),
                    sub,
                    task,
                }),
                None => fresh.push(job.clone()),
            }
        }
        for (s, _) in &active {
            let n = pending.iter().filter(|p| p.sub.job_id == s.job_id).count();
            if n > 0 {
                batch.note(format!(
                    "waiting for SLURM array {} submitted earlier ({n} run(s))",
                    s.job_id
                ));
            }
        }
        if !fresh.is_empty() {
            let sub = self.submit(batch, &fresh)?;
            pending.extend(fresh.into_iter().enumerate().map(|(task, job)| Pending {
                job,
                sub: sub.clone(),
                task,
            }));
        }
        self.wait(batch, pending);
        jobs.iter()
            .map(|j| {
                batch
                    .store
                    .get(&j.hash)
                    .ok_or_else(|| format!("run {} has no record after its task", j.hash))
            })
            .collect()
    }
}

/// The tasks of an array still queued or running; empty when it is over or SLURM no
/// longer knows it. Errors when the controller cannot be asked.
fn active_tasks(job_id: &str) -> Result<Vec<usize>, String> {
    let out = Command::new("squeue")
        .args(["--noheader", "--array", "--jobs", job_id, "--format=%i %T"])
        .output()
        .map_err(|e| format!("cannot run squeue: {e}"))?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        if stderr.contains("Invalid job id") {
            return Ok(Vec::new());
        }
        return Err(stderr.trim().to_string());
    }
    Ok(active_in(job_id, &String::from_utf8_lossy(&out.stdout)))
}

/// The task indices of `job_id` that `squeue --array --format="%i %T"` lists as not over.
fn active_in(job_id: &str, squeue: &str) -> Vec<usize> {
    const OVER: [&str; 9] = [
        "COMPLETED",
        "FAILED",
        "CANCELLED",
        "TIMEOUT",
        "NODE_FAIL",
        "PREEMPTED",
        "BOOT_FAIL",
        "DEADLINE",
        "OUT_OF_MEMORY",
    ];
    let mut tasks = Vec::new();
    for line in squeue.lines() {
        let mut it = line.split_whitespace();
        let (Some(id), Some(state)) = (it.next(), it.next()) else {
            continue;
        };
        if OVER.contains(&state) {
            continue;
        }
        if let Some(task) = id
            .strip_prefix(job_id)
            .and_then(|r| r.strip_prefix('_'))
            .and_then(|t| t.parse::<usize>().ok())
        {
            tasks.push(task);
        }
    }
    tasks
}

/// The record of a task that left none: SLURM's account of it and the end of its stderr.
fn failure(slurm: &Slurm, p: &Pending) -> RunRecord {
    let task = format!("{}_{}", p.sub.job_id, p.task);
    let state = scontrol_state(&task)
        .or_else(|| sacct_state(&task))
        .unwrap_or_else(|| "SLURM no longer knows its state".into());
    let err_file = slurm
        .dir()
        .join(&p.sub.name)
        .join(format!("{}.err", p.task));
    let tail = std::fs::read_to_string(&err_file)
        .ok()
        .map(|t| {
            let lines: Vec<&str> = t.lines().filter(|l| !l.trim().is_empty()).collect();
            lines[lines.len().saturating_sub(3)..].join(" | ")
        })
        .filter(|t| !t.is_empty())
        .map_or(String::new(), |t| format!("; the worker said: {t}"));
    RunRecord {
        hash: p.job.hash.clone(),
        request: (&p.job.req).into(),
        outcome: Outcome::Failed {
            reason: format!(
                "SLURM task {task} left no result: {state}{tail} (log {})",
                err_file.display()
            ),
        },
        wall_s: 0.0,
        engine: ENGINE_VERSION.into(),
        resumed: Vec::new(),
    }
}

/// `JobState`, `Reason` and `ExitCode` of a task from `scontrol show job`.
fn scontrol_state(task: &str) -> Option<String> {
    let out = Command::new("scontrol")
        .args(["show", "job", "--oneliner", task])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    state_in(&String::from_utf8_lossy(&out.stdout))
}

/// `JobState (exit code .., reason ..)` from `scontrol show job --oneliner` output.
fn state_in(text: &str) -> Option<String> {
    let field = |k: &str| {
        text.split_whitespace()
            .find_map(|w| w.strip_prefix(k).and_then(|r| r.strip_prefix('=')))
            .map(str::to_string)
    };
    let state = field("JobState")?;
    Some(format!(
        "{state} (exit code {}, reason {})",
        field("ExitCode").unwrap_or_else(|| "?".into()),
        field("Reason").unwrap_or_else(|| "?".into())
    ))
}

/// The same from accounting, where it runs.
fn sacct_state(task: &str) -> Option<String> {
    let out = Command::new("sacct")
        .args([
            "--noheader",
            "--parsable2",
            "--allocations",
            "--jobs",
            task,
            "--format=State,ExitCode,Reason",
        ])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().next().filter(|_| out.status.success())?;
    let f: Vec<&str> = line.split('|').collect();
    Some(format!(
        "{} (exit code {}, reason {})",
        f.first()?,
        f.get(1).unwrap_or(&"?"),
        f.get(2).unwrap_or(&"?")
    ))
}

/// One task's work: the `index`-th run of the list at `jobs`, computed on `threads`
/// threads and put into `store`. The run is checked against its hash, so a spec edited
/// since the submission is an error rather than a wrong record.
pub fn work(
    spec: &Spec,
    meshes: &Meshes,
    jobs: &Path,
    index: usize,
    store: &dyn Store,
    threads: usize,
) -> Result<RunRecord, String> {
    let text = std::fs::read_to_string(jobs)
        .map_err(|e| format!("cannot read {}: {e}", jobs.display()))?;
    let list: JobList = serde_json::from_str(&text)
        .map_err(|e| format!("{} is not a calib job list: {e}", jobs.display()))?;
    let entry = list.jobs.get(index).ok_or_else(|| {
        format!(
            "{} has {} runs; there is no run {index}",
            jobs.display(),
            list.jobs.len()
        )
    })?;
    if !spec.tests.contains_key(&entry.request.test) {
        return Err(format!(
            "the spec has no test `{}`: it changed since the array was submitted",
            entry.request.test
        ));
    }
    let job = Job::new(
        spec,
        (&entry.request).into(),
        &entry.stage,
        entry.occurrence,
    );
    if job.hash != entry.hash {
        return Err(format!(
            "run {index} is no longer the run that was submitted (hash {} now {}): the spec changed since; run the campaign again",
            entry.hash, job.hash
        ));
    }
    // A task the scheduler stops (its time limit, a preemption) and that is submitted
    // again continues from its last checkpoint.
    let note = |m: String| eprintln!("run {}: {m}", &job.hash[..12]);
    let keep = Keep {
        store,
        every: CHECKPOINT_EVERY,
        note: &note,
    };
    let rec = execute(spec, &job, meshes, threads, &Clock::default(), Some(keep));
    store.put(&rec)?;
    Ok(rec)
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    write_atomic(path, text.as_bytes()).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// A path as one word for `sh`.
fn quote(p: &Path) -> String {
    format!("'{}'", p.display().to_string().replace('\'', r"'\''"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference: the output of SLURM 22.05 (Debian 12) for an array of 4 tasks, 2 at once.
    #[test]
    fn squeue_lines_give_the_tasks_still_queued_or_running() {
        let out = "1_0 RUNNING\n1_1 RUNNING\n1_2 PENDING\n1_3 PENDING\n12_0 RUNNING\n1_4 COMPLETING\n1_5 COMPLETED\n";
        assert_eq!(active_in("1", out), vec![0, 1, 2, 3, 4]);
        assert_eq!(active_in("12", out), vec![0]);
        assert!(active_in("1", "").is_empty());
    }

    /// Reference: `scontrol show job --oneliner 1_2` of a task that exited with 3.
    #[test]
    fn scontrol_gives_state_exit_code_and_reason() {
        let out = "JobId=4 ArrayJobId=1 ArrayTaskId=2 JobName=t.sh UserId=root(0) JobState=FAILED Reason=NonZeroExitCode Dependency=(null) Requeue=1 Restarts=0 BatchFlag=1 Reboot=0 ExitCode=3:0 RunTime=00:00:03";
        assert_eq!(
            state_in(out).as_deref(),
            Some("FAILED (exit code 3:0, reason NonZeroExitCode)")
        );
        assert_eq!(state_in("garbage"), None);
    }

    #[test]
    fn quoting_survives_spaces_and_quotes() {
        assert_eq!(quote(Path::new("/a b/c'd")), r"'/a b/c'\''d'");
    }
}
