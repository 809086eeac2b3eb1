//! The LIGGGHTS backend: a run request becomes a LIGGGHTS-PUBLIC 3.8 input (materials,
//! Hertz with tangential history, rolling friction `cdt`/`epsd2`, `sjkr` cohesion where the
//! spec opts for it, walls as a primitive plane or ASCII STL meshes, one insertion per feed,
//! the run control and a final dump); LIGGGHTS runs it in a temporary folder, and the test's
//! responses come from its dump through the built-in engine's response functions
//! ([`builtin::responses`]).
//!
//! The scene is the built-in backend's own lowering ([`builtin::scene`]): parameter values,
//! coarse-graining, factory regions and the time step are those the built-in engine would
//! use, so the two backends differ only in the engine. What LIGGGHTS cannot express is
//! rejected by the checker (`src/check/liggghts.rs`); what slips through is an error here,
//! never an approximation. See `docs/liggghts.md`.

use super::builtin::{self, Meshes, RunError, RunOutput};
use super::{resolve, RunRequest};
use crate::check::{self, BodyShape, Caps, Liggghts, SjkrModel, Spec};
use crate::dem::geometry::Mesh;
use crate::dem::snapshot::{BodySnap, Snapshot, SphereSnap};
use crate::dem::{self, Scene};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The input file's name in the work folder.
pub const INPUT: &str = "in.calib";
/// The final dump's name.
pub const FINAL_DUMP: &str = "final.dump";
/// Intermediate dumps (discharge rates), all frames in one file.
pub const FRAMES_DUMP: &str = "frames.dump";
/// Columns of every dump, in this order.
const COLUMNS: &str = "id type x y z vx vy vz omegax omegay omegaz radius mass";

/// A LIGGGHTS input with the files it reads.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    /// The input script (`in.calib`).
    pub script: String,
    /// Further files (name, contents): the walls' STL meshes.
    pub files: Vec<(String, String)>,
    /// Time step, s.
    pub dt: f64,
    /// Particles the factories insert in all.
    pub expected_particles: u64,
    /// When the last feed has delivered its mass at its rate, s.
    pub feeds_end: f64,
}

