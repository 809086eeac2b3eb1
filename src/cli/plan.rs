//! `calib plan FILE`: the campaign's stages, runs per stage, the size of each simulation,
//! and an estimate of the cost on this machine.

use super::files::{load, write_atomic};
use super::Format;
use crate::dem::{self, geometry::Plane};
use crate::plan::{self, RunCount};
use crate::run::store::ENGINE_VERSION;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    // The spec, its fidelity, the simulations at once (for the wall-time estimate) and
    // the store (which also keeps the engine's measured throughput).
    #[command(flatten)]
    pub campaign: super::CampaignArgs,
    /// Measure the engine's throughput again instead of using the stored measurement
    #[arg(long)]
    pub remeasure: bool,
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

/// Sphere-steps per second of the engine on this machine: a 10 × 10 × 10 block of touching
/// spheres (every one in contact) on a plane, 400 steps.
fn measure_once() -> Option<f64> {
    let r = 1e-3;
    let mut particles = Vec::new();
    for i in 0..1000 {
        let (x, y, z) = ((i % 10) as f64, ((i / 10) % 10) as f64, (i / 100) as f64);
        particles.push(dem::PlacedParticle {
            template: 0,
            position: [x * 1.99 * r, y * 1.99 * r, r * 0.995 + z * 1.99 * r],
            orientation: nalgebra::UnitQuaternion::identity(),
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
        });
    }
    let dt = 1e-5;
    let scene = dem::Scene {
        materials: vec![dem::Material::from_young("m", 2500.0, 5e6, 0.3)],
        interactions: vec![dem::Interaction {
            a: 0,
            b: 0,
            restitution: 0.5,
            static_friction: 0.5,
            rolling_friction: 0.1,
            surface_energy: 0.0,
        }],
        contact: dem::ContactModel {
            rolling: dem::Rolling::ConstantTorque,
            jkr: false,
        },
        templates: vec![dem::Template {
            name: "s".into(),
            material: 0,
            shape: dem::Shape::Sphere { radius: r },
        }],
        walls: vec![dem::WallSpec {
            name: "floor".into(),
            surface: Arc::new(Plane),
            position: [0.0; 3],
            orientation: nalgebra::UnitQuaternion::identity(),
            motion: None,
            material: 0,
        }],
        particles,
        run: dem::RunControl {
            timestep: dem::Timestep::Absolute(dt),
            end_time: 400.0 * dt,
            ..dem::RunControl::default()
        },
        ..dem::Scene::default()
    };
    let start = Instant::now();
    let out = dem::simulate(
        &scene,
        &dem::RunOptions {
            threads: 1,
            seed: 1,
            snapshot_every: None,
        },
    )
    .ok()?;
    let secs = start.elapsed().as_secs_f64();
    Some(out.stats.steps as f64 * 1000.0 / secs)
}

/// Repeats of the throughput measurement (after one untimed warm-up).
const REPEATS: usize = 5;

/// The engine's throughput on this machine: sphere-steps/s of each repeat, with the
/// machine and engine it was measured for.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Throughput {
    machine: String,
    engine: String,
    samples: Vec<f64>,
}

impl Throughput {
    fn sorted(&self) -> Vec<f64> {
        let mut v = self.samples.clone();
        v.sort_by(f64::total_cmp);
        v
    }
    fn median(&self) -> f64 {
        let v = self.sorted();
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            (v[n / 2 - 1] + v[n / 2]) / 2.0
        }
    }
    fn range(&self) -> [f64; 2] {
        let v = self.sorted();
        [v[0], v[v.len() - 1]]
    }
}

/// This machine, as far as the throughput goes: host name, CPU model, cores.
fn machine() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown host".into());
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{host}, {cpu}, {cores} cores")
}

/// The stored measurement for this machine and engine, else a new one (kept in
/// `<store>/throughput.json`, one entry per machine and engine); and whether it was
/// stored.
fn throughput(store: &std::path::Path, remeasure: bool) -> Option<(Throughput, bool)> {
    let path = store.join("throughput.json");
    let (m, e) = (machine(), ENGINE_VERSION.to_string());
    let mut known: Vec<Throughput> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    if !remeasure {
        if let Some(t) = known
            .iter()
            .find(|t| t.machine == m && t.engine == e && !t.samples.is_empty())
        {
            return Some((t.clone(), true));
        }
    }
    measure_once()?;
    let samples = (0..REPEATS)
        .map(|_| measure_once())
        .collect::<Option<Vec<f64>>>()?;
    let t = Throughput {
        machine: m,
        engine: e,
        samples,
    };
    known.retain(|k| !(k.machine == t.machine && k.engine == t.engine));
    known.push(t.clone());
    // Best effort: a store that cannot be written only costs a measurement next time.
    if std::fs::create_dir_all(store).is_ok() {
        if let Ok(text) = serde_json::to_string_pretty(&known) {
            if let Err(err) = write_atomic(&path, text.as_bytes()) {
                eprintln!(
                    "warning: cannot keep the throughput in {}: {err}",
                    path.display()
                );
            }
        }
    }
    Some((t, false))
}

fn count(c: &RunCount) -> String {
    match c {
        RunCount::Known(n) => n.to_string(),
        RunCount::DecidedBy {
            stage,
            at_most: Some(m),
        } => format!("decided by stage {stage} (at most {m})"),
        RunCount::DecidedBy {
            stage,
            at_most: None,
        } => format!("decided by stage {stage}"),
        RunCount::Adaptive { at_most } => format!("adaptive, at most {at_most}"),
    }
}

