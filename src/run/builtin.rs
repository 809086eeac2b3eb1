//! The built-in backend: a run request is lowered into a [`dem::Scene`] ([`lower`]), the
//! engine runs it, and the test's responses are computed from the final (and
//! intermediate) snapshots ([`responses`]).

mod lower;
mod responses;

pub use lower::{end_criteria, identity_scene, rough_spheres, scene};
pub use responses::{ended_at, repose_settings, responses, Responses};

use super::{RequestError, RunRequest};
use crate::check::{self, Response, Spec};
use crate::dem::end::Ended;
use crate::dem::snapshot::Snapshot;
use crate::dem::{self};
use indexmap::IndexMap;
use serde::Serialize;

/// What one run produced.
#[derive(Clone, Debug, Serialize)]
pub struct RunOutput {
    /// Response values in SI, in the test's order.
    pub responses: IndexMap<String, f64>,
    /// Uncertainty of a response where the response function gives one (e.g. the standard
    /// uncertainty of the repose angle: sector spread and flank-fit error), SI.
    pub uncertainties: IndexMap<String, f64>,
    /// Responses that could not be measured, with the reason, in the test's order. The
    /// others are still in `responses`.
    pub failed: IndexMap<String, String>,
    pub particles: usize,
    pub steps: u64,
    pub simulated_s: f64,
    /// Why the run ended: `Unsettled` when it reached its maximum time unsettled.
    pub ended: Ended,
    /// Bodies still in flight at the end, which the responses left out.
    pub in_flight: usize,
    /// Bodies a sink removed.
    pub removed: usize,
    pub final_snapshot: Snapshot,
    /// The simulated times (s) at which the run was continued from a checkpoint, in order
    /// (empty for a run made in one go).
    pub resumed: Vec<f64>,
    /// Wall time (s) spent on the run before its last continuation.
    pub earlier_wall_s: f64,
}

/// Saving a run as it goes, so that one interrupted (a session or a job's time limit
/// ending, a machine going down) continues where its last checkpoint left it, with the
/// results of the uninterrupted run, bit for bit.
pub struct Checkpoints<'a> {
    /// The last checkpoint saved of this very run, to continue from.
    pub resume: Option<Vec<u8>>,
    /// Wall time between two checkpoints.
    pub every: std::time::Duration,
    /// Keeps a checkpoint, in place of the last (whole or not at all).
    pub save: &'a (dyn Fn(&[u8]) -> Result<(), String> + Sync),
    /// Says what became of a checkpoint that could not be used or kept (the run goes on
    /// without it).
    pub note: &'a (dyn Fn(String) + Sync),
}

/// The first bytes of a run's checkpoint and its layout's version.
const CHECKPOINT_MAGIC: &[u8; 12] = b"calib-run\0\0\x01";

/// A run's checkpoint: its wall time so far, its earlier continuations, the end
/// criteria's state and the engine's.
fn checkpoint(wall_s: f64, resumed: &[f64], end: &dem::end::End, sim: &dem::Simulation) -> Vec<u8> {
    use crate::dem::pack::Pack;
    let mut w = CHECKPOINT_MAGIC.to_vec();
    (wall_s, resumed.to_vec(), sim.time(), end.checkpoint()).put(&mut w);
    w.extend_from_slice(&sim.checkpoint());
    w
}

/// Where a checkpointed run stands: (simulated time, wall time so far in s, earlier
/// continuations); None when the bytes are not a run's checkpoint.
pub fn checkpoint_progress(bytes: &[u8]) -> Option<(f64, f64, usize)> {
    let (wall, resumed, _, _) = unpack_checkpoint(bytes).ok()?;
    let (&t, earlier) = resumed.split_last()?;
    Some((t, wall, earlier.len()))
}

/// [`checkpoint`]'s parts: the wall time so far, the continuations with this one, the end
/// criteria's bytes, the engine's bytes.
type Unpacked<'a> = (f64, Vec<f64>, Vec<u8>, &'a [u8]);