/// Write the LIGGGHTS input for `req`. Pure: no files are touched.
pub fn input(
    spec: &Spec,
    req: &RunRequest,
    meshes: &Meshes,
    cfg: &Liggghts,
) -> Result<Input, RunError> {
    let test = spec
        .tests
        .get(&req.test)
        .ok_or_else(|| RunError::Lower(format!("unknown test `{}`", req.test)))?;
    let scene = builtin::scene(spec, req, meshes)?;
    // The checker rejects these; a spec built in code may still carry them.
    if scene.contact.jkr && cfg.cohesion.is_none() {
        return Err(RunError::Lower(
            "LIGGGHTS-PUBLIC has no JKR cohesion: choose `cohesion sjkr(...)` explicitly".into(),
        ));
    }
    for t in &scene.templates {
        if !matches!(t.shape, dem::Shape::Sphere { .. }) {
            return Err(RunError::Lower(format!(
                "multi-sphere particle `{}` cannot run on LIGGGHTS yet",
                t.name
            )));
        }
    }
    if let Some(w) = scene.walls.iter().find(|w| w.motion.is_some()) {
        return Err(RunError::Lower(format!(
            "moving body `{}` cannot run on LIGGGHTS yet",
            w.name
        )));
    }
    // The built-in engine's time step (Rayleigh fraction of the smallest sphere) and masses.
    let sim = dem::Simulation::new(
        &scene,
        &dem::RunOptions {
            threads: 1,
            seed: req.seed,
            snapshot_every: None,
        },
    )?;
    let dt = sim.time_step();
    let radius = |t: &dem::Template| match t.shape {
        dem::Shape::Sphere { radius } => radius,
        _ => 0.0,
    };

    // Atom types: one per particle template, then one per material of a wall.
    let ntpl = scene.templates.len();
    let mut type_material: Vec<usize> = scene.templates.iter().map(|t| t.material).collect();
    let mut wall_type: Vec<usize> = Vec::new();
    for w in &scene.walls {
        let ty = match type_material[ntpl..].iter().position(|m| *m == w.material) {
            Some(k) => ntpl + k + 1,
            None => {
                type_material.push(w.material);
                type_material.len()
            }
        };
        wall_type.push(ty);
    }
    if type_material.is_empty() {
        return Err(RunError::Lower(
            "the test has neither particles nor walls: nothing for LIGGGHTS to run".into(),
        ));
    }
    let ntypes = type_material.len();

    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(
        w,
        "# LIGGGHTS-PUBLIC 3.8 input written by calib {} for test `{}`\n\
         # (seed {}, fidelity {}); see docs/liggghts.md. SI units throughout.",
        env!("CARGO_PKG_VERSION"),
        req.test,
        req.seed,
        req.fidelity
    );
    for (n, v) in &req.point {
        let _ = writeln!(w, "# parameter {n} = {v}");
    }
    for (n, v) in &req.conditions {
        let _ = writeln!(w, "# condition {n} = {v}");
    }
    let rmin = scene
        .templates
        .iter()
        .map(radius)
        .fold(f64::INFINITY, f64::min);
    let rmax = scene.templates.iter().map(radius).fold(0.0, f64::max);
    let rmin = if rmin.is_finite() { rmin } else { 1e-3 };
    let _ = writeln!(
        w,
        "atom_style granular\natom_modify map array\nboundary m m m\nnewton off\n\
         communicate single vel yes\nunits si\nprocessors * * 1\nhard_particles yes"
    );

    // The box: everything the walls and factories span, with a margin (shrink-wrapped
    // boundaries grow it as particles move).
    let (lo, hi) = domain(&scene, test, 2.0 * rmax + 1e-3);
    let _ = writeln!(
        w,
        "region domain block {} {} {} {} {} {} units box\ncreate_box {ntypes} domain",
        lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
    );
    let _ = writeln!(w, "neighbor {} bin\nneigh_modify delay 0", rmin);

    // Materials per atom type, contact coefficients per type pair.
    let mats = &scene.materials;
    let per_type = |f: &dyn Fn(&dem::Material) -> f64| {
        type_material
            .iter()
            .map(|&m| num(f(&mats[m])))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let _ = writeln!(
        w,
        "# atom types: {}",
        (0..ntypes)
            .map(|t| {
                let what = if t < ntpl {
                    format!("particle {}", scene.templates[t].name)
                } else {
                    "walls".to_string()
                };
                format!("{} = {what} ({})", t + 1, mats[type_material[t]].name)
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        w,
        "fix m1 all property/global youngsModulus peratomtype {}",
        per_type(&|m| m.young())
    );
    let _ = writeln!(
        w,
        "fix m2 all property/global poissonsRatio peratomtype {}",
        per_type(&|m| m.poisson)
    );
    let pair = |a: usize, b: usize| {
        scene
            .interactions
            .iter()
            .find(|i| (i.a == a && i.b == b) || (i.a == b && i.b == a))
    };
    let matrix = |f: &dyn Fn(&dem::Interaction) -> f64, missing: f64| {
        let mut v = Vec::new();
        for &ma in &type_material {
            for &mb in &type_material {
                v.push(num(pair(ma, mb).map_or(missing, f)));
            }
        }
        v.join(" ")
    };
    // Pairs that never meet (wall ~ wall) get placeholders LIGGGHTS accepts.
    let _ = writeln!(
        w,
        "fix m3 all property/global coefficientRestitution peratomtypepair {ntypes} {}",
        matrix(&|i| i.restitution, 0.5)
    );
    let _ = writeln!(
        w,
        "fix m4 all property/global coefficientFriction peratomtypepair {ntypes} {}",
        matrix(&|i| i.static_friction, 0.0)
    );
    let rolling = match scene.contact.rolling {
        dem::Rolling::None => "",
        dem::Rolling::ConstantTorque => " rolling_friction cdt",
        dem::Rolling::Epsd => " rolling_friction epsd2",
    };
    if !rolling.is_empty() {
        let _ = writeln!(
            w,
            "fix m5 all property/global coefficientRollingFriction peratomtypepair {ntypes} {}",
            matrix(&|i| i.rolling_friction, 0.0)
        );
    }
    let cohesion = match &cfg.cohesion {
        Some(c) if scene.contact.jkr => {
            let k = resolve(&c.energy_density, req);
            // The energy density applies to every pair the spec makes cohesive.
            let _ = writeln!(
                w,
                "fix m6 all property/global cohesionEnergyDensity peratomtypepair {ntypes} {}",
                matrix(&|i| if i.surface_energy > 0.0 { k } else { 0.0 }, 0.0)
            );
            match c.model {
                SjkrModel::Sjkr => " cohesion sjkr",
                SjkrModel::Sjkr2 => " cohesion sjkr2",
            }
        }
        _ => "",
    };
    let model = format!("model hertz tangential history{cohesion}{rolling}");
    let _ = writeln!(w, "pair_style gran {model}\npair_coeff * *");
    let _ = writeln!(w, "timestep {}", num(dt));
    let g = scene.gravity;
    let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    if gn > 0.0 {
        let _ = writeln!(
            w,
            "fix gravi all gravity {} vector {} {} {}",
            num(gn),
            num(g[0] / gn),
            num(g[1] / gn),
            num(g[2] / gn)
        );
    }

    // Walls: planes as primitives, everything else as STL meshes in one mesh wall.
    let mut files = Vec::new();
    let mut mesh_ids = Vec::new();
    for (k, (wall, (name, body))) in scene.walls.iter().zip(&test.bodies).enumerate() {
        let ty = wall_type[k];
        let p = wall.position;
        match &body.shape {
            BodyShape::Plane => {
                let _ = writeln!(
                    w,
                    "fix wall_{name} all wall/gran {model} primitive type {ty} zplane {}",
                    num(p[2])
                );
            }
            shape => {
                let r = |v: &check::Val| resolve(v, req);
                let tris = triangles(shape, &r, meshes, rmin)
                    .map_err(|m| RunError::Lower(format!("body `{name}`: {m}")))?;
                let file = format!("{name}.stl");
                files.push((file.clone(), stl(name, &tris, p)));
                let id = format!("mesh_{name}");
                let _ = writeln!(w, "fix {id} all mesh/surface file {file} type {ty}");
                mesh_ids.push(id);
            }
        }
    }
    if !mesh_ids.is_empty() {
        let _ = writeln!(
            w,
            "fix walls all wall/gran {model} mesh n_meshes {} meshes {}",
            mesh_ids.len(),
            mesh_ids.join(" ")
        );
    }

    // Factories: one template, distribution and insertion per feed, every 2 ms (the
    // built-in engine's insertion tick), the particle count rounded as the built-in
    // engine rounds it.
    let mut primes = Primes::new(req.seed);
    let every = ((2e-3 / dt).round() as u64).max(1);
    let mut expected = 0u64;
    let mut feeds_end: f64 = 0.0;
    let mut k = 0usize;
    for (fi, f) in scene.factories.iter().enumerate() {
        let region = format!("factory_{}", fi + 1);
        match f.region {
            dem::Region::Box { min, max } => {
                let _ = writeln!(
                    w,
                    "region {region} block {} {} {} {} {} {} units box",
                    num(min[0]),
                    num(max[0]),
                    num(min[1]),
                    num(max[1]),
                    num(min[2]),
                    num(max[2])
                );
            }
            dem::Region::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => {
                let _ = writeln!(
                    w,
                    "region {region} cylinder z {} {} {} {} {} units box",
                    num(centre[0]),
                    num(centre[1]),
                    num(radius),
                    num(z_min),
                    num(z_max)
                );
            }
        }
        for it in &f.items {
            k += 1;
            // (template, number fraction) per class; one class without a distribution.
            let mut classes: Vec<(usize, f64)> = Vec::new();
            let mut prev = 0.0;
            for (t, cum) in &it.classes {
                classes.push((*t, cum - prev));
                prev = *cum;
            }
            if classes.is_empty() {
                classes.push((it.template, 1.0));
            }
            let mut masses = Vec::new();
            for (t, _) in &classes {
                masses.push(
                    sim.mass_props(*t)
                        .map(|p| p.mass)
                        .ok_or_else(|| RunError::Lower("a template without mass".into()))?,
                );
            }
            // The (mean) particle mass, as the built-in engine counts particles.
            let m: f64 = classes.iter().zip(&masses).map(|((_, p), m)| p * m).sum();
            let n = (it.mass / m + 0.5).floor() as u64;
            if n == 0 {
                continue;
            }
            expected += n;
            // LIGGGHTS' discrete distribution takes mass fractions.
            let mut dist = Vec::new();
            for (c, ((tpl, p), mc)) in classes.iter().zip(&masses).enumerate() {
                let t = &scene.templates[*tpl];
                let density = mats[t.material].density;
                let id = if classes.len() == 1 {
                    format!("pts{k}")
                } else {
                    format!("pts{k}_{}", c + 1)
                };
                let _ = writeln!(
                    w,
                    "fix {id} all particletemplate/sphere {} atom_type {} density constant {} \
                     radius constant {}",
                    primes.next(),
                    tpl + 1,
                    num(density),
                    num(radius(t))
                );
                let share = if classes.len() == 1 {
                    "1.0".to_string()
                } else {
                    num(p * mc / m)
                };
                dist.push(format!("{id} {share}"));
            }
            let _ = writeln!(
                w,
                "fix pdd{k} all particledistribution/discrete {} {} {}",
                primes.next(),
                classes.len(),
                dist.join(" ")
            );
            feeds_end = feeds_end.max(it.rate.map_or(0.0, |r| it.mass / r));
            let rate = match it.rate {
                Some(r) => r / m,
                // All at once: within one insertion.
                None => n as f64 / (every as f64 * dt),
            };
            let v = f.velocity;
            let _ = writeln!(
                w,
                "fix ins{k} all insert/rate/region seed {} distributiontemplate pdd{k} \
                 nparticles {n} particlerate {} insert_every {every} overlapcheck yes \
                 all_in yes vel constant {} {} {} region {region}",
                primes.next(),
                num(rate),
                num(v[0]),
                num(v[1]),
                num(v[2])
            );
        }
    }
    let _ = writeln!(w, "fix integr all nve/sphere");
    let _ = writeln!(
        w,
        "thermo_style custom step atoms ke cpu\nthermo {}\nthermo_modify lost warn norm no",
        ((0.05 / dt).round() as u64).max(1)
    );
    if let Some(e) = builtin::snapshot_every(test) {
        let n = ((e / dt).round() as u64).max(1);
        let _ = writeln!(
            w,
            "dump frames all custom {n} {FRAMES_DUMP} {COLUMNS}\ndump_modify frames sort id"
        );
    }

    // Run control: the end time in steps as the built-in engine counts them; settling
    // checked every millisecond once every particle is in (RMS speed below the threshold
    // for the whole window).
    let end = scene.run.end_time;
    let steps = (end / dt).round() as u64;
    match scene.run.settle {
        None => {
            let _ = writeln!(w, "run {steps}");
        }
        Some(st) => {
            let chunk = ((1e-3 / dt).round() as u64).max(1);
            let chunks = steps / chunk;
            let rest = steps - chunks * chunk;
            // The built-in check: calm from time `since` until `since + window`.
            let need = (st.window / (chunk as f64 * dt) - 1e-9).ceil().max(0.0) as u64 + 1;
            let _ = writeln!(
                w,
                "# settle: specific kinetic energy below {} J/kg for {} s, checked every {chunk} steps\n\
                 variable calm equal 0\nvariable settled equal 0\nrun 0 post no\n\
                 variable i loop {chunks}\nlabel settle\nrun {chunk} pre no post no\n\
                 if \"$(atoms) >= {expected} && $(ke/(mass(all)+1e-300)) < {}\" then \
                 \"variable calm equal $(v_calm+1)\" else \"variable calm equal 0\"\n\
                 if \"${{calm}} >= {need}\" then \"variable settled equal 1\" \"jump SELF settled\"\n\
                 next i\njump SELF settle\nlabel settled",
                num(st.threshold),
                num(st.window),
                num(st.threshold),
            );
            if rest > 0 {
                let _ = writeln!(
                    w,
                    "if \"${{settled}} == 0\" then \"run {rest} pre no post no\""
                );
            }
        }
    }
    let _ = writeln!(
        w,
        "write_dump all custom {FINAL_DUMP} {COLUMNS} modify sort id\nprint \"calib done at step $(step)\""
    );
    Ok(Input {
        script: s,
        files,
        dt,
        expected_particles: expected,
        feeds_end,
    })
}

/// A number as LIGGGHTS reads it (shortest round-trip form).
fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() >= 1e-3 && x.abs() < 1e7 {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Seeds for LIGGGHTS' random generators: primes above 10 000, derived from the run seed.
struct Primes(u64);

impl Primes {
    fn new(seed: u64) -> Primes {
        Primes(10_007 + (seed % 1_000_003) * 16)
    }
    fn next(&mut self) -> u64 {
        let is_prime = |n: u64| n > 1 && (2..).take_while(|d| d * d <= n).all(|d| n % d != 0);
        let mut n = self.0 + 1;
        while !is_prime(n) {
            n += 1;
        }
        self.0 = n;
        n
    }
}

/// The bounding box of the walls (planes: their height only) and factory regions.
fn domain(scene: &Scene, test: &check::Test, margin: f64) -> ([String; 3], [String; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut add = |a: [f64; 3], b: [f64; 3]| {
        for d in 0..3 {
            lo[d] = lo[d].min(a[d]);
            hi[d] = hi[d].max(b[d]);
        }
    };
    for f in &scene.factories {
        let (a, b) = f.region.bounds();
        add(a, b);
    }
    let mut planes = Vec::new();
    for (wall, body) in scene.walls.iter().zip(test.bodies.values()) {
        let (a, b) = wall.surface.bounds();
        let p = wall.position;
        if matches!(body.shape, BodyShape::Plane) {
            planes.push(p[2]);
            continue;
        }
        add(
            [a.x + p[0], a.y + p[1], a.z + p[2]],
            [b.x + p[0], b.y + p[1], b.z + p[2]],
        );
    }
    for z in planes {
        lo[2] = lo[2].min(z);
        hi[2] = hi[2].max(z);
    }
    let mut out_lo = [String::new(), String::new(), String::new()];
    let mut out_hi = out_lo.clone();
    for d in 0..3 {
        let (a, b) = if lo[d].is_finite() && hi[d].is_finite() {
            (lo[d] - margin, hi[d] + margin)
        } else {
            (-0.1, 0.1)
        };
        out_lo[d] = num(a);
        out_hi[d] = num(b);
    }
    (out_lo, out_hi)
}

type Tri = [[f64; 3]; 3];

/// Segments around a circle of radius `r` so the chords stay within 5 % of the smallest
/// particle radius of the true surface (at least 48, at most 720).
fn segments(r: f64, rmin: f64) -> usize {
    let tol = 0.05 * rmin;
    if r <= tol {
        return 48;
    }
    let half = (1.0 - tol / r).clamp(-1.0, 1.0).acos();
    ((std::f64::consts::PI / half).ceil() as usize).clamp(48, 720)
}

/// A surface of revolution about z between (r0, z0) and (r1, z1), in rings of quads split
/// into triangles no longer than about ten times their width (fewer triangles keep
/// LIGGGHTS' mesh walls fast: they cost more than the particle pairs in a small pour).
fn band(r0: f64, z0: f64, r1: f64, z1: f64, n: usize, out: &mut Vec<Tri>) {
    let rmean = 0.5 * (r0 + r1);
    let width = 2.0 * std::f64::consts::PI * rmean.max(1e-9) / n as f64;
    let slant = (r1 - r0).hypot(z1 - z0);
    let rings = ((slant / (10.0 * width)).ceil() as usize).clamp(1, 400);
    let at = |i: usize, k: usize| {
        let s = k as f64 / rings as f64;
        let (r, z) = (r0 + (r1 - r0) * s, z0 + (z1 - z0) * s);
        let a = 2.0 * std::f64::consts::PI * (i % n) as f64 / n as f64;
        [r * a.cos(), r * a.sin(), z]
    };
    for k in 0..rings {
        for i in 0..n {
            let (a, b, c, d) = (at(i, k), at(i + 1, k), at(i + 1, k + 1), at(i, k + 1));
            if r0 + (r1 - r0) * (k as f64 / rings as f64) > 0.0 {
                out.push([a, b, c]);
            }
            if r0 + (r1 - r0) * ((k + 1) as f64 / rings as f64) > 0.0 {
                out.push([a, c, d]);
            }
        }
    }
}

/// A horizontal disc at height `z`.
fn disc(r: f64, z: f64, n: usize, out: &mut Vec<Tri>) {
    band(0.0, z, r, z, n, out);
}

/// The triangles of a body in its local frame (m).
fn triangles(
    shape: &BodyShape,
    r: &dyn Fn(&check::Val) -> f64,
    meshes: &Meshes,
    rmin: f64,
) -> Result<Vec<Tri>, String> {
    let mut out = Vec::new();
    match shape {
        BodyShape::Plane => {}
        BodyShape::Cylinder {
            diameter,
            height,
            capped,
        } => {
            let (rad, h) = (r(diameter) / 2.0, r(height));
            let n = segments(rad, rmin);
            band(rad, 0.0, rad, h, n, &mut out);
            if matches!(capped, Caps::Bottom | Caps::Both) {
                disc(rad, 0.0, n, &mut out);
            }
            if matches!(capped, Caps::Top | Caps::Both) {
                disc(rad, h, n, &mut out);
            }
        }
        BodyShape::Cone {
            top,
            bottom,
            height,
        } => {
            let (rt, rb, h) = (r(top) / 2.0, r(bottom) / 2.0, r(height));
            band(rb, 0.0, rt, h, segments(rt.max(rb), rmin), &mut out);
        }
        BodyShape::Box { size, open_top } => {
            let s = size.clone().map(|v| r(&v));
            let (x, y, z) = (s[0] / 2.0, s[1] / 2.0, s[2]);
            let quad = |a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3], o: &mut Vec<Tri>| {
                o.push([a, b, c]);
                o.push([a, c, d]);
            };
            let p = |i: f64, j: f64, k: f64| [i, j, k];
            quad(
                p(-x, -y, 0.0),
                p(x, -y, 0.0),
                p(x, y, 0.0),
                p(-x, y, 0.0),
                &mut out,
            );
            if !open_top {
                quad(p(-x, -y, z), p(x, -y, z), p(x, y, z), p(-x, y, z), &mut out);
            }
            quad(
                p(-x, -y, 0.0),
                p(x, -y, 0.0),
                p(x, -y, z),
                p(-x, -y, z),
                &mut out,
            );
            quad(
                p(-x, y, 0.0),
                p(x, y, 0.0),
                p(x, y, z),
                p(-x, y, z),
                &mut out,
            );
            quad(
                p(-x, -y, 0.0),
                p(-x, y, 0.0),
                p(-x, y, z),
                p(-x, -y, z),
                &mut out,
            );
            quad(
                p(x, -y, 0.0),
                p(x, y, 0.0),
                p(x, y, z),
                p(x, -y, z),
                &mut out,
            );
        }
        BodyShape::Mesh { path, scale } => {
            let bytes = meshes
                .get(path)
                .ok_or_else(|| format!("mesh `{path}` was not loaded"))?;
            let m = Mesh::from_stl(bytes, *scale).map_err(|e| e.to_string())?;
            for (v, _) in m.triangles() {
                out.push(v.map(|p| [p.x, p.y, p.z]));
            }
        }
    }
    Ok(out)
}

/// ASCII STL of triangles shifted by `offset`.
fn stl(name: &str, tris: &[Tri], offset: [f64; 3]) -> String {
    let mut s = format!("solid {name}\n");
    for t in tris {
        let v = t.map(|p| [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]]);
        let (a, b) = (sub(v[1], v[0]), sub(v[2], v[0]));
        let n = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if l <= 0.0 {
            continue;
        }
        let _ = writeln!(
            s,
            "facet normal {:e} {:e} {:e}\n outer loop",
            n[0] / l,
            n[1] / l,
            n[2] / l
        );
        for p in v {
            let _ = writeln!(s, "  vertex {:e} {:e} {:e}", p[0], p[1], p[2]);
        }
        let _ = writeln!(s, " endloop\nendfacet");
    }
    let _ = writeln!(s, "endsolid {name}");
    s
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The frames of a LIGGGHTS `dump custom` with [`COLUMNS`] as snapshots (time = step × dt);
/// atom type `t` becomes particle kind `t − 1`.
pub fn parse_dump(text: &str, dt: f64) -> Result<Vec<Snapshot>, String> {
    let mut frames = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        if !line.starts_with("ITEM: TIMESTEP") {
            continue;
        }
        let step: u64 = lines
            .next()
            .and_then(|l| l.trim().parse().ok())
            .ok_or("a dump frame without its time step")?;
        let mut n: Option<usize> = None;
        let mut cols: Vec<&str> = Vec::new();
        while let Some(l) = lines.next() {
            if l.starts_with("ITEM: NUMBER OF ATOMS") {
                n = lines.next().and_then(|l| l.trim().parse().ok());
            } else if let Some(c) = l.strip_prefix("ITEM: ATOMS") {
                cols = c.split_whitespace().collect();
                break;
            }
        }
        let n = n.ok_or("a dump frame without its atom count")?;
        let col = |name: &str| {
            cols.iter()
                .position(|c| *c == name)
                .ok_or_else(|| format!("the dump has no `{name}` column"))
        };
        let idx: Vec<usize> = COLUMNS
            .split_whitespace()
            .map(col)
            .collect::<Result<_, _>>()?;
        let mut snap = Snapshot {
            time: step as f64 * dt,
            ..Snapshot::default()
        };
        for _ in 0..n {
            let l = lines.next().ok_or("the dump ends inside a frame")?;
            let f: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("a dump line `{l}`: {e}"))?;
            let g = |k: usize| f.get(idx[k]).copied().filter(|x| x.is_finite());
            let v: Option<Vec<f64>> = (0..idx.len()).map(g).collect();
            let v =
                v.ok_or_else(|| format!("a dump line `{l}` has a missing or non-finite value"))?;
            let body = snap.bodies.len() as u32;
            snap.bodies.push(BodySnap {
                position: [v[2], v[3], v[4]],
                velocity: [v[5], v[6], v[7]],
                angular_velocity: [v[8], v[9], v[10]],
                mass: v[12],
                kind: (v[1] as u16).saturating_sub(1),
            });
            snap.spheres.push(SphereSnap {
                centre: [v[2], v[3], v[4]],
                radius: v[11],
                body,
            });
        }
        frames.push(snap);
    }
    Ok(frames)
}

/// `ERROR` lines of a LIGGGHTS log or output.
fn errors(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| l.trim_start().starts_with("ERROR"))
        .map(|l| l.trim().to_string())
        .collect()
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
    if let Some(t) = spec.tests.get(&req.test) {
        let run = &t.run;
        let regional = run.settle.as_ref().is_some_and(|s| s.on.is_some());
        if run.converge.is_some() || run.sink.is_some() || regional {
            return Err(RunError::Lower(
                "LIGGGHTS: `converged`, `settled(on ...)` and `sink` are not translated yet: \
                 end the run with `settled(max ...)` or a time"
                    .into(),
            ));
        }
    }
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
    // A run that outlasts its feeds must hold every particle (LIGGGHTS drops what it
    // cannot place; the built-in engine defers it): otherwise the two would differ.
    let tick = 2e-3 + 2.0 * inp.dt;
    if last.time > inp.feeds_end + tick && (last.bodies.len() as u64) < inp.expected_particles {
        return Err(fail(format!(
            "inserted {} of {} particles: the factory region is too small for the feed rate",
            last.bodies.len(),
            inp.expected_particles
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
        ended: builtin::ended_at(&spec.tests[&req.test], req, last.time, inp.dt),
        in_flight: measured.in_flight,
        removed: 0,
        final_snapshot: last,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dump_frames_parse() {
        let text = "ITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS mm mm mm\n\
                    0 1\n0 1\n0 1\nITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius mass\n\
                    1 1 0.1 0.2 0.3 0 0 -1 0 0 0 0.001 1e-5\n2 2 0 0 0.01 0 0 0 1 0 0 0.002 8e-5\n";
        let f = parse_dump(text, 1e-5).unwrap();
        assert_eq!(f.len(), 1);
        let s = &f[0];
        assert!((s.time - 1e-3).abs() < 1e-15);
        assert_eq!(s.bodies.len(), 2);
        assert_eq!(s.bodies[1].kind, 1);
        assert_eq!(s.spheres[1].radius, 0.002);
        assert_eq!(s.bodies[0].velocity, [0.0, 0.0, -1.0]);
        assert!(parse_dump(&text.replace("0.002 8e-5", "nan 8e-5"), 1e-5).is_err());
        assert!(parse_dump(&text.replace(" radius mass", " mass"), 1e-5).is_err());
    }

    #[test]
    fn seeds_are_primes_above_ten_thousand() {
        let mut p = Primes::new(7);
        let a = p.next();
        let b = p.next();
        assert!(a > 10_000 && b > a);
        assert!((2..a).take_while(|d| d * d <= a).all(|d| a % d != 0));
    }

    #[test]
    fn cylinder_facets_stay_near_the_surface() {
        let n = segments(0.04, 0.001);
        // Chord sag r (1 − cos(π/n)) within 5 % of the particle radius.
        assert!(0.04 * (1.0 - (std::f64::consts::PI / n as f64).cos()) <= 0.05 * 0.001);
        let mut t = Vec::new();
        band(0.04, 0.0, 0.04, 0.002, n, &mut t);
        assert_eq!(t.len(), 2 * n, "a 2 mm band is one ring of quads");
        // A disc covers the inscribed n-gon exactly: area n/2 r² sin(2π/n) (1e-12 relative).
        let mut d = Vec::new();
        disc(0.04, 0.0, n, &mut d);
        let area: f64 = d
            .iter()
            .map(|[a, b, c]| {
                let (u, v) = (sub(*b, *a), sub(*c, *a));
                0.5 * (u[0] * v[1] - u[1] * v[0]).abs()
            })
            .sum();
        let ngon = 0.5 * n as f64 * 0.04f64.powi(2) * (2.0 * std::f64::consts::PI / n as f64).sin();
        assert!((area - ngon).abs() <= 1e-12 * ngon, "{area} vs {ngon}");
        assert!(d.iter().flatten().all(|p| p[2] == 0.0));
    }
}