pub fn run(args: &Args) -> ExitCode {
    let (spec, _) = match load(&args.campaign.file, &Default::default()) {
        Ok(s) => s,
        Err(c) => return c,
    };
    let fidelity = match args.campaign.fidelity_of(&spec) {
        Ok(f) => f,
        Err(c) => return c,
    };
    let s = plan::summary(&spec, &fidelity);
    let jobs = args
        .campaign
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let builtin = spec
        .tests
        .values()
        .any(|t| t.backend == crate::check::Backend::Builtin);
    let store = args.campaign.store.clone().unwrap_or_else(|| {
        args.campaign
            .file
            .parent()
            .map_or_else(|| PathBuf::from("."), |d| d.to_path_buf())
            .join(".calib")
    });
    let measured = if builtin {
        throughput(&store, args.remeasure)
    } else {
        None
    };
    // Upper bound on points: a stage decided later counts at its bound.
    let points: usize = s
        .stages
        .iter()
        .map(|st| match &st.points {
            RunCount::Known(n) => *n,
            RunCount::DecidedBy { at_most, .. } => at_most.unwrap_or(0),
            RunCount::Adaptive { at_most } => *at_most,
        })
        .sum();
    let sphere_steps: f64 = s
        .tests
        .iter()
        .map(|t| t.spheres as f64 * t.steps as f64)
        .sum();
    let total = sphere_steps * points as f64;
    let per_job = jobs.min(points.max(1)) as f64;
    let throughput = measured.as_ref().map(|(t, _)| t.median());
    let wall = throughput.map(|tp| total / tp / per_job);
    // The slowest and the fastest repeat bound the estimate.
    let wall_range = measured.as_ref().map(|(t, _)| {
        let [lo, hi] = t.range();
        [total / hi / per_job, total / lo / per_job]
    });
    match args.format {
        Format::Json => {
            let j = serde_json::json!({
                "plan": s,
                "points_at_most": points,
                "sphere_steps_at_most": total,
                "throughput_sphere_steps_per_s": throughput,
                "throughput_range": measured.as_ref().map(|(t, _)| t.range()),
                "throughput_samples": measured.as_ref().map(|(t, _)| t.samples.clone()),
                "throughput_machine": measured.as_ref().map(|(t, _)| t.machine.clone()),
                "throughput_stored": measured.as_ref().map(|(_, c)| *c),
                "jobs": jobs,
                "wall_s_at_most": wall,
                "wall_s_at_most_range": wall_range,
            });
            println!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
        }
        Format::Human => {
            println!(
                "{} — {} fidelity; objectives: {}",
                spec.study.name,
                fidelity,
                s.objectives.join(", ")
            );
            for (i, st) in s.stages.iter().enumerate() {
                println!(
                    "  {}. {:<9} {:<44} points: {}",
                    i + 1,
                    st.stage,
                    st.what,
                    count(&st.points)
                );
            }
            for t in &s.tests {
                println!(
                    "  test {}: {} particles ({} spheres), at most {} steps of {:.3e} s",
                    t.test, t.particles, t.spheres, t.steps, t.timestep_s
                );
                for (particle, r, n) in &t.size_classes {
                    println!("    {particle} radius {:.4} mm: {n} particles", r * 1e3);
                }
            }
            match (&measured, wall, wall_range) {
                (Some((t, stored)), Some(w), Some([w_lo, w_hi])) => {
                    let [lo, hi] = t.range();
                    println!(
                        "  at most {points} design points, {total:.3e} sphere-steps; {jobs} jobs → at most {:.1} h ({:.0} min; {:.0} to {:.0} min over the repeats)",
                        w / 3600.0,
                        w / 60.0,
                        w_lo / 60.0,
                        w_hi / 60.0
                    );
                    println!(
                        "  throughput {:.3e} sphere-steps/s per job: median of {} repeats ({lo:.3e} to {hi:.3e}) of a 1000-sphere block, {} for {} ({}){}",
                        t.median(),
                        t.samples.len(),
                        if *stored { "measured earlier" } else { "measured now" },
                        t.engine,
                        t.machine,
                        if *stored {
                            "; --remeasure to measure again (e.g. when the machine's load has changed)"
                        } else {
                            ""
                        }
                    );
                }
                _ => println!("  at most {points} design points (recorded or external backends: no simulation cost)"),
            }
            in_the_store(&store);
        }
    }
    ExitCode::SUCCESS
}

/// What the store holds already: its records, and its runs in progress (checkpoints) with
/// how far each has got.
fn in_the_store(root: &std::path::Path) {
    use crate::run::store::{DirStore, Store};
    let store = DirStore {
        root: root.to_path_buf(),
    };
    let (records, partial) = store.contents();
    if records == 0 && partial.is_empty() {
        return;
    }
    println!(
        "  store {}: {records} run record(s) (of this campaign or others); {} run(s) in progress",
        root.display(),
        partial.len()
    );
    for hash in partial {
        let short = &hash[..hash.len().min(12)];
        match store
            .partial(&hash)
            .and_then(|b| crate::run::builtin::checkpoint_progress(&b))
        {
            Some((t, wall, earlier)) => println!(
                "    run {short}: checkpointed at {t:.3} s simulated, {wall:.0} s of wall time \
                 ({earlier} earlier continuation(s)); `calib run` continues it"
            ),
            None => println!(
                "    run {short}: a checkpoint that cannot be used (damaged or of another calib)"
            ),
        }
    }
}
