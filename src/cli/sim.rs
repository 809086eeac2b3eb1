//! `calib sim FILE`: run one simulation of a spec's test and print its responses.

use super::Format;
use crate::check;
use crate::dem::end::Ended;
use crate::run::{self, builtin, liggghts};
use crate::units::{parse_unit, Dim};
use indexmap::IndexMap;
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
    /// A condition value, e.g. `drop_height=100mm`: any value of the condition's dimension,
    /// a bare number in the unit of its declared values (default: each condition's first
    /// value)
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
    /// Write the particles as VTK PolyData (ParaView) into this folder: `TEST_0000.vtp`,
    /// … every `--dump-every`, `TEST_final.vtp`, and `TEST.pvd` listing them with their
    /// simulated times (open the `.pvd` in ParaView)
    #[arg(long, value_name = "DIR")]
    pub dump: Option<PathBuf>,
    /// Simulated time between dumped frames, e.g. `0.02` or `20ms` (seconds without a
    /// unit). With a discharge-rate response the frames share its sampling times: the
    /// interval becomes the nearest whole multiple of the response's, or a whole fraction
    #[arg(long, value_name = "TIME", default_value = "0.05", value_parser = interval, requires = "dump")]
    pub dump_every: f64,
    /// Draw the final pile of each repose-angle response as an SVG: the spheres seen
    /// from the side coloured by height, the mean radial profile, the fitted flank and
    /// the angle (a second response's pile goes to FILE_<response>.svg)
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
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
    let x = quantity(value, dim, &default_unit).map_err(|e| format!("`{text}`: {e}"))?;
    Ok((name.to_string(), x))
}

