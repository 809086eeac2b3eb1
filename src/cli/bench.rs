//! `calib bench`: the standard pour benchmark of the built-in engine, the same case as
//! `bench/liggghts/in.pour_*` (LIGGGHTS-PUBLIC 3.8) so throughput compares as a ratio.
//!
//! N spheres r = 1 mm, ρ = 2500 kg/m³, E = 5 MPa, ν = 0.3, e = 0.5, μs = 0.5,
//! μr = 0.1 (constant torque), dt = 1e-5 s, skin 1 mm, inserted loose (no overlap) in a
//! vertical cylinder wall on a plate (radius 13.0 / 22.3 / 35.4 mm for 2 000 / 10 000 /
//! 40 000, else scaled as N^(1/3)); the insertion region is the cylinder shrunk by 0.1 mm,
//! from z = 0.1 mm to five cylinder radii. Insertion and the first neighbour build are not
//! timed; the S timed steps are falling and settling.

use super::Format;
use crate::dem::geometry::{Mesh, Plane, Surface, Vec3, WallContact};
use crate::dem::{
    ContactModel, Factory, FactoryItem, Interaction, Kernel, Material, Region, Rolling, RunControl,
    RunOptions, Scene, Shape, Simulation, Template, Timestep, WallSpec,
};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of spheres.
    #[arg(long, default_value_t = 2000)]
    pub particles: usize,
    /// Timed steps (20 000 = 0.2 s, as the LIGGGHTS inputs).
    #[arg(long, default_value_t = 20000)]
    pub steps: u64,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Repeat the whole run this many times and report the median throughput.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Human)]
    pub format: Format,
    /// Neighbour-grid cell size in particle radii.
    #[arg(long, default_value_t = 3.0)]
    pub cell: f64,
    /// Verlet skin in particle radii (LIGGGHTS' input uses 1 mm = 1 radius).
    #[arg(long, default_value_t = 1.0)]
    pub skin: f64,
    /// The case: `pour` (spheres, the LIGGGHTS peer case) or `rods` (the sugarcane straw:
    /// five-sphere rods 5.5 mm x 2 mm, `--particles` spheres, at 20 % of the Rayleigh step).
    #[arg(long, value_enum, default_value_t = Preset::Pour)]
    pub preset: Preset,
    /// The floor as a flat triangle mesh of at least this many triangles over the tube's
    /// square (0: the analytic plane): what a mesh wall costs beside a flat one.
    #[arg(long, default_value_t = 0)]
    pub floor_triangles: usize,
    /// The pair kernel: `best` (AVX lanes where the CPU has AVX, else SSE2 lanes), `avx`,
    /// `sse2` or `scalar` (the reference). All give the same bits.
    #[arg(long, value_enum, default_value_t = KernelArg::Best)]
    pub kernel: KernelArg,
}

/// `--kernel` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelArg {
    Best,
    Avx,
    Sse2,
    Scalar,
}

/// Bench cases.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Pour,
    Rods,
}

/// Inner side of a vertical cylinder of radius `radius` about the local z axis (particles
/// inside), unbounded in z like LIGGGHTS' `zcylinder` primitive of the peer inputs.
#[derive(Debug, Clone, Copy)]
struct Tube {
    radius: f64,
}

impl Surface for Tube {
    fn contacts(&self, c: &Vec3, r: f64, reach: f64, out: &mut Vec<WallContact>) {
        let rho = (c.x * c.x + c.y * c.y).sqrt();
        let overlap = r - (self.radius - rho);
        if overlap > -reach && rho > 0.0 {
            let (ux, uy) = (c.x / rho, c.y / rho);
            out.push(WallContact {
                point: Vec3::new(ux * self.radius, uy * self.radius, c.z),
                normal: Vec3::new(-ux, -uy, 0.0),
                overlap,
                feature: 0,
            });
        }
    }
    fn bounds(&self) -> (Vec3, Vec3) {
        let r = self.radius;
        (
            Vec3::new(-r, -r, f64::NEG_INFINITY),
            Vec3::new(r, r, f64::INFINITY),
        )
    }
}

