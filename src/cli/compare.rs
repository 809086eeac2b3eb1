//! `calib compare FILE`: the calibrated model at every measured condition against the
//! measurements; also the setup shared with `calib diagnose` (point, store, simulations,
//! history).

use super::check::DiskFiles;
use super::run::{git_commit, hold_store, load, load_meshes};
use super::sim::{assignment, display, write_atomic};
use super::Format;
use crate::check::Spec;
use crate::diagnose::compare::Comparison;
use crate::diagnose::history::Entry;
use crate::diagnose::{self, plot, recalibrate, Sim};
use crate::run::execute::Event;
use crate::run::store::DirStore;
use indexmap::IndexMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Options shared by compare and diagnose.
#[derive(clap::Args, Debug)]
pub struct Common {
    /// The spec
    pub file: PathBuf,
    /// A parameter value (unit of its range, or with a unit); wins over --from
    #[arg(long = "set", value_name = "PARAM=VALUE")]
    pub set: Vec<String>,
    /// Take free parameters from a campaign's report.json (its optimise stage's best solution)
    #[arg(long, value_name = "REPORT")]
    pub from: Option<PathBuf>,
    /// Replicate seeds per measured condition
    #[arg(long, default_value_t = 3)]
    pub replicates: usize,
    /// Replicates a failing condition may grow to (doubling; default 4 × --replicates)
    #[arg(long, value_name = "R")]
    pub max_replicates: Option<usize>,
    /// Fidelity preset (default: the study's)
    #[arg(long)]
    pub fidelity: Option<String>,
    /// Simulations at once (default: all cores)
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The result store (default: .calib/ beside the spec)
    #[arg(long)]
    pub store: Option<PathBuf>,
    /// Where the SVG plot goes (default: out/<spec name>/)
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
    /// No progress on stderr
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub common: Common,
    /// Re-calibrate the free parameters against all measurements first (scan, then Levenberg–Marquardt)
    #[arg(long)]
    pub fit: bool,
    /// The search of --fit: the calibrator (gp) or scan + Levenberg–Marquardt (lm)
    #[arg(long, value_enum, default_value_t)]
    pub search: recalibrate::Method,
    /// Levenberg–Marquardt iterations of --fit --search lm (at most; it stops when χ² stops falling)
    #[arg(long, default_value_t = 8)]
    pub iterations: usize,
}

/// Everything a comparison needs, loaded.
pub struct Setup {
    pub spec: Spec,
    pub source: String,
    pub meshes: crate::run::builtin::Meshes,
    pub store: DirStore,
    pub point: IndexMap<String, f64>,
    pub fidelity: String,
    pub jobs: usize,
    pub out: PathBuf,
    pub dir: PathBuf,
    /// The store's lock, held while runs may be computed (as `calib run` does).
    pub lock: Option<crate::run::store::StoreLock>,
}

pub fn err_exit(msg: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(code)
}

/// The optimum of a report.json: `stages[kind = optimise].solutions[0].factors`, in the
/// units of each parameter's range.
fn from_report(spec: &Spec, path: &Path) -> Result<Vec<(String, f64)>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: not JSON: {e}", path.display()))?;
    let factors = v["stages"]
        .as_array()
        .and_then(|st| {
            st.iter()
                .rev()
                .find(|s| s["kind"] == "optimise")
                .and_then(|s| s["solutions"].get(0))
                .and_then(|s| s["factors"].as_object())
        })
        .ok_or_else(|| format!("{}: no optimise stage with a solution", path.display()))?;
    let mut out = Vec::new();
    for (name, x) in factors {
        let x = x
            .as_f64()
            .ok_or_else(|| format!("{}: factor `{name}` is not a number", path.display()))?;
        if !spec.parameters.contains_key(name) {
            return Err(format!(
                "{}: factor `{name}` is not a parameter of this spec",
                path.display()
            ));
        }
        let (_, f) = crate::plan::parameter_unit(spec, name);
        out.push((name.clone(), x * f));
    }
    Ok(out)
}