/// [`checkpoint`]'s bytes taken apart.
fn unpack_checkpoint(bytes: &[u8]) -> Result<Unpacked<'_>, String> {
    use crate::dem::pack::{Pack, Reader};
    let rest = bytes
        .strip_prefix(CHECKPOINT_MAGIC.as_slice())
        .ok_or("not a checkpoint of this calib's layout")?;
    let mut r = Reader::new(rest);
    let (wall, mut resumed, time, end): (f64, Vec<f64>, f64, Vec<u8>) =
        Pack::get(&mut r).map_err(|e| e.0)?;
    resumed.push(time);
    Ok((wall, resumed, end, &rest[r.position()..]))
}

impl From<RequestError> for RunError {
    fn from(e: RequestError) -> Self {
        RunError::Lower(e.to_string())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Lower(String),
    #[error(transparent)]
    Sim(#[from] dem::SimError),
    #[error("response `{name}`: {message}")]
    Response { name: String, message: String },
}

/// STL bytes of the spec's mesh bodies, keyed by the path written in the spec (the CLI
/// reads them).
pub type Meshes = IndexMap<String, Vec<u8>>;

/// Run a request on the built-in engine and compute the test's responses.
pub fn run(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    threads: usize,
) -> Result<RunOutput, RunError> {
    run_watched(spec, req, meshes, threads, &dem::Clock::default())
}

/// [`run`], publishing the simulated time on `clock` (progress bars).
pub fn run_watched(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    threads: usize,
    clock: &dem::Clock,
) -> Result<RunOutput, RunError> {
    run_sampled(spec, req, meshes, threads, clock, None, None).map(|(out, _)| out)
}

/// [`run_watched`], saving checkpoints as it goes and continuing from `ckpt.resume` when
/// it holds one of this run (one that cannot be used is noted, and the run starts over).
pub fn run_resumable(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    threads: usize,
    clock: &dem::Clock,
    ckpt: &Checkpoints,
) -> Result<RunOutput, RunError> {
    run_sampled(spec, req, meshes, threads, clock, None, Some(ckpt)).map(|(out, _)| out)
}

/// At most this many frames in a [`run_frames`] request: the engine holds them in memory
/// until the run ends (about 40 bytes per sphere and 90 per particle each).
pub const MAX_FRAMES: f64 = 1000.0;

/// [`run`], also keeping the particle state about every `every` simulated seconds (for
/// `calib sim --dump`): the output, and the frames in time order (the final state not
/// among them unless a frame fell on the last step). The responses are those of [`run`]:
/// where the test's responses sample snapshots of their own (a discharge rate), the frames
/// fall on a grid shared with theirs — the interval becomes the nearest whole multiple of
/// the response's sampling interval, or the largest whole fraction of it not above
/// `every` — and the responses read the snapshots a run without frames would have kept.
pub fn run_frames(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    threads: usize,
    every: f64,
    clock: &dem::Clock,
) -> Result<(RunOutput, Vec<Snapshot>), RunError> {
    if !(every.is_finite() && every > 0.0) {
        return Err(RunError::Lower(format!(
            "the frame interval must be a positive time, not {every} s"
        )));
    }
    run_sampled(spec, req, meshes, threads, clock, Some(every), None)
}

/// How to sample a run for frames every `every` s when the responses need a snapshot every
/// `need` s: (the engine's snapshot interval, every how many-th snapshot is the
/// response's, every how many-th is a frame).
fn sampling(every: f64, need: f64) -> (f64, usize, usize) {
    if every < need {
        let n = (need / every - 1e-9).ceil();
        (need / n, n as usize, 1)
    } else {
        (need, 1, ((every / need).round() as usize).max(1))
    }
}

fn run_sampled(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    threads: usize,
    clock: &dem::Clock,
    frames_every: Option<f64>,
    ckpt: Option<&Checkpoints>,
) -> Result<(RunOutput, Vec<Snapshot>), RunError> {
    let scene = scene(spec, req, meshes)?;
    let need = snapshot_every(&spec.tests[&req.test]);
    let (every, own_stride, frame_stride) = match (frames_every, need) {
        (None, need) => (need, 1, 1),
        (Some(f), None) => (Some(f), 1, 1),
        (Some(f), Some(e)) => {
            let (g, own, frame) = sampling(f, e);
            (Some(g), own, frame)
        }
    };
    if let Some(f) = frames_every {
        let end = scene.run.end_time;
        if end / f > MAX_FRAMES {
            return Err(RunError::Lower(format!(
                "a frame every {f} s over {end} s is {:.0} frames, more than {MAX_FRAMES}: \
                 choose a longer interval",
                end / f
            )));
        }
    }
    let opts = dem::RunOptions {
        threads,
        seed: req.seed,
        snapshot_every: every,
    };
    let test = &spec.tests[&req.test];
    let mut end = lower::end_criteria(test, req)?;
    let mut scene = scene;
    if end.is_active() {
        // The settling of the scene (every particle) gives way to the test's own criteria.
        scene.run.settle = None;
    }
    let started = std::time::Instant::now();
    // A checkpoint to continue from, whole: the end criteria's state and the engine's.
    let mut earlier_wall_s = 0.0;
    let mut resumed = Vec::new();
    let mut restored = None;
    if let Some(bytes) = ckpt.and_then(|c| c.resume.as_deref()) {
        let whole = unpack_checkpoint(bytes).and_then(|(w, r, e, engine)| {
            end.restore(&e).map_err(|e| e.0)?;
            let sim = dem::Simulation::from_checkpoint(&scene, &opts, engine)
                .map_err(|e| e.to_string())?;
            Ok((w, r, sim))
        });
        match (whole, ckpt) {
            (Ok((w, r, sim)), Some(c)) => {
                (c.note)(format!(
                    "continues from its checkpoint at {:.3} s simulated ({w:.0} s of wall time \
                     before)",
                    sim.time()
                ));
                (earlier_wall_s, resumed, restored) = (w, r, Some(sim));
            }
            (Err(why), Some(c)) => {
                (c.note)(format!(
                    "its checkpoint cannot be used ({why}): starting over"
                ));
                end = lower::end_criteria(test, req)?;
            }
            (_, None) => {}
        }
    }
    let mut sim = match restored {
        Some(sim) => sim,
        None => dem::Simulation::new(&scene, &opts)?,
    };
    sim.watch(clock);
    let mut last_saved = std::time::Instant::now();
    let mut check = |sim: &mut dem::Simulation| {
        let stop = end.check(sim);
        if let Some(c) = ckpt.filter(|c| !stop && last_saved.elapsed() >= c.every) {
            let wall = earlier_wall_s + started.elapsed().as_secs_f64();
            if let Err(why) = (c.save)(&checkpoint(wall, &resumed, &end, sim)) {
                (c.note)(format!("its checkpoint could not be kept: {why}"));
            }
            last_saved = std::time::Instant::now();
        }
        stop
    };
    let result = sim.run_until(&mut check)?;
    let ended = match (end.is_active(), scene.run.settle, result.stats.settled) {
        (true, ..) => end.ended(),
        (false, Some(_), true) => Ended::Settled,
        (false, Some(_), false) => Ended::Unsettled,
        (false, None, _) => Ended::EndTime,
    };
    // The snapshots a run without frames would have kept: every `own_stride`-th.
    let own: Vec<&Snapshot> = result
        .snapshots
        .iter()
        .skip(own_stride - 1)
        .step_by(own_stride)
        .collect();
    let measured = responses(spec, req, &result.snapshot, &own)?;
    let frames: Vec<Snapshot> = match frames_every {
        Some(_) => result
            .snapshots
            .into_iter()
            .skip(frame_stride - 1)
            .step_by(frame_stride)
            .collect(),
        None => Vec::new(),
    };
    Ok((
        RunOutput {
            responses: measured.values,
            uncertainties: measured.uncertainties,
            failed: measured.failed,
            particles: result.snapshot.bodies.len(),
            steps: result.stats.steps,
            simulated_s: result.snapshot.time,
            ended,
            in_flight: measured.in_flight,
            removed: end.removed,
            final_snapshot: result.snapshot,
            resumed,
            earlier_wall_s,
        },
        frames,
    ))
}

/// How often a run of `test` must keep an intermediate snapshot, s: discharge rates need
/// snapshots inside their windows.
pub fn snapshot_every(test: &check::Test) -> Option<f64> {
    test.responses
        .values()
        .filter_map(|r| match r {
            Response::DischargeRate { start, end, .. } => Some((end - start) / 20.0),
            _ => None,
        })
        .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.min(b))))
}
