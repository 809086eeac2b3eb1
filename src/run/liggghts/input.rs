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
    /// Whether a sink removes particles (the final dump then holds fewer than inserted).
    pub sink: bool,
    /// Whether a feed draws from a size distribution (several templates): LIGGGHTS then
    /// must place every insertion it attempts, or its size mix is not the spec's.
    pub distribution: bool,
}

/// The line the script prints at its end: the particles the factories inserted.
pub const INSERTED: &str = "calib inserted";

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
    let end = builtin::end_criteria(test, req)?;
    if end.converge.is_some() {
        return Err(RunError::Lower(
            "LIGGGHTS: `end converged(...)` is not translated (the response is measured by \
             calib, not by LIGGGHTS): end the run with `settled(...)` or a time"
                .into(),
        ));
    }
    // The rough layers' fixed spheres, each in its body's frame.
    let mut rough: Vec<Option<Vec<[f64; 4]>>> = Vec::new();
    for (name, body) in &test.bodies {
        rough.push(builtin::rough_spheres(name, body, req)?);
    }
    let frozen = rough.iter().flatten().map(Vec::len).sum::<usize>();
    // The particles LIGGGHTS integrates: all atoms, or (with frozen atoms) those the
    // factories insert, which join the insertion fix's group.
    let dynamic = if frozen > 0 { "moving" } else { "all" };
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
    // One more per rough body: its frozen atoms, of the body's material.
    let mut rough_type: Vec<Option<usize>> = Vec::new();
    for (w, spheres) in scene.walls.iter().zip(&rough) {
        rough_type.push(spheres.as_ref().map(|_| {
            type_material.push(w.material);
            type_material.len()
        }));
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
    if frozen > 0 {
        // Static groups: `moving` is empty now and gains what the factories insert.
        let _ = writeln!(w, "group moving type <> 1 {}", ntpl.max(1));
    }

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
                } else if let Some(k) = rough_type.iter().position(|r| *r == Some(t + 1)) {
                    format!("fixed spheres of {}", scene.walls[k].name)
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
    let mut frozen_types: Vec<usize> = Vec::new();
    for (k, (wall, (name, body))) in scene.walls.iter().zip(&test.bodies).enumerate() {
        let ty = wall_type[k];
        let p = wall.position;
        if let (Some(spheres), Some(ty)) = (&rough[k], rough_type[k]) {
            // The rough layer: frozen atoms of the body's material (their own atom type),
            // at the built-in engine's sphere centres, never integrated (`fix freeze`).
            let density = mats[type_material[ty - 1]].density;
            let _ = writeln!(
                w,
                "# body `{name}`: {} fixed spheres as frozen atoms of type {ty}",
                spheres.len()
            );
            for sp in spheres {
                let _ = writeln!(
                    w,
                    "create_atoms {ty} single {} {} {} units box",
                    num(sp[0] + p[0]),
                    num(sp[1] + p[1]),
                    num(sp[2] + p[2])
                );
            }
            let _ = writeln!(w, "group rough_{name} type {ty}");
            let mut radii: Vec<f64> = spheres.iter().map(|sp| sp[3]).collect();
            radii.sort_by(f64::total_cmp);
            radii.dedup();
            if let [r] = radii[..] {
                let _ = writeln!(
                    w,
                    "set group rough_{name} diameter {} density {}",
                    num(2.0 * r),
                    num(density)
                );
            } else {
                return Err(RunError::Lower(format!(
                    "body `{name}`: fixed spheres of several radii are not translated yet"
                )));
            }
            frozen_types.push(ty);
        }
        match &body.shape {
            BodyShape::Plane => {
                let _ = writeln!(
                    w,
                    "fix wall_{name} {dynamic} wall/gran {model} primitive type {ty} zplane {}",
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
            "fix walls {dynamic} wall/gran {model} mesh n_meshes {} meshes {}",
            mesh_ids.len(),
            mesh_ids.join(" ")
        );
    }
    if !frozen_types.is_empty() {
        // After gravity: zeroes what acts on the frozen atoms, and makes the pair style
        // take a contact's effective mass as the moving particle's own (as on a wall).
        let types: Vec<String> = frozen_types.iter().map(|t| t.to_string()).collect();
        let _ = writeln!(
            w,
            "group frozen type {}\nvelocity frozen set 0 0 0\nfix freeze frozen freeze",
            types.join(" ")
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
    let mut distribution = false;
    for (fi, f) in scene.factories.iter().enumerate() {
        let region = format!("factory_{}", fi + 1);
        let as_region = match f.region {
            dem::Region::Box { min, max } => dem::response::Region::Box { min, max },
            dem::Region::Cylinder {
                centre,
                radius,
                z_min,
                z_max,
            } => dem::response::Region::Cylinder {
                axis: centre,
                radius,
                z_min,
                z_max,
            },
        };
        let _ = writeln!(w, "region {region} {}", region_args(&as_region));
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
            distribution |= classes.len() > 1;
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
                "fix ins{k} {dynamic} insert/rate/region seed {} distributiontemplate pdd{k} \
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
    let _ = writeln!(w, "fix integr {dynamic} nve/sphere");
    let _ = writeln!(
        w,
        "thermo_style custom step atoms ke cpu\nthermo {}\nthermo_modify lost warn norm no",
        ((0.05 / dt).round() as u64).max(1)
    );
    if let Some(e) = builtin::snapshot_every(test) {
        let n = ((e / dt).round() as u64).max(1);
        let _ = writeln!(
            w,
            "dump frames {dynamic} custom {n} {FRAMES_DUMP} {COLUMNS}\ndump_modify frames sort id"
        );
    }

    // Run control: the end time in steps as the built-in engine counts them; the end
    // criteria (`dem::end::End`) checked every millisecond: the sink first, then settling
    // once every particle is in (specific kinetic energy of the particles where the
    // responses measure below the threshold for the whole window).
    let inserted: Vec<String> = (1..=k).map(|k| format!("f_ins{k}[1]")).collect();
    let inserted = if inserted.is_empty() {
        "0".to_string()
    } else {
        inserted.join("+")
    };
    let _ = writeln!(w, "variable inserted equal {inserted}");
    let steps = (scene.run.end_time / dt).round() as u64;
    if end.settle.is_none() && end.sink.is_none() {
        let _ = writeln!(w, "run {steps}");
    } else {
        let chunk = ((1e-3 / dt).round() as u64).max(1);
        let chunks = steps / chunk;
        let rest = steps - chunks * chunk;
        let mut each = String::new();
        if let Some(sink) = &end.sink {
            let region = match sink {
                dem::end::Sink::Below(z) => {
                    format!("block INF INF INF INF INF {} units box", num(*z))
                }
                dem::end::Sink::Region(r) => region_args(r),
            };
            let _ = writeln!(w, "region sink {region}");
            // Only what the engine integrates: frozen atoms stay.
            let delete = if frozen > 0 {
                "\"group sunk region sink\" \"group gone subtract sunk frozen\" \
                 \"delete_atoms group gone compress no\" \"group sunk delete\" \"group gone delete\""
            } else {
                "\"delete_atoms region sink compress no\""
            };
            // Deleting atoms needs a fresh setup (`run 0`) before the next `pre no` run.
            let _ = writeln!(
                each,
                "if \"$(count({dynamic},sink)) > 0\" then {delete} \"run 0 post no\""
            );
        }
        if let Some(st) = &end.settle {
            // Two responses on one body measure the same column: one region each.
            let mut regions: Vec<dem::response::Region> = Vec::new();
            for r in &st.regions {
                if !regions.contains(r) {
                    regions.push(*r);
                }
            }
            let within = match &regions[..] {
                [] => String::new(),
                [r] => {
                    let _ = writeln!(w, "region settle {}", region_args(r));
                    ",settle".to_string()
                }
                rs => {
                    let mut names = Vec::new();
                    for (i, r) in rs.iter().enumerate() {
                        let _ = writeln!(w, "region settle_{} {}", i + 1, region_args(r));
                        names.push(format!("settle_{}", i + 1));
                    }
                    let _ = writeln!(w, "region settle union {} {}", names.len(), names.join(" "));
                    ",settle".to_string()
                }
            };
            // The built-in check: calm from time `since` until `since + window`.
            let need = (st.window / (chunk as f64 * dt) - 1e-9).ceil().max(0.0) as u64 + 1;
            let _ = writeln!(
                each,
                "# settled: specific kinetic energy below {} J/kg for {} s\n\
                 if \"$(v_inserted) >= {expected} && \
                 $(ke({dynamic}{within})/(mass({dynamic}{within})+1e-300)) < {}\" then \
                 \"variable calm equal $(v_calm+1)\" else \"variable calm equal 0\"\n\
                 if \"${{calm}} >= {need}\" then \"variable settled equal 1\" \"jump SELF settled\"",
                num(st.threshold),
                num(st.window),
                num(st.threshold),
            );
        }
        let _ = writeln!(
            w,
            "# end criteria checked every {chunk} steps\n\
             variable calm equal 0\nvariable settled equal 0\nrun 0 post no\n\
             variable i loop {chunks}\nlabel settle\nrun {chunk} pre no post no\n\
             {each}next i\njump SELF settle\nlabel settled"
        );
        if rest > 0 {
            let _ = writeln!(
                w,
                "if \"${{settled}} == 0\" then \"run {rest} pre no post no\""
            );
        }
    }
    let _ = writeln!(
        w,
        "write_dump {dynamic} custom {FINAL_DUMP} {COLUMNS} modify sort id\n\
         print \"{INSERTED} $(v_inserted)\"\nprint \"calib done at step $(step)\""
    );
    Ok(Input {
        script: s,
        files,
        dt,
        expected_particles: expected,
        feeds_end,
        sink: end.sink.is_some(),
        distribution,
    })
}

/// A response region as a LIGGGHTS region's style and arguments (`units box`).
fn region_args(r: &dem::response::Region) -> String {
    match *r {
        dem::response::Region::Box { min, max } => format!(
            "block {} {} {} {} {} {} units box",
            num(min[0]),
            num(max[0]),
            num(min[1]),
            num(max[1]),
            num(min[2]),
            num(max[2])
        ),
        dem::response::Region::Cylinder {
            axis,
            radius,
            z_min,
            z_max,
        } => format!(
            "cylinder z {} {} {} {} {} units box",
            num(axis[0]),
            num(axis[1]),
            num(radius),
            num(z_min),
            num(z_max)
        ),
    }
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

/// Seeds for LIGGGHTS' random generators: primes above 10 000, derived from the run seed,
/// each run seed's from its own stretch of 1000 numbers (prime gaps below 10⁹ are under
/// 300, and a run draws a few dozen primes at most, about 20 numbers apart): different run
/// seeds never share a sequence, and every seed stays below 2³¹ (LIGGGHTS reads an int).
struct Primes(u64);

impl Primes {
    fn new(seed: u64) -> Primes {
        Primes(10_007 + (seed % 1_000_003) * 1000)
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

    #[test]
    fn neighbouring_run_seeds_get_different_insertion_seeds() {
        // Seeds 2 and 3 once started from 10 039 and 10 055, both followed by 10 061.
        let firsts: Vec<u64> = (0..50).map(|s| Primes::new(s).next()).collect();
        for (k, a) in firsts.iter().enumerate() {
            assert!(!firsts[k + 1..].contains(a), "seed {k}: {a}");
        }
        let mut p = Primes::new(1_000_002);
        assert!((0..30).map(|_| p.next()).all(|n| n < 1 << 31));
    }
}
