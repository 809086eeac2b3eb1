//! The input script: the lowered scene as LIGGGHTS-PUBLIC 3.8 commands (materials, pair
//! style, walls, one insertion per feed, the run control, the dumps). Pure.

use super::tessellation::{stl, triangles};
use super::{COLUMNS, FINAL_DUMP, FRAMES_DUMP};
use crate::check::{self, BodyShape, Liggghts, SjkrModel, Spec};
use crate::dem::{self, Scene};
use crate::plan::{resolve, RunRequest};
use crate::run::builtin::{self, Meshes, RunError};
use std::fmt::Write as _;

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
            let k = resolve(&c.energy_density, req)?;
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
                let r = |v: &check::Val| resolve(v, req).map_err(|e| e.to_string());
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_primes_above_ten_thousand() {
        let mut p = Primes::new(7);
        let a = p.next();
        let b = p.next();
        assert!(a > 10_000 && b > a);
        assert!((2..a).take_while(|d| d * d <= a).all(|d| a % d != 0));
    }
}
