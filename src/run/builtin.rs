//! The built-in backend: a run request becomes a [`dem::Scene`], the engine runs it, and
//! the test's responses are computed from the final (and intermediate) snapshots.

use super::{resolve, RunRequest};
use crate::check::{self, BodyShape, Caps, Region as SpecRegion, Response, Spec};
use crate::dem::end::{self, End, Ended};
use crate::dem::geometry::{BoxWall, Cone, Cylinder, Mesh, Motion, Plane, Surface};
use crate::dem::response::{self, BulkVolume, Region, ReposeOptions};
use crate::dem::snapshot::Snapshot;
use crate::dem::{self, Scene};
use indexmap::IndexMap;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use std::borrow::Borrow;
use std::sync::Arc;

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

/// Lower a request into a scene.
pub fn scene(spec: &Spec, req: &RunRequest, meshes: &Meshes) -> Result<Scene, RunError> {
    let test = spec
        .tests
        .get(&req.test)
        .ok_or_else(|| RunError::Lower(format!("unknown test `{}`", req.test)))?;
    let fid = spec
        .fidelities
        .get(&req.fidelity)
        .ok_or_else(|| RunError::Lower(format!("unknown fidelity `{}`", req.fidelity)))?;
    let r = |v: &check::Val| resolve(v, req);
    let materials: Vec<dem::Material> = spec
        .materials
        .iter()
        .map(|(name, m)| {
            let (density, poisson) = (r(&m.density), r(&m.poisson));
            match &m.youngs_modulus {
                Some(e) => dem::Material::from_young(name, density, r(e), poisson),
                None => dem::Material {
                    name: name.clone(),
                    density,
                    poisson,
                    shear_modulus: r(&m.shear_modulus),
                },
            }
        })
        .collect();
    let mat = |name: &str| {
        spec.materials
            .get_index_of(name)
            .ok_or_else(|| RunError::Lower(format!("unknown material `{name}`")))
    };
    let grain = |material: &str| {
        spec.particles
            .iter()
            .filter(|(_, p)| p.material == material)
            .map(|(n, _)| fid.coarse_grain_for(n))
            .fold(1.0, f64::max)
    };
    let interactions = spec
        .interactions
        .iter()
        .map(|i| {
            Ok(dem::Interaction {
                a: mat(&i.a)?,
                b: mat(&i.b)?,
                restitution: r(&i.restitution),
                static_friction: r(&i.static_friction),
                rolling_friction: r(&i.rolling_friction),
                // Coarse-graining keeps the cohesive stress: γ × k (Radl et al. 2011), k of the
                // coarsest particle type made of either material.
                surface_energy: r(&i.surface_energy) * grain(&i.a).max(grain(&i.b)),
            })
        })
        .collect::<Result<Vec<_>, RunError>>()?;
    let contact = dem::ContactModel {
        rolling: match spec.contact.rolling {
            None => dem::Rolling::None,
            Some(check::Rolling::ConstantTorque) => dem::Rolling::ConstantTorque,
            Some(check::Rolling::Epsd) => dem::Rolling::Epsd,
        },
        jkr: spec.contact.jkr,
    };

    // One template per (particle type, size scale) that a feed uses; coarse-graining
    // scales every template by the fidelity's factor.
    let mut templates: Vec<dem::Template> = Vec::new();

    let mut walls = Vec::new();
    for (name, b) in &test.bodies {
        let surface: Arc<dyn Surface> = match &b.shape {
            BodyShape::Plane => Arc::new(Plane),
            BodyShape::Box { size, open_top } => {
                let s = size.clone().map(|v| r(&v));
                Arc::new(
                    BoxWall::new(
                        Vector3::new(-s[0] / 2.0, -s[1] / 2.0, 0.0),
                        Vector3::new(s[0] / 2.0, s[1] / 2.0, s[2]),
                        *open_top,
                    )
                    .map_err(geom(name))?,
                )
            }
            BodyShape::Cylinder {
                diameter,
                height,
                capped,
            } => {
                let (bottom, top) = match capped {
                    Caps::None => (false, false),
                    Caps::Bottom => (true, false),
                    Caps::Top => (false, true),
                    Caps::Both => (true, true),
                };
                Arc::new(
                    Cylinder::new(r(diameter) / 2.0, r(height), bottom, top).map_err(geom(name))?,
                )
            }
            BodyShape::Cone {
                top,
                bottom,
                height,
            } => Arc::new(Cone::funnel(r(top), r(bottom), r(height)).map_err(geom(name))?),
            BodyShape::Mesh { path, scale } => {
                let bytes = meshes.get(path).ok_or_else(|| {
                    RunError::Lower(format!("body `{name}`: mesh `{path}` was not loaded"))
                })?;
                Arc::new(
                    Mesh::from_stl(bytes, *scale)
                        .map_err(|e| RunError::Lower(format!("body `{name}`: {e}")))?,
                )
            }
        };
        let surface = match &b.rough {
            Some(rough) => rough_layer(name, &b.shape, rough, surface, &r)?,
            None => surface,
        };
        walls.push(dem::WallSpec {
            name: name.clone(),
            surface,
            position: b.position.clone().map(|v| r(&v)),
            orientation: UnitQuaternion::identity(),
            motion: motion(&b.motion)
                .map_err(|m| RunError::Lower(format!("body `{name}`: {m}")))?,
            material: mat(&b.material)?,
        });
    }

    let mut factories = Vec::new();
    for (i, (fname, f)) in test.factories.iter().enumerate() {
        let mut items = Vec::new();
        let mut rmax: f64 = 0.0;
        for feed in &f.feeds {
            let k = r(&feed.scale) * fid.coarse_grain_for(&feed.particle);
            let t = template_of(spec, &mut templates, &feed.particle, k)?;
            rmax = rmax.max(bounding_radius(&templates[t].shape));
            // A size distribution: one template per class, drawn by number at insertion.
            let mut classes = Vec::new();
            let mut cum = 0.0;
            let sizes = spec
                .particles
                .get(&feed.particle)
                .map_or(&[][..], |p| &p.sizes[..]);
            for (i, c) in sizes.iter().enumerate() {
                let tc = template_of(spec, &mut templates, &feed.particle, k * c.scale)?;
                rmax = rmax.max(bounding_radius(&templates[tc].shape));
                cum += c.number;
                classes.push((tc, if i + 1 == sizes.len() { 1.0 } else { cum }));
            }
            // The fidelity's mass scale keeps the pour's duration: mass and rate together.
            items.push(dem::FactoryItem {
                template: t,
                mass: r(&feed.mass) * fid.mass_scale,
                rate: Some(r(&feed.rate) * fid.mass_scale),
                classes,
            });
        }
        let region = factory_region(&f.region, test, req, rmax)
            .map_err(|m| RunError::Lower(format!("factory `{fname}`: {m}")))?;
        factories.push(dem::Factory {
            region,
            items,
            velocity: f.velocity,
            random_orientation: true,
            start: 0.0,
            seed: i as u64,
            max_attempts: 64,
        });
    }

    let run = &test.run;
    let run = dem::RunControl {
        timestep: match run.timestep {
            check::Timestep::Rayleigh(f) => dem::Timestep::RayleighFraction(f),
            check::Timestep::Absolute(s) => dem::Timestep::Absolute(s),
        },
        end_time: r(&run.max_time),
        // Settled when the RMS speed stays below `speed`: specific kinetic energy ½ v².
        settle: run.settle.as_ref().map(|s| dem::Settle {
            threshold: 0.5 * s.speed * s.speed,
            window: s.window,
        }),
        cell_size_radii: run.grid,
        ..dem::RunControl::default()
    };
    Ok(Scene {
        gravity: test.run.gravity,
        materials,
        interactions,
        contact,
        templates,
        walls,
        factories,
        particles: Vec::new(),
        run,
    })
}