pub fn setup(c: &Common) -> Result<Setup, ExitCode> {
    let (mut spec, source) = load(&c.file, &crate::check::Options::default())?;
    let meshes = load_meshes(&mut spec, &c.file)?;
    if spec.measurements.is_empty() {
        return Err(err_exit(
            "the spec has no measurements: add `measure TEST.RESPONSE = VALUE ± SD` lines",
            1,
        ));
    }
    if c.replicates == 0 {
        return Err(err_exit("--replicates must be at least 1", 1));
    }
    let fidelity = c
        .fidelity
        .clone()
        .unwrap_or_else(|| spec.study.fidelity.clone());
    if !spec.fidelities.contains_key(&fidelity) {
        return Err(err_exit(format!("unknown fidelity `{fidelity}`"), 1));
    }
    let mut point = crate::run::default_point(&spec);
    if let Some(r) = &c.from {
        for (k, v) in from_report(&spec, r).map_err(|e| err_exit(e, 1))? {
            point.insert(k, v);
        }
    }
    for s in &c.set {
        let (k, v) = assignment(s, |n| {
            spec.parameters.get(n).map(|p| (p.dim, p.unit.clone()))
        })
        .map_err(|e| err_exit(e, 1))?;
        let p = &spec.parameters[&k];
        if !(p.low..=p.high).contains(&v) {
            return Err(err_exit(
                format!("`{s}` lies outside the range of `{k}`"),
                1,
            ));
        }
        point.insert(k, v);
    }
    let dir = DiskFiles::beside(&c.file).root;
    let stem = c
        .file
        .file_stem()
        .map_or("spec".to_string(), |s| s.to_string_lossy().to_string());
    let root = c.store.clone().unwrap_or_else(|| dir.join(".calib"));
    let lock = hold_store(&root)?;
    Ok(Setup {
        store: DirStore { root },
        lock,
        out: c
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&stem)),
        jobs: c
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        spec,
        source,
        meshes,
        point,
        fidelity,
        dir,
    })
}

/// Progress lines on stderr.
pub fn sim<'a>(s: &'a Setup, c: &Common, progress: &'a (dyn Fn(Event) + Sync)) -> Sim<'a> {
    Sim {
        store: &s.store,
        meshes: &s.meshes,
        workers: s.jobs,
        fidelity: s.fidelity.clone(),
        replicates: c.replicates,
        max_replicates: c.max_replicates.unwrap_or(4 * c.replicates),
        progress,
        computed: Default::default(),
    }
}

/// Append the misfit to `<store>/history.jsonl`: one write of one line, then fsync.
pub fn record(s: &Setup, c: &Comparison, kind: &str, file: &Path) -> Result<(), String> {
    let hash = crate::diagnose::history::spec_hash(
        &s.source,
        &DiskFiles {
            root: s.dir.clone(),
        },
    );
    let time = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let git = git_commit(if s.dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        &s.dir
    });
    let entry = Entry::of(c, kind, &file.display().to_string(), &hash, git, time);
    let mut line = serde_json::to_string(&entry).map_err(|e| e.to_string())?;
    line.push('\n');
    std::fs::create_dir_all(&s.store.root)
        .map_err(|e| format!("cannot create {}: {e}", s.store.root.display()))?;
    let path = s.store.root.join("history.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    f.write_all(line.as_bytes())
        .and_then(|_| f.sync_all())
        .map_err(|e| format!("cannot append to {}: {e}", path.display()))
}

/// (factor, unit) to display a response.
pub fn response_unit(spec: &Spec, test: &str, response: &str) -> (f64, String) {
    let dim = spec
        .tests
        .get(test)
        .and_then(|t| t.responses.get(response))
        .map(|r| r.dim());
    let Some(dim) = dim else {
        return (1.0, String::new());
    };
    let (unit, f) = crate::plan::analysis_unit(dim);
    (1.0 / f, unit.to_string())
}