/// The pour scene for `n` spheres (public for tests and benches).
pub fn pour_scene(n: usize, cell_radii: f64, skin_radii: f64) -> Scene {
    let rcyl = match n {
        2000 => 0.0130,
        10000 => 0.0223,
        40000 => 0.0354,
        _ => 0.0130 * (n as f64 / 2000.0).cbrt(),
    };
    let rp = 1e-3;
    let mat = Material::from_young("glass", 2500.0, 5e6, 0.3);
    let m = mat.density * 4.0 / 3.0 * std::f64::consts::PI * rp * rp * rp;
    let wall = |name: &str, s: Arc<dyn Surface>| WallSpec::fixed(name, s, 0);
    Scene {
        gravity: [0.0, 0.0, -9.81],
        materials: vec![mat],
        interactions: vec![Interaction {
            a: 0,
            b: 0,
            restitution: 0.5,
            static_friction: 0.5,
            rolling_friction: 0.1,
            surface_energy: 0.0,
        }],
        contact: ContactModel {
            rolling: Rolling::ConstantTorque,
            jkr: false,
        },
        templates: vec![Template {
            name: "sphere".into(),
            material: 0,
            shape: Shape::Sphere { radius: rp },
        }],
        walls: vec![
            wall("plate", Arc::new(Plane)),
            wall("cylinder", Arc::new(Tube { radius: rcyl })),
        ],
        factories: vec![Factory {
            region: Region::Cylinder {
                centre: [0.0, 0.0],
                radius: rcyl - 1e-4,
                z_min: 1e-4,
                z_max: 5.0 * rcyl,
            },
            items: vec![FactoryItem {
                template: 0,
                mass: n as f64 * m,
                rate: None,
                classes: Vec::new(),
            }],
            velocity: [0.0; 3],
            random_orientation: false,
            start: 0.0,
            seed: 32452843,
            max_attempts: 10000,
        }],
        particles: vec![],
        run: RunControl {
            timestep: Timestep::Absolute(1e-5),
            end_time: 1.0,
            settle: None,
            cell_size_radii: cell_radii,
            skin_radii,
            ..RunControl::default()
        },
    }
}

/// The rod pour for `n` spheres (n / 5 rods): the straw of `specs/sugarcane_stl.calib`
/// (tail stem: 600 kg/m³, G = 0.5 MPa, ν = 0.4; rods 5.5 mm × 2 mm of five spheres;
/// e = 0.5, μs = 0.45, μr = 0.14 constant torque; 20 % of the Rayleigh step), poured from
/// rest into the same tube-on-a-plate as [`pour_scene`], the tube sized to the rods' volume.
pub fn rods_scene(n: usize, cell_radii: f64, skin_radii: f64) -> Scene {
    let rods = (n / 5).max(1);
    let rcyl = 0.020 * (rods as f64 / 1000.0).cbrt();
    let mut scene = pour_scene(2000, cell_radii, skin_radii);
    let mat = Material {
        name: "tail_stem".into(),
        density: 600.0,
        poisson: 0.4,
        shear_modulus: 0.5e6,
    };
    let shape = Shape::cylinder(5.5e-3, 2e-3, 5);
    let mass = match &shape {
        Shape::Clump { spheres } => crate::dem::shape::clump_props(spheres, mat.density).mass,
        Shape::Sphere { .. } => 0.0,
    };
    scene.materials = vec![mat];
    scene.interactions[0].static_friction = 0.45;
    scene.interactions[0].rolling_friction = 0.14;
    scene.templates = vec![Template {
        name: "rod".into(),
        material: 0,
        shape,
    }];
    scene.walls[1] = WallSpec::fixed("cylinder", Arc::new(Tube { radius: rcyl }), 0);
    scene.factories[0].region = Region::Cylinder {
        centre: [0.0, 0.0],
        radius: rcyl - 1e-4,
        z_min: 1e-4,
        z_max: 5.0 * rcyl,
    };
    scene.factories[0].items[0].mass = rods as f64 * mass;
    scene.factories[0].random_orientation = true;
    scene.run.timestep = Timestep::RayleighFraction(0.2);
    scene
}