/// `base` with the body's rough layer of fixed spheres on its face.
fn rough_layer(
    name: &str,
    shape: &BodyShape,
    rough: &check::Rough,
    base: Arc<dyn Surface>,
    r: &dyn Fn(&check::Val) -> f64,
) -> Result<Arc<dyn Surface>, RunError> {
    use crate::dem::geometry::{layer, Face, FixedSpheres};
    let top = matches!(rough.face, check::Face::Top);
    let face = match shape {
        BodyShape::Cylinder {
            diameter, height, ..
        } => Face::Disc {
            radius: r(diameter) / 2.0,
            z: if top { r(height) } else { 0.0 },
        },
        BodyShape::Box { size, .. } => {
            let s = size.clone().map(|v| r(&v));
            Face::Rect {
                half_x: s[0] / 2.0,
                half_y: s[1] / 2.0,
                z: if top { s[2] } else { 0.0 },
            }
        }
        _ => {
            return Err(RunError::Lower(format!(
                "body `{name}`: only a cylinder or a box can be rough"
            )))
        }
    };
    let fail = |m: String| RunError::Lower(format!("body `{name}`: {m}"));
    let spheres = layer(face, rough.radius, rough.coverage, rough.seed).map_err(fail)?;
    Ok(Arc::new(
        FixedSpheres::new(spheres, Some(base)).map_err(fail)?,
    ))
}

