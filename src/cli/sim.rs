//! `calib sim FILE`: run one simulation of a spec's test and print its responses.

use super::Format;
use crate::check;
use crate::run::{self, builtin, liggghts};
use crate::units::{parse_unit, Dim};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The spec
    pub file: PathBuf,
    /// Which test to run (default: the first)
    #[arg(long)]
    pub test: Option<String>,
    /// A condition value, e.g. `drop_height=100mm` (default: each condition's first value)
    #[arg(long = "condition", value_name = "NAME=VALUE")]
    pub conditions: Vec<String>,
    /// A parameter value in the unit of its range (or with a unit: `x8=300mJ/m2`);
    /// parameters not set take their fixed value or their mid-range
    #[arg(long = "set", value_name = "PARAM=VALUE")]
    pub set: Vec<String>,
    /// Run seed (default: the study's seed)
    #[arg(long)]
    pub seed: Option<u64>,
    /// Fidelity preset (default: the study's)
    #[arg(long)]
    pub fidelity: Option<String>,
    /// Worker threads for this run; results are identical for any count
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
    /// Write the final particle state as VTK PolyData (ParaView) into this folder
    #[arg(long, value_name = "DIR")]
    pub dump: Option<PathBuf>,
    #[command(flatten)]
    pub engine: super::BackendArgs,
}

/// `NAME=VALUE[UNIT]` → (name, SI value); a bare number is in `default_unit`.
pub(crate) fn assignment(
    text: &str,
    unit_of: impl Fn(&str) -> Option<(Dim, String)>,
) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}`: expected NAME=VALUE"))?;
    let name = name.trim();
    let (dim, default_unit) = unit_of(name).ok_or_else(|| format!("`{name}`: no such name"))?;
    let value = value.trim();
    let split = value
        .find(|c: char| c.is_ascii_alphabetic() || c == '%')
        .unwrap_or(value.len());
    let (num, unit) = (value[..split].trim(), value[split..].trim());
    let x: f64 = num
        .parse()
        .map_err(|_| format!("`{text}`: `{num}` is not a number"))?;
    let unit = if unit.is_empty() {
        default_unit.as_str()
    } else {
        unit
    };
    let (factor, d) = if unit.is_empty() {
        (1.0, Dim::NONE)
    } else {
        parse_unit(unit).ok_or_else(|| format!("`{text}`: unknown unit `{unit}`"))?
    };
    if d != dim {
        return Err(format!(
            "`{text}`: `{name}` is {}, not {}",
            dim.name(),
            d.name()
        ));
    }
    Ok((name.to_string(), x * factor))
}

/// A response value for people: angles in degrees, lengths in mm, masses in g.
pub fn display(v: f64, dim: Dim) -> String {
    match dim {
        d if d == Dim::ANGLE => format!("{:.2} deg", v.to_degrees()),
        d if d == Dim::LENGTH => format!("{:.2} mm", v * 1e3),
        d if d == Dim::MASS => format!("{:.3} g", v * 1e3),
        d if d == Dim::MASS_RATE => format!("{:.3} g/s", v * 1e3),
        d if d == Dim::DENSITY => format!("{v:.1} kg/m3"),
        d if d == Dim::ENERGY => format!("{v:.4e} J"),
        _ => format!("{v}"),
    }
}

pub fn run(args: &Args) -> ExitCode {
    let spec = match super::run::load(&args.file, &args.engine.check_options()) {
        Ok((s, _)) => s,
        Err(code) => return code,
    };
    let Some(test) = args
        .test
        .clone()
        .or_else(|| spec.tests.keys().next().cloned())
    else {
        eprintln!("error: the spec has no test");
        return ExitCode::from(1);
    };
    let Some(t) = spec.tests.get(&test) else {
        eprintln!(
            "error: unknown test `{test}`; tests: {}",
            spec.tests.keys().cloned().collect::<Vec<_>>().join(", ")
        );
        return ExitCode::from(1);
    };
    let set: Result<Vec<_>, _> = args
        .set
        .iter()
        .map(|s| {
            assignment(s, |n| {
                spec.parameters.get(n).map(|p| (p.dim, p.unit.clone()))
            })
        })
        .collect();
    let at: Result<Vec<_>, _> = args
        .conditions
        .iter()
        .map(|s| assignment(s, |n| t.conditions.get(n).map(|c| (c.dim, String::new()))))
        .collect();
    let (set, at) = match (set, at) {
        (Ok(s), Ok(a)) => (s, a),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let fidelity = args
        .fidelity
        .clone()
        .unwrap_or_else(|| spec.study.fidelity.clone());
    let seed = args.seed.unwrap_or(spec.study.seed);
    let req = match run::request(&spec, &test, &set, &at, seed, &fidelity) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let meshes = match super::run::load_meshes(&spec, &args.file) {
        Ok(m) => m,
        Err(code) => return code,
    };
    let engine = match &t.backend {
        check::Backend::Liggghts(l) => format!("LIGGGHTS, {} process(es)", l.processes),
        _ => format!("{} thread(s)", args.threads.max(1)),
    };
    if !matches!(args.format, Format::Json) {
        eprintln!("running {test} ({fidelity} fidelity, seed {seed}, {engine})…");
    }
    let start = Instant::now();
    let result = match &t.backend {
        check::Backend::Liggghts(l) => liggghts::run(&spec, &req, &meshes, l),
        _ => builtin::run(&spec, &req, &meshes, args.threads.max(1)),
    };
    let out = match result {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: the simulation failed: {e}");
            return ExitCode::from(1);
        }
    };
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.dump {
        let file = dir.join(format!("{test}_final.vtp"));
        if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| {
            write_atomic(
                &file,
                crate::dem::vtk::write_vtp(&out.final_snapshot).as_bytes(),
            )
        }) {
            eprintln!("error: cannot write {}: {e}", file.display());
            return ExitCode::from(2);
        }
    }
    let dims: Vec<Dim> = t.responses.values().map(|r| r.dim()).collect();
    match args.format {
        Format::Json => {
            let display: indexmap::IndexMap<&String, String> = out
                .responses
                .iter()
                .zip(&dims)
                .map(|((n, v), d)| (n, display(*v, *d)))
                .collect();
            let json = serde_json::json!({
                "test": test,
                "responses": out.responses,
                "uncertainties": out.uncertainties,
                "display": display,
                "particles": out.particles,
                "steps": out.steps,
                "simulated_s": out.simulated_s,
                "wall_s": wall_s,
                "seed": seed,
                "fidelity": fidelity,
                "threads": args.threads.max(1),
                "backend": match &t.backend {
                    check::Backend::Liggghts(_) => "liggghts",
                    _ => "builtin",
                },
                "conditions": req.conditions,
                "point": req.point,
            });
            println!(
                "{}",
                serde_json::to_string_pretty(&json).unwrap_or_default()
            );
        }
        Format::Human => {
            println!(
                "test {test}: {} particles, {} steps, {:.3} s simulated in {:.1} s",
                out.particles, out.steps, out.simulated_s, wall_s
            );
            for ((name, v), d) in out.responses.iter().zip(&dims) {
                let unc = out
                    .uncertainties
                    .get(name)
                    .map(|u| format!(" ± {}", display(*u, *d)))
                    .unwrap_or_default();
                println!("  {name} = {}{unc}", display(*v, *d));
            }
        }
    }
    ExitCode::SUCCESS
}

pub use crate::run::store::write_atomic;