/// `--condition NAME=VALUE[UNIT]` → (name, SI value): any value of the condition's
/// dimension, a bare number in the unit of its declared values. A refusal names the
/// condition's dimension and its declared values in their unit; a value that is not
/// declared is taken, with a note on stderr.
fn condition(text: &str, test: &str, t: &check::Test) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}`: expected NAME=VALUE"))?;
    let name = name.trim();
    let Some(c) = t.conditions.get(name) else {
        let names: Vec<&str> = t.conditions.keys().map(String::as_str).collect();
        return Err(if names.is_empty() {
            format!("`{name}`: test `{test}` has no conditions")
        } else {
            format!(
                "`{name}`: no such condition; conditions of `{test}`: {}",
                names.join(", ")
            )
        });
    };
    let factor = parse_unit(&c.unit).map_or(1.0, |(f, _)| f);
    let declared = c
        .values
        .iter()
        .map(|v| {
            let x = crate::report::short(v / factor);
            if c.unit.is_empty() {
                x
            } else {
                format!("{x} {}", c.unit)
            }
        })
        .collect::<Vec<_>>()
        .join(", ");
    let x = quantity(value, c.dim, &c.unit).map_err(|e| {
        format!(
            "`{text}`: {e} (`{name}` is {}; declared values: {declared})",
            c.dim.name()
        )
    })?;
    if !x.is_finite() {
        return Err(format!("`{text}`: not a finite value"));
    }
    if !c
        .values
        .iter()
        .any(|v| (v - x).abs() <= 1e-9 * v.abs().max(1e-300))
    {
        eprintln!(
            "note: {name} = {} is not one of its declared values ({declared}): this run lies outside the design",
            value.trim()
        );
    }
    Ok((name.to_string(), x))
}

/// `VALUE[UNIT]` of dimension `dim` → SI value; a bare number is in `default_unit`.
fn quantity(value: &str, dim: Dim, default_unit: &str) -> Result<f64, String> {
    let value = value.trim();
    let split = value
        .find(|c: char| c.is_ascii_alphabetic() || c == '%')
        .unwrap_or(value.len());
    let (num, unit) = (value[..split].trim(), value[split..].trim());
    let x: f64 = num
        .parse()
        .map_err(|_| format!("`{num}` is not a number"))?;
    let unit = if unit.is_empty() { default_unit } else { unit };
    let (factor, d) = if unit.is_empty() {
        (1.0, Dim::NONE)
    } else {
        parse_unit(unit).ok_or_else(|| format!("unknown unit `{unit}`"))?
    };
    if d != dim {
        return Err(format!("expected {}, not {}", dim.name(), d.name()));
    }
    Ok(x * factor)
}

/// `--dump-every`: a positive time, seconds unless a unit says otherwise.
fn interval(text: &str) -> Result<f64, String> {
    match quantity(text, Dim::TIME, "s")? {
        x if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err("the interval must be a positive time".into()),
    }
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

/// Prints the simulated time every 10 s of wall time until `done`.
fn ticker(clock: &crate::dem::Clock, done: &std::sync::atomic::AtomicBool, start: Instant) {
    let tick = std::time::Duration::from_millis(200);
    let mut next = 10.0;
    while !done.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(tick);
        let wall = start.elapsed().as_secs_f64();
        if wall >= next {
            eprintln!("  {:.3} s simulated, {wall:.0} s wall", clock.get());
            next += 10.0;
        }
    }
}

pub fn run(args: &Args) -> ExitCode {
    let mut spec = match super::files::load(&args.file, &args.engine.check_options()) {
        Ok((s, _)) => s,
        Err(code) => return code,
    };
    let meshes = match super::files::load_meshes(&mut spec, &args.file) {
        Ok(m) => m,
        Err(code) => return code,
    };
    let spec = spec;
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
        .map(|s| condition(s, &test, t))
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
    let engine = match &t.backend {
        check::Backend::Liggghts(l) => format!("LIGGGHTS, {} process(es)", l.processes),
        _ => format!("{} thread(s)", args.threads.max(1)),
    };
    if !matches!(args.format, Format::Json) {
        eprintln!("running {test} ({fidelity} fidelity, seed {seed}, {engine})…");
    }
    let start = Instant::now();
    let clock = crate::dem::Clock::default();
    let done = std::sync::atomic::AtomicBool::new(false);
    let threads = args.threads.max(1);
    let result = std::thread::scope(|scope| {
        // A long run says how far it has got: every 10 s of wall time, on stderr.
        if !matches!(args.format, Format::Json) && !matches!(t.backend, check::Backend::Liggghts(_))
        {
            scope.spawn(|| ticker(&clock, &done, start));
        }
        let result = match &t.backend {
            check::Backend::Liggghts(l) => {
                liggghts::run(&spec, &req, &meshes, l).map(|out| (out, Vec::new()))
            }
            _ if args.dump.is_some() => {
                builtin::run_frames(&spec, &req, &meshes, threads, args.dump_every, &clock)
            }
            _ => builtin::run_watched(&spec, &req, &meshes, threads, &clock)
                .map(|out| (out, Vec::new())),
        };
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        result
    });
    let (out, frames) = match result {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: the simulation failed: {e}");
            return ExitCode::from(1);
        }
    };
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.dump {
        if matches!(t.backend, check::Backend::Liggghts(_)) {
            eprintln!("note: with LIGGGHTS, --dump writes the final state only");
        }
        match dump(dir, &test, &frames, &out.final_snapshot) {
            Ok(n) if !matches!(args.format, Format::Json) => eprintln!(
                "wrote {n} VTK file(s) and {} (open it in ParaView)",
                dir.join(format!("{test}.pvd")).display()
            ),
            Ok(_) => {}
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if let Some(file) = &args.plot {
        if let Err(e) = plot_piles(file, &spec, &req, &test, &out.final_snapshot) {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    }
    let dims: IndexMap<&String, Dim> = t.responses.iter().map(|(n, r)| (n, r.dim())).collect();
    match args.format {
        Format::Json => {
            let display: IndexMap<&String, String> = out
                .responses
                .iter()
                .filter_map(|(n, v)| dims.get(n).map(|d| (n, display(*v, *d))))
                .collect();
            let json = serde_json::json!({
                "test": test,
                "responses": out.responses,
                "uncertainties": out.uncertainties,
                "display": display,
                "failed": out.failed,
                "particles": out.particles,
                "steps": out.steps,
                "simulated_s": out.simulated_s,
                "ended": out.ended,
                "in_flight": out.in_flight,
                "removed": out.removed,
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
            let ended = match out.ended {
                Ended::Settled => ", settled",
                Ended::Converged => ", converged",
                Ended::Unsettled => ", UNSETTLED at its maximum time",
                Ended::EndTime => "",
            };
            println!(
                "test {test}: {} particles, {} steps, {:.3} s simulated in {:.1} s{ended}",
                out.particles, out.steps, out.simulated_s, wall_s
            );
            for (name, r) in &t.responses {
                let d = r.dim();
                match (out.responses.get(name), out.failed.get(name)) {
                    (Some(v), _) => {
                        let unc = out
                            .uncertainties
                            .get(name)
                            .map(|u| format!(" ± {}", display(*u, d)))
                            .unwrap_or_default();
                        println!("  {name} = {}{unc}", display(*v, d));
                    }
                    (None, Some(why)) => println!("  {name}: failed: {why}"),
                    (None, None) => {}
                }
            }
            if out.in_flight > 0 {
                println!(
                    "  {} particle(s) still in flight (faster than {} m/s, touching nothing) left out of the responses",
                    out.in_flight,
                    crate::dem::response::FLIGHT_SPEED
                );
            }
            if out.removed > 0 {
                println!("  {} particle(s) removed by the sink", out.removed);
            }
        }
    }
    if out.ended == Ended::Unsettled && !matches!(args.format, Format::Json) {
        eprintln!(
            "warning: the run reached its maximum time ({:.3} s) before settling: its responses may still be moving",
            out.simulated_s
        );
    }
    if out.failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        if !matches!(args.format, Format::Json) {
            eprintln!(
                "error: {} of {} response(s) could not be measured",
                out.failed.len(),
                t.responses.len()
            );
        }
        ExitCode::from(1)
    }
}

/// Kept for the commands that still import it from here (cli/compare.rs, cli/diagnose.rs).
pub use super::files::write_atomic;

/// Writes `frames` and the final state `last` of test `test` into `dir` as
/// `TEST_0000.vtp`, … and `TEST_final.vtp`, then `TEST.pvd`, the ParaView collection of
/// them in time order (a frame at the final time is not written twice). Returns how many
/// `.vtp` files it wrote.
fn dump(
    dir: &std::path::Path,
    test: &str,
    frames: &[crate::dem::snapshot::Snapshot],
    last: &crate::dem::snapshot::Snapshot,
) -> Result<usize, String> {
    let frames = match frames.last() {
        Some(f) if f.time >= last.time => &frames[..frames.len() - 1],
        _ => frames,
    };
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let mut listed = Vec::with_capacity(frames.len() + 1);
    let named = frames
        .iter()
        .enumerate()
        .map(|(i, f)| (format!("{test}_{i:04}.vtp"), f))
        .chain(std::iter::once((format!("{test}_final.vtp"), last)));
    for (name, snap) in named {
        let file = dir.join(&name);
        write_atomic(&file, crate::dem::vtk::write_vtp(snap).as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", file.display()))?;
        listed.push((snap.time, name));
    }
    let file = dir.join(format!("{test}.pvd"));
    write_atomic(&file, collection(&listed).as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", file.display()))?;
    Ok(listed.len())
}

/// A ParaView data collection (`.pvd`): one `DataSet` per `(time, file)`, its `timestep`
/// the simulated time in seconds, so ParaView plays the files at their times. The names
/// come from test names, which are identifiers: nothing in them needs XML escaping.
fn collection(files: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" \
         byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, file) in files {
        s.push_str(&format!(
            "    <DataSet timestep=\"{t}\" group=\"\" part=\"0\" file=\"{file}\"/>\n"
        ));
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    s
}

/// `--plot FILE.svg`: the pile of each repose-angle response of the run, measured as the
/// response measures it.
fn plot_piles(
    file: &std::path::Path,
    spec: &crate::check::Spec,
    req: &crate::run::RunRequest,
    test: &str,
    snap: &crate::dem::snapshot::Snapshot,
) -> Result<(), String> {
    let settings = builtin::repose_settings(spec, req);
    if settings.is_empty() {
        return Err(format!(
            "--plot draws piles, and test `{test}` has no repose_angle response"
        ));
    }
    for (k, (name, opts)) in settings.iter().enumerate() {
        let path = if k == 0 {
            file.to_path_buf()
        } else {
            let stem = file
                .file_stem()
                .map_or("pile".into(), |s| s.to_string_lossy().to_string());
            file.with_file_name(format!("{stem}_{name}.svg"))
        };
        let a = crate::dem::response::repose_angle(snap, opts)
            .map_err(|e| format!("{test}.{name}: no pile to draw: {e}"))?;
        let svg = crate::report::pile::pile_svg(snap, opts, &a, &format!("{test}.{name}"))
            .map_err(|e| format!("{test}.{name}: {e}"))?;
        write_atomic(&path, svg.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        eprintln!("wrote the pile of {test}.{name} to {}", path.display());
    }
    Ok(())
}