/// The template for `particle` scaled by `k`, added on first use.
fn template_of(
    spec: &Spec,
    templates: &mut Vec<dem::Template>,
    particle: &str,
    k: f64,
) -> Result<usize, RunError> {
    let name = if k == 1.0 {
        particle.to_string()
    } else {
        format!("{particle}×{k}")
    };
    if let Some(i) = templates.iter().position(|t| t.name == name) {
        return Ok(i);
    }
    let p = spec
        .particles
        .get(particle)
        .ok_or_else(|| RunError::Lower(format!("unknown particle `{particle}`")))?;
    let shape = match &p.shape {
        check::Shape::Sphere { radius } => dem::Shape::Sphere { radius: radius * k },
        check::Shape::Cylinder {
            length,
            diameter,
            spheres,
        } => dem::Shape::cylinder(length * k, diameter * k, *spheres as usize),
        check::Shape::Clump { spheres } => dem::Shape::Clump {
            spheres: spheres
                .iter()
                .map(|(o, rad)| (o.map(|x| x * k), rad * k))
                .collect(),
        },
    };
    let material = spec
        .materials
        .get_index_of(&p.material)
        .ok_or_else(|| RunError::Lower(format!("unknown material `{}`", p.material)))?;
    templates.push(dem::Template {
        name,
        material,
        shape,
    });
    Ok(templates.len() - 1)
}

fn geom(name: &str) -> impl Fn(crate::dem::geometry::GeometryError) -> RunError + '_ {
    move |e| RunError::Lower(format!("body `{name}`: {e}"))
}

/// The spec's motions (at most one translation and one rotation, over the same interval)
/// as one rigid motion.
fn motion(ms: &[check::Motion]) -> Result<Option<Motion>, String> {
    let mut out: Option<Motion> = None;
    for m in ms {
        let (v, w, pivot, start, stop) = match *m {
            check::Motion::Translate {
                velocity,
                start,
                stop,
            } => (
                velocity,
                [0.0; 3],
                [0.0; 3],
                start,
                stop.unwrap_or(f64::INFINITY),
            ),
            check::Motion::Rotate {
                axis,
                speed,
                pivot,
                start,
                stop,
            } => (
                [0.0; 3],
                axis.map(|a| a * speed),
                pivot,
                start,
                stop.unwrap_or(f64::INFINITY),
            ),
        };
        match &mut out {
            None => {
                out = Some(Motion {
                    velocity: v.into(),
                    angular_velocity: w.into(),
                    pivot: pivot.into(),
                    start,
                    end: stop,
                })
            }
            Some(o) if o.start == start && o.end == stop => {
                o.velocity += Vector3::from(v);
                if w != [0.0; 3] {
                    if o.angular_velocity != Vector3::zeros() {
                        return Err("two rotations: give one `rotate` per body".into());
                    }
                    o.angular_velocity = w.into();
                    o.pivot = pivot.into();
                }
            }
            Some(_) => return Err(
                "a translation and a rotation over different time intervals are not supported yet"
                    .into(),
            ),
        }
    }
    Ok(out)
}