/// The square |x|, |y| ≤ `half` at z = 0 as k × k squares of two triangles, 2k² ≥ `n`.
fn flat_mesh(half: f64, n: usize) -> Result<Mesh, String> {
    let k = ((n as f64 / 2.0).sqrt().ceil() as usize).max(1);
    let h = 2.0 * half / k as f64;
    let p = |i: usize, j: usize| Vec3::new(-half + i as f64 * h, -half + j as f64 * h, 0.0);
    let mut tris = Vec::with_capacity(2 * k * k);
    for i in 0..k {
        for j in 0..k {
            tris.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            tris.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    Mesh::from_triangles(tris).map_err(|e| e.to_string())
}

struct One {
    psteps: f64,
    wall_s: f64,
    bed: f64,
    rebuilds: u64,
    particles: usize,
    spheres: usize,
    pairs: (usize, usize, usize),
    /// Wall seconds in (rebuild, pair pass, body pass) over the timed steps.
    passes: [f64; 3],
    kernel: Kernel,
}

fn one(args: &Args) -> Result<One, String> {
    let mut scene = match args.preset {
        Preset::Pour => pour_scene(args.particles, args.cell, args.skin),
        Preset::Rods => rods_scene(args.particles, args.cell, args.skin),
    };
    if args.floor_triangles > 0 {
        let half = scene.walls[1].surface.bounds().1.x * 1.05;
        scene.walls[0] =
            WallSpec::fixed("plate", Arc::new(flat_mesh(half, args.floor_triangles)?), 0);
    }
    let opts = RunOptions {
        threads: args.threads,
        seed: 0,
        snapshot_every: None,
    };
    let mut sim = Simulation::new(&scene, &opts).map_err(|e| e.to_string())?;
    sim.set_kernel(match args.kernel {
        KernelArg::Best | KernelArg::Avx => Kernel::Avx,
        KernelArg::Sse2 => Kernel::Sse2,
        KernelArg::Scalar => Kernel::Scalar,
    });
    let kernel = sim.kernel();
    sim.run_steps(1).map_err(|e| e.to_string())?;
    let r0 = sim.neighbour_rebuilds();
    let p0 = sim.pass_seconds();
    let t0 = Instant::now();
    sim.run_steps(args.steps).map_err(|e| e.to_string())?;
    let wall_s = t0.elapsed().as_secs_f64();
    let snap = sim.snapshot();
    let n = snap.bodies.len();
    let bed = snap.bodies.iter().map(|b| b.position[2]).sum::<f64>() / n.max(1) as f64;
    Ok(One {
        psteps: snap.spheres.len() as f64 * args.steps as f64 / wall_s,
        wall_s,
        bed,
        rebuilds: sim.neighbour_rebuilds() - r0,
        particles: n,
        spheres: snap.spheres.len(),
        pairs: sim.pair_counts(),
        passes: {
            let p1 = sim.pass_seconds();
            [0, 1, 2].map(|k| p1[k] - p0[k])
        },
        kernel,
    })
}

pub fn run(args: &Args) -> ExitCode {
    if args.particles == 0 || args.threads == 0 || args.repeat == 0 {
        eprintln!("error: --particles, --threads and --repeat must be at least 1");
        return ExitCode::from(1);
    }
    let mut runs = Vec::new();
    for _ in 0..args.repeat {
        match one(args) {
            Ok(r) => runs.push(r),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let mut ps: Vec<f64> = runs.iter().map(|r| r.psteps).collect();
    ps.sort_by(f64::total_cmp);
    let median = ps[ps.len() / 2];
    let last = &runs[runs.len() - 1];
    let case = match args.preset {
        Preset::Pour => "pour",
        Preset::Rods => "rods",
    };
    match args.format {
        Format::Human => {
            println!(
                "calib bench: {}, {} spheres in {} particles, {} steps, {} thread(s)",
                case, last.spheres, last.particles, args.steps, args.threads
            );
            println!(
                "particle_steps_per_s  {:.3e}  (median of {})",
                median,
                runs.len()
            );
            println!("wall_s                {:.3}", last.wall_s);
            println!("kernel                {:?}", last.kernel);
            println!(
                "passes_s              rebuild {:.3}  pairs {:.3}  bodies {:.3}",
                last.passes[0], last.passes[1], last.passes[2]
            );
            if args.floor_triangles > 0 {
                println!(
                    "floor                 mesh of >= {} triangles",
                    args.floor_triangles
                );
            }
            println!("mean_bed_height_mm    {:.3}", last.bed * 1e3);
            println!("neighbour_rebuilds    {}", last.rebuilds);
            println!("pairs_listed          {}", last.pairs.0);
            println!("contacts              {}", last.pairs.1);
            println!("cross_block_pairs     {}", last.pairs.2);
        }
        Format::Json => {
            let v = serde_json::json!({
                "case": case,
                "spheres": last.spheres,
                "floor_triangles": args.floor_triangles,
                "particles": last.particles,
                "steps": args.steps,
                "threads": args.threads,
                "particle_steps_per_s": median,
                "all_particle_steps_per_s": ps,
                "wall_s": last.wall_s,
                "kernel": format!("{:?}", last.kernel).to_lowercase(),
                "passes_s": {
                    "rebuild": last.passes[0],
                    "pairs": last.passes[1],
                    "bodies": last.passes[2],
                },
                "mean_bed_height_m": last.bed,
                "neighbour_rebuilds": last.rebuilds,
                "pairs_listed": last.pairs.0,
                "contacts": last.pairs.1,
                "cross_block_pairs": last.pairs.2,
            });
            println!("{v}");
        }
    }
    ExitCode::SUCCESS
}
