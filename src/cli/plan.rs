//! `calib plan FILE`: the campaign's stages, runs per stage, the size of each simulation,
//! and an estimate of the cost on this machine.

use super::run::load;
use super::Format;
use crate::dem::{self, geometry::Plane};
use crate::plan::{self, RunCount};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    pub file: PathBuf,
    /// Fidelity preset (default: the study's)
    #[arg(long)]
    pub fidelity: Option<String>,
    /// Simulations run at once, for the wall-time estimate (default: all cores)
    #[arg(long)]
    pub jobs: Option<usize>,
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

/// Sphere-steps per second of the engine on this machine: a 10 × 10 × 10 block of touching
/// spheres (every one in contact) on a plane, 400 steps.
fn measure_throughput() -> Option<f64> {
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
    }
}

pub fn run(args: &Args) -> ExitCode {
    let (spec, _) = match load(&args.file, &Default::default()) {
        Ok(s) => s,
        Err(c) => return c,
    };
    let fidelity = args
        .fidelity
        .clone()
        .unwrap_or_else(|| spec.study.fidelity.clone());
    if !spec.fidelities.contains_key(&fidelity) {
        eprintln!("error: unknown fidelity `{fidelity}`");
        return ExitCode::from(1);
    }
    let s = plan::summary(&spec, &fidelity);
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let builtin = spec
        .tests
        .values()
        .any(|t| t.backend == crate::check::Backend::Builtin);
    let throughput = if builtin { measure_throughput() } else { None };
    // Upper bound on points: a stage decided later counts at its bound.
    let points: usize = s
        .stages
        .iter()
        .map(|st| match &st.points {
            RunCount::Known(n) => *n,
            RunCount::DecidedBy { at_most, .. } => at_most.unwrap_or(0),
        })
        .sum();
    let sphere_steps: f64 = s
        .tests
        .iter()
        .map(|t| t.spheres as f64 * t.steps as f64)
        .sum();
    let total = sphere_steps * points as f64;
    let wall = throughput.map(|tp| total / tp / jobs.min(points.max(1)) as f64);
    match args.format {
        Format::Json => {
            let j = serde_json::json!({
                "plan": s,
                "points_at_most": points,
                "sphere_steps_at_most": total,
                "throughput_sphere_steps_per_s": throughput,
                "jobs": jobs,
                "wall_s_at_most": wall,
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
            match (throughput, wall) {
                (Some(tp), Some(w)) => println!(
                    "  at most {points} design points, {total:.3e} sphere-steps; this machine: {tp:.3e} sphere-steps/s per job, {jobs} jobs → at most {:.1} h ({:.0} min)",
                    w / 3600.0,
                    w / 60.0
                ),
                _ => println!("  at most {points} design points (recorded or external backends: no simulation cost)"),
            }
        }
    }
    ExitCode::SUCCESS
}