fn bounding_radius(s: &dem::Shape) -> f64 {
    match s {
        dem::Shape::Sphere { radius } => *radius,
        dem::Shape::Clump { spheres } => spheres
            .iter()
            .map(|(o, r)| (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt() + r)
            .fold(0.0, f64::max),
    }
}

/// The insertion region of a factory. `BODY.top` is a slab just inside the body's top
/// opening, narrowed so a particle of bounding radius `rmax` fits without touching the wall.
fn factory_region(
    reg: &SpecRegion,
    test: &check::Test,
    req: &RunRequest,
    rmax: f64,
) -> Result<dem::Region, String> {
    let r = |v: &check::Val| resolve(v, req);
    match reg {
        SpecRegion::Box { min, max } => Ok(dem::Region::Box {
            min: min.clone().map(|v| r(&v)),
            max: max.clone().map(|v| r(&v)),
        }),
        SpecRegion::Cylinder {
            at,
            diameter,
            height,
        } => {
            let p = at.clone().map(|v| r(&v));
            Ok(dem::Region::Cylinder {
                centre: [p[0], p[1]],
                radius: r(diameter) / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height),
            })
        }
        SpecRegion::TopOf { body } => {
            let b = test
                .bodies
                .get(body)
                .ok_or_else(|| format!("unknown body `{body}`"))?;
            let p = b.position.clone().map(|v| r(&v));
            let (radius_at, height): (Box<dyn Fn(f64) -> f64>, f64) = match &b.shape {
                BodyShape::Cone {
                    top,
                    bottom,
                    height,
                } => {
                    let (t, bt, h) = (r(top) / 2.0, r(bottom) / 2.0, r(height));
                    (Box::new(move |z| bt + (t - bt) * z / h), h)
                }
                BodyShape::Cylinder {
                    diameter, height, ..
                } => {
                    let d = r(diameter) / 2.0;
                    (Box::new(move |_| d), r(height))
                }
                BodyShape::Box { size, .. } => {
                    let s = size.clone().map(|v| r(&v));
                    let half = s[0].min(s[1]) / 2.0;
                    (Box::new(move |_| half), s[2])
                }
                _ => return Err(format!("body `{body}` has no top opening")),
            };
            // A slab four particle sizes deep (at most a fifth of the body), below the rim.
            let depth = (8.0 * rmax).min(0.2 * height);
            let z_max = height - rmax;
            let z_min = (z_max - depth).max(rmax);
            let radius = radius_at(z_min).min(radius_at(z_max)) - 1.5 * rmax;
            if radius <= 0.0 || z_max <= z_min {
                return Err(format!(
                    "the top of `{body}` is too small for particles of radius {:.3} mm",
                    rmax * 1e3
                ));
            }
            Ok(dem::Region::Cylinder {
                centre: [p[0], p[1]],
                radius,
                z_min: p[2] + z_min,
                z_max: p[2] + z_max,
            })
        }
    }
}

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
    run_sampled(spec, req, meshes, threads, clock, None).map(|(out, _)| out)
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
    run_sampled(spec, req, meshes, threads, clock, Some(every))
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
    let mut end = end_criteria(test, req)?;
    let mut scene = scene;
    if end.is_active() {
        // The settling of the scene (every particle) gives way to the test's own criteria.
        scene.run.settle = None;
    }
    let result = dem::simulate_until(&scene, &opts, clock, &mut |sim| end.check(sim))?;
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

