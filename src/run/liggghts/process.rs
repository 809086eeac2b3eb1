//! Running LIGGGHTS: a work folder, the `liggghts` (or `mpirun -np N liggghts`) process,
//! its errors, and the responses from its dumps.

use super::dump::parse_dump;
use super::input::{input, INSERTED};
use super::{FINAL_DUMP, FRAMES_DUMP, INPUT};
use crate::check::{Liggghts, Spec};
use crate::plan::RunRequest;
use crate::run::builtin::{self, Meshes, RunError, RunOutput};
use std::path::{Path, PathBuf};

/// `ERROR` lines of a LIGGGHTS log or output.
fn errors(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| l.trim_start().starts_with("ERROR"))
        .map(|l| l.trim().to_string())
        .collect()
}

/// LIGGGHTS' warning for an insertion step that placed fewer particles than it drew.
const SHORT: &str = "Less insertions than requested";

/// Insertion steps of a LIGGGHTS log that placed fewer particles than they drew.
fn short_insertions(log: &str) -> usize {
    log.lines()
        .filter(|l| l.trim_start().starts_with("WARNING") && l.contains(SHORT))
        .count()
}

static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A fresh work folder under the system's temporary folder.
fn work_dir() -> Result<PathBuf, RunError> {
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("calib-liggghts-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)
        .map_err(|e| RunError::Lower(format!("cannot create {}: {e}", dir.display())))?;
    Ok(dir)
}

/// The command that runs LIGGGHTS on `in.calib` in `dir`.
fn command(cfg: &Liggghts, dir: &Path) -> std::process::Command {
    let exe = cfg.executable.clone().unwrap_or_else(|| "liggghts".into());
    let mut c = if cfg.processes > 1 {
        let mut c = std::process::Command::new("mpirun");
        // Open MPI refuses root (containers, CI) without these.
        c.args(["--allow-run-as-root", "--oversubscribe", "-np"])
            .arg(cfg.processes.to_string())
            .arg(exe);
        c
    } else {
        std::process::Command::new(exe)
    };
    c.args(["-in", INPUT, "-log", "log.liggghts", "-echo", "none"])
        .current_dir(dir)
        .stdin(std::process::Stdio::null());
    c
}

/// Run a request on LIGGGHTS and compute the test's responses with the built-in
/// response functions. The work folder is removed after a success (unless the environment
/// sets `CALIB_LIGGGHTS_KEEP`) and kept, named in the error, after a failure.
pub fn run(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    cfg: &Liggghts,
) -> Result<RunOutput, RunError> {
    let inp = input(spec, req, meshes, cfg)?;
    let dir = work_dir()?;
    let fail =
        |m: String| RunError::Lower(format!("LIGGGHTS: {m} (work folder {})", dir.display()));
    for (name, text) in
        std::iter::once((INPUT.to_string(), inp.script.clone())).chain(inp.files.iter().cloned())
    {
        std::fs::write(dir.join(&name), text)
            .map_err(|e| fail(format!("cannot write {name}: {e}")))?;
    }
    let out = command(cfg, &dir).output().map_err(|e| {
        fail(format!(
            "cannot start `{}`: {e} (is LIGGGHTS installed? see docs/liggghts.md)",
            cfg.executable.as_deref().unwrap_or(if cfg.processes > 1 {
                "mpirun"
            } else {
                "liggghts"
            })
        ))
    })?;
    let log = std::fs::read_to_string(dir.join("log.liggghts")).unwrap_or_default();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let mut errs = errors(&log);
    if errs.is_empty() {
        errs = errors(&stdout);
    }
    if !errs.is_empty() {
        errs.dedup();
        return Err(fail(errs.join("; ")));
    }
    if !out.status.success() {
        let tail: Vec<&str> = stdout.lines().rev().take(5).collect();
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(fail(format!(
            "exited with {}: {} {}",
            out.status,
            err.trim(),
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        )));
    }
    let text = std::fs::read_to_string(dir.join(FINAL_DUMP))
        .map_err(|e| fail(format!("no final dump: {e}")))?;
    let last = parse_dump(&text, inp.dt)
        .map_err(fail)?
        .pop()
        .ok_or_else(|| fail("the final dump holds no frame".into()))?;
    // What the factories inserted, as the script prints it at its end.
    let inserted = log
        .lines()
        .chain(stdout.lines())
        .find_map(|l| l.trim().strip_prefix(INSERTED))
        .and_then(|n| n.trim().parse::<f64>().ok())
        .map(|n| n.round() as u64)
        .ok_or_else(|| fail(format!("no `{INSERTED}` line in LIGGGHTS' output")))?;
    let kept = last.bodies.len() as u64;
    if kept > inserted || (!inp.sink && kept != inserted) {
        return Err(fail(format!(
            "the final dump holds {kept} particles, but {inserted} were inserted"
        )));
    }
    // A run that outlasts its feeds must have inserted every particle (LIGGGHTS drops
    // what it cannot place; the built-in engine defers it): otherwise the two would differ.
    let tick = 2e-3 + 2.0 * inp.dt;
    if last.time > inp.feeds_end + tick && inserted < inp.expected_particles {
        return Err(fail(format!(
            "inserted {inserted} of {} particles: the factory region is too small for the \
             feed rate",
            inp.expected_particles
        )));
    }
    // A size distribution needs every attempted insertion placed: LIGGGHTS orders each
    // insertion's particles from large to small and drops those it cannot place, so a
    // crowded factory region pours more large beads than the spec draws (the built-in
    // engine defers instead and pours more small ones: docs/liggghts.md, "The rough
    // pedestal").
    let short = short_insertions(&log);
    if inp.distribution && short > 0 {
        return Err(fail(format!(
            "{short} insertions placed fewer particles than requested (`{SHORT}`): with a \
             size distribution LIGGGHTS drops the small ones it cannot place, so the size mix \
             is not the spec's; widen the factory region or lower the feed rate"
        )));
    }
    let frames = match std::fs::read_to_string(dir.join(FRAMES_DUMP)) {
        Ok(t) => parse_dump(&t, inp.dt).map_err(fail)?,
        Err(_) => Vec::new(),
    };
    let measured = builtin::responses(spec, req, &last, &frames)?;
    if std::env::var_os("CALIB_LIGGGHTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(RunOutput {
        responses: measured.values,
        uncertainties: measured.uncertainties,
        failed: measured.failed,
        particles: last.bodies.len(),
        steps: (last.time / inp.dt).round() as u64,
        simulated_s: last.time,
        ended: builtin::ended_at(&spec.tests[&req.test], req, last.time, inp.dt)?,
        in_flight: measured.in_flight,
        removed: (inserted - kept) as usize,
        final_snapshot: last,
        resumed: Vec::new(),
        earlier_wall_s: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_insertions_are_counted_from_the_warnings() {
        // Lines as LIGGGHTS 3.8.0 writes them (a crowded region, seed 1).
        let log = "INFO: Particle insertion ins1: inserted 8 particle templates (mass 8.2e-05) at step 1565\n\
                   WARNING: Particle insertion: Less insertions than requested (./src/fix_insert.cpp:814)\n\
                   INFO: Particle insertion ins1: inserted 4 particle templates (mass 4.9e-05) at step 1749\n\
                   WARNING: Particle insertion: Less insertions than requested (./src/fix_insert.cpp:814)\n\
                   WARNING: Lost atoms: original 12 current 11\n";
        assert_eq!(short_insertions(log), 2);
        assert_eq!(short_insertions("INFO: inserted 8 particle templates\n"), 0);
    }
}