/// Every `point` object of a JSON output (parameter → SI value) rewritten as parameter →
/// `{"value": in the unit of its range, "unit": …, "si": …}`, the unit of `spec`'s
/// parameter; a diagnosis's candidates use their own spec (their new parameter).
pub fn json_with_units(spec: &Spec, v: &mut serde_json::Value) {
    fn convert(spec: &Spec, p: &mut serde_json::Value) {
        let Some(obj) = p.as_object_mut() else { return };
        for (k, x) in obj.iter_mut() {
            if let Some(si) = x.as_f64() {
                let (unit, f) = crate::plan::parameter_unit(spec, k);
                *x = serde_json::json!({"value": si / f, "unit": unit, "si": si});
            }
        }
    }
    fn walk(spec: &Spec, v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m.iter_mut() {
                    if k == "point" {
                        convert(spec, x);
                    } else {
                        walk(spec, x);
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(|x| walk(spec, x)),
            _ => {}
        }
    }
    walk(spec, v);
}

/// [`json_with_units`] of a diagnosis: each candidate's point in its own spec's units.
pub fn diagnosis_json(
    spec: &Spec,
    d: &crate::diagnose::Diagnosis,
) -> Result<serde_json::Value, String> {
    let mut v = serde_json::to_value(d).map_err(|e| e.to_string())?;
    if let Some(cs) = v["candidates"].as_array_mut() {
        for (c, cv) in d.candidates.iter().zip(cs.iter_mut()) {
            json_with_units(c.spec.as_ref().unwrap_or(spec), cv);
        }
    }
    json_with_units(spec, &mut v);
    Ok(v)
}

/// The comparison table for people.
pub fn table(spec: &Spec, c: &Comparison) -> String {
    let mut s = format!(
        "{:<22} {:<28} {:>20} {:>20} {:>10} {:>7}  {}\n",
        "measurement", "at", "measured ± u", "simulated ± sd", "residual", "z", "pass"
    );
    for r in &c.rows {
        let dim = spec.tests[&r.test].responses[&r.response].dim();
        let at =
            r.at.iter()
                .map(|(n, v)| {
                    let d = spec.tests[&r.test].conditions[n].dim;
                    format!("{n}={}", display(*v, d).replace(' ', ""))
                })
                .collect::<Vec<_>>()
                .join(" ");
        s.push_str(&format!(
            "{:<22} {:<28} {:>20} {:>20} {:>10} {:>7.2}  {}{}\n",
            format!("{}.{}", r.test, r.response),
            at,
            format!(
                "{} ± {}",
                display(r.measured, dim),
                display(r.measured_u, dim).split(' ').next().unwrap_or("")
            ),
            format!(
                "{} ± {}",
                display(r.simulated, dim),
                display(r.simulated_sd, dim).split(' ').next().unwrap_or("")
            ),
            display(r.residual, dim),
            r.z,
            if r.pass { "ok" } else { "FAIL" },
            if r.floored {
                " (no uncertainty: 1 % floor)"
            } else {
                ""
            }
        ));
    }
    s.push_str(&format!(
        "\nχ² = {:.2} on ν = {} (χ²/ν = {:.2}, p = {:.3e}); RMS relative error {:.1} %; {} of {} outside |z| ≤ {}\n",
        c.chi2,
        c.nu,
        c.chi2_nu,
        c.p_value,
        100.0 * c.rms_relative,
        c.failures,
        c.rows.len(),
        diagnose::compare::PASS_Z
    ));
    s
}

pub fn write_plot(s: &Setup, c: &Comparison, name: &str) -> Result<PathBuf, String> {
    let svg = plot::comparison(c, &|t, r| response_unit(&s.spec, t, r));
    std::fs::create_dir_all(&s.out)
        .map_err(|e| format!("cannot create {}: {e}", s.out.display()))?;
    let path = s.out.join(name);
    write_atomic(&path, svg.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}

pub fn run(args: &Args) -> ExitCode {
    let c = &args.common;
    let s = match setup(c) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let bars = super::progress::Progress::new(c.quiet);
    let prog = |e| bars.event(e);
    let sim = sim(&s, c, &prog);
    let (cmp, kind) = if args.fit {
        let free = crate::plan::free_parameters(&s.spec);
        match recalibrate::refit(
            &s.spec,
            &s.point,
            &free,
            &sim,
            args.search
                .search(
                    free.len(),
                    args.iterations,
                    &sim,
                    s.spec.study.seed,
                    None,
                    None,
                )
                .as_ref(),
            "calibrate",
            None,
            Default::default(),
        ) {
            Ok(f) => (f.best, "calibrate"),
            Err(e) => return err_exit(e, 1),
        }
    } else {
        match diagnose::compare::compare(&s.spec, &s.point, &sim, 0) {
            Ok(c) => (c, "compare"),
            Err(e) => return err_exit(e, 1),
        }
    };
    if let Err(e) = record(&s, &cmp, kind, &c.file) {
        return err_exit(e, 2);
    }
    let plot = match write_plot(&s, &cmp, "compare.svg") {
        Ok(p) => p,
        Err(e) => return err_exit(e, 2),
    };
    match c.format {
        Format::Json => {
            let mut v = match serde_json::to_value(&cmp) {
                Ok(v) => v,
                Err(e) => return err_exit(e, 2),
            };
            json_with_units(&s.spec, &mut v);
            match serde_json::to_string_pretty(&v) {
                Ok(j) => println!("{j}"),
                Err(e) => return err_exit(e, 2),
            }
        }
        Format::Human => {
            if args.fit {
                let pts: Vec<String> = cmp
                    .point
                    .iter()
                    .map(|(k, v)| {
                        let (u, f) = crate::plan::parameter_unit(&s.spec, k);
                        format!(
                            "{k} = {:.4}{}{u}",
                            v / f,
                            if u.is_empty() { "" } else { " " }
                        )
                    })
                    .collect();
                println!("re-calibrated: {}\n", pts.join(", "));
            }
            print!("{}", table(&s.spec, &cmp));
            println!("plot: {}", plot.display());
        }
    }
    ExitCode::SUCCESS
}