/// The options each repose-angle response of `req`'s test measures its pile with, by
/// response name (for drawing the pile: `calib sim --plot`).
pub fn repose_settings(spec: &Spec, req: &RunRequest) -> Vec<(String, ReposeOptions)> {
    let Some(test) = spec.tests.get(&req.test) else {
        return Vec::new();
    };
    test.responses
        .iter()
        .filter_map(|(name, resp)| match resp {
            Response::ReposeAngle { on } => {
                let (region, _) = body_region(test, on, req).ok()?;
                Some((name.clone(), repose_options(test, on, &region, req)))
            }
            _ => None,
        })
        .collect()
}

/// What a run measured (SI, by response name, in the test's order): each response fails
/// alone, with its reason.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Responses {
    pub values: IndexMap<String, f64>,
    /// The uncertainty of a response where its function gives one.
    pub uncertainties: IndexMap<String, f64>,
    /// Responses that could not be measured, and why.
    pub failed: IndexMap<String, String>,
    /// Bodies in flight at the end (see [`response::without_flying`]), left out of the
    /// responses of the particle state (repose angle, pile height, mass, bulk density).
    pub in_flight: usize,
}

/// The test's responses from the final particle state `snap` and the intermediate
/// `snapshots` (time order) of a run of `req`, whichever engine produced them. A
/// response that cannot be measured is recorded in [`Responses::failed`]; the others
/// are still measured. Errors only for a request naming no test of the spec.
pub fn responses<S: Borrow<Snapshot>>(
    spec: &Spec,
    req: &RunRequest,
    snap: &Snapshot,
    snapshots: &[S],
) -> Result<Responses, RunError> {
    let test = spec
        .tests
        .get(&req.test)
        .ok_or_else(|| RunError::Lower(format!("unknown test `{}`", req.test)))?;
    let (steady, in_flight) = response::without_flying(snap, response::FLIGHT_SPEED);
    let mut out = Responses {
        in_flight,
        ..Responses::default()
    };
    for (name, resp) in &test.responses {
        match response_of(test, req, resp, snap, &steady, snapshots) {
            Ok((value, unc)) => {
                out.values.insert(name.clone(), value);
                if let Some(u) = unc {
                    out.uncertainties.insert(name.clone(), u);
                }
            }
            Err(why) => {
                out.failed.insert(name.clone(), why);
            }
        }
    }
    Ok(out)
}

/// One response: (value, uncertainty) in SI, or why it cannot be measured. `steady` is
/// `snap` without the bodies in flight.
fn response_of<S: Borrow<Snapshot>>(
    test: &check::Test,
    req: &RunRequest,
    resp: &Response,
    snap: &Snapshot,
    steady: &Snapshot,
    snapshots: &[S],
) -> Result<(f64, Option<f64>), String> {
    let err = |e: response::ResponseError| e.to_string();
    let (value, unc) = match resp {
        Response::ReposeAngle { on } => {
            let (region, _) = body_region(test, on, req)?;
            let opts = repose_options(test, on, &region, req);
            let a = response::repose_angle(steady, &opts).map_err(err)?;
            (a.angle, Some(a.uncertainty))
        }
        Response::PileHeight { on } => {
            let (region, floor) = body_region(test, on, req)?;
            let h = response::pile_height(steady, Some(floor), Some(&unbounded_above(region)))
                .map_err(err)?;
            (h, None)
        }
        Response::MassIn { body } => {
            let (region, _) = body_region(test, body, req)?;
            (
                response::mass_in_region(steady, &region).map_err(err)?,
                None,
            )
        }
        Response::BulkDensity { body } => {
            let (region, _) = body_region(test, body, req)?;
            let rho =
                response::bulk_density(steady, &region, BulkVolume::Container).map_err(err)?;
            (rho, None)
        }
        Response::DischargeRate { body, start, end } => {
            let outlet = resolve(&test.bodies[body].position[2], req);
            let at = |t: f64| {
                snapshots
                    .iter()
                    .map(Borrow::borrow)
                    .min_by(|a, b| (a.time - t).abs().total_cmp(&(b.time - t).abs()))
            };
            match (at(*start), at(*end)) {
                (Some(a), Some(b)) if b.time > a.time => (
                    response::discharge_rate_between(a, b, outlet).map_err(err)?,
                    None,
                ),
                _ => {
                    return Err(format!(
                        "the run ended at {:.3} s, before the window {start} s .. {end} s",
                        snap.time
                    ))
                }
            }
        }
        Response::KineticEnergy => (response::kinetic_energy(snap).map_err(err)?, None),
    };
    if !value.is_finite() {
        return Err("not a finite value".into());
    }
    Ok((value, unc))
}

/// How a run of `test` that another engine ran to `simulated` s ended, judged from its
/// time: before its maximum it settled (or converged); at it, unsettled.
pub fn ended_at(test: &check::Test, req: &RunRequest, simulated: f64, dt: f64) -> Ended {
    let max = resolve(&test.run.max_time, req);
    let early = simulated + 2.0 * dt < max;
    match (&test.run.settle, &test.run.converge) {
        (None, None) => Ended::EndTime,
        (_, Some(_)) if early => Ended::Converged,
        _ if early => Ended::Settled,
        _ => Ended::Unsettled,
    }
}

/// The end criteria of a run of `test`: settling where the responses measure (or where
/// `settled(on ...)` says), convergence of a response, the sink.
fn end_criteria<'a>(test: &'a check::Test, req: &'a RunRequest) -> Result<End<'a>, RunError> {
    let r = |v: &check::Val| resolve(v, req);
    let column = |body: &str| body_region(test, body, req).map(|(g, _)| unbounded_above(g));
    let settle = match &test.run.settle {
        None => None,
        Some(s) => {
            let regions = match &s.on {
                Some(check::SettleOn::All) => Vec::new(),
                Some(check::SettleOn::Body(b)) => {
                    vec![column(b).map_err(|m| RunError::Lower(format!("settled(on {b}): {m}")))?]
                }
                // Where the responses measure: the columns over their bodies, when every
                // response measures one and each is a primitive; else every particle.
                None => test
                    .responses
                    .values()
                    .map(|resp| match resp {
                        Response::ReposeAngle { on } | Response::PileHeight { on } => {
                            column(on).ok()
                        }
                        Response::MassIn { body } | Response::BulkDensity { body } => {
                            column(body).ok()
                        }
                        Response::DischargeRate { .. } | Response::KineticEnergy => None,
                    })
                    .collect::<Option<Vec<Region>>>()
                    .unwrap_or_default(),
            };
            Some(end::SettleIn {
                threshold: 0.5 * s.speed * s.speed,
                window: s.window,
                regions,
            })
        }
    };
    let converge = match &test.run.converge {
        None => None,
        Some(c) => {
            let resp = test.responses.get(&c.response).ok_or_else(|| {
                RunError::Lower(format!("converged: unknown response `{}`", c.response))
            })?;
            let none: &[Snapshot] = &[];
            Some(end::Converge {
                measure: Box::new(move |snap: &Snapshot| {
                    let (steady, _) = response::without_flying(snap, response::FLIGHT_SPEED);
                    response_of(test, req, resp, snap, &steady, none)
                        .ok()
                        .map(|(v, _)| v)
                }),
                within: c.within,
                over: c.over,
                every: c.over / 10.0,
            })
        }
    };
    let sink = match &test.run.sink {
        None => None,
        Some(check::Sink::Below { z }) => Some(end::Sink::Below(r(z))),
        Some(check::Sink::Region { region }) => {
            // The same region as a factory's (its lowering), as a response region.
            let lowered = factory_region(region, test, req, 0.0)
                .map_err(|m| RunError::Lower(format!("sink: {m}")))?;
            Some(end::Sink::Region(match lowered {
                dem::Region::Box { min, max } => Region::Box { min, max },
                dem::Region::Cylinder {
                    centre,
                    radius,
                    z_min,
                    z_max,
                } => Region::Cylinder {
                    axis: centre,
                    radius,
                    z_min,
                    z_max,
                },
            }))
        }
    };
    Ok(End::new(settle, converge, sink))
}

/// The volume a body encloses as a response region, and its floor height.
fn body_region(test: &check::Test, body: &str, req: &RunRequest) -> Result<(Region, f64), String> {
    let r = |v: &check::Val| resolve(v, req);
    let b = test
        .bodies
        .get(body)
        .ok_or_else(|| format!("unknown body `{body}`"))?;
    let p = b.position.clone().map(|v| r(&v));
    match &b.shape {
        BodyShape::Cylinder {
            diameter, height, ..
        } => Ok((
            Region::Cylinder {
                axis: [p[0], p[1]],
                radius: r(diameter) / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height),
            },
            p[2],
        )),
        BodyShape::Box { size, .. } => {
            let s = size.clone().map(|v| r(&v));
            Ok((
                Region::Box {
                    min: [p[0] - s[0] / 2.0, p[1] - s[1] / 2.0, p[2]],
                    max: [p[0] + s[0] / 2.0, p[1] + s[1] / 2.0, p[2] + s[2]],
                },
                p[2],
            ))
        }
        BodyShape::Cone { top, height, .. } => Ok((
            Region::Cylinder {
                axis: [p[0], p[1]],
                radius: r(top) / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height),
            },
            p[2],
        )),
        BodyShape::Plane => Ok((
            Region::Box {
                min: [-1e3, -1e3, p[2]],
                max: [1e3, 1e3, p[2] + 1e3],
            },
            p[2],
        )),
        BodyShape::Mesh { .. } => Err(format!(
            "responses on mesh body `{body}` are not supported yet: measure on a primitive body"
        )),
    }
}

/// The pile on a container rises above its rim: extend the region upwards.
fn unbounded_above(r: Region) -> Region {
    match r {
        Region::Cylinder {
            axis,
            radius,
            z_min,
            ..
        } => Region::Cylinder {
            axis,
            radius,
            z_min,
            z_max: z_min + 1e3,
        },
        Region::Box { min, max } => Region::Box {
            min,
            max: [max[0], max[1], min[2] + 1e3],
        },
    }
}

/// The repose angle of the pile on `on`: about its axis, above its floor, within its
/// radius, and below the outlet of any funnel above it (particles still in the funnel are
/// not part of the pile).
fn repose_options(
    test: &check::Test,
    on: &str,
    region: &Region,
    req: &RunRequest,
) -> ReposeOptions {
    let (axis, radius, floor) = match *region {
        Region::Cylinder {
            axis,
            radius,
            z_min,
            ..
        } => (Some(axis), Some(radius), z_min),
        Region::Box { min, max } => (
            Some([(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0]),
            Some((max[0] - min[0]).min(max[1] - min[1]) / 2.0),
            min[2],
        ),
    };
    let outlet = test
        .bodies
        .iter()
        .filter(|(n, b)| *n != on && matches!(b.shape, BodyShape::Cone { .. }))
        .map(|(_, b)| resolve(&b.position[2], req))
        .filter(|z| *z > floor)
        .fold(None, |a: Option<f64>, z| Some(a.map_or(z, |a| a.min(z))));
    ReposeOptions {
        axis,
        floor: Some(floor),
        max_radius: radius,
        max_height: outlet,
        ..ReposeOptions::default()
    }
}
