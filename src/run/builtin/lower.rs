//! Lowering: a spec and a run request become a [`dem::Scene`] (materials at the
//! request's parameter point, coarse-grained templates, walls, factories, run control)
//! and the test's end criteria. Pure.

use super::responses::{body_region, response_of, unbounded_above};
use super::Meshes;
use super::RunError;
use crate::check::{self, BodyShape, Caps, Region as SpecRegion, Response, Spec};
use crate::dem::end::{self, End};
use crate::dem::geometry::{BoxWall, Cone, Cylinder, Mesh, Motion, Plane, Surface, WallContact};
use crate::dem::response::{self, Region};
use crate::dem::snapshot::Snapshot;
use crate::dem::{self, Scene};
use crate::plan::{resolve, resolve3, RequestError, RunRequest};
use nalgebra::{UnitQuaternion, Vector3};
use std::sync::Arc;

/// Lower a request into a scene.
pub fn scene(spec: &Spec, req: &RunRequest, meshes: &Meshes) -> Result<Scene, RunError> {
    lower(spec, req, Some(meshes))
}

/// The scene of a request as its identity sees it ([`crate::run::store::run_hash`]): the
/// very lowering of [`scene`], except that a mesh body is its file, the SHA-256 of the
/// file's bytes ([`Spec::mesh_digests`]) and its scale, not its triangles.
pub fn identity_scene(spec: &Spec, req: &RunRequest) -> Result<Scene, RunError> {
    lower(spec, req, None)
}

/// A mesh body in an identity scene: the file it is read from, its bytes' SHA-256 (`None`
/// while the spec's meshes are unread) and its scale. Never simulated: it has no contacts
/// and no extent.
#[derive(Debug)]
struct MeshFile {
    #[allow(dead_code)] // read through Debug, by the identity
    path: String,
    #[allow(dead_code)]
    sha256: Option<String>,
    #[allow(dead_code)]
    scale: f64,
}

impl Surface for MeshFile {
    fn contacts(&self, _: &Vector3<f64>, _: f64, _: f64, _: &mut Vec<WallContact>) {}
    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        (Vector3::zeros(), Vector3::zeros())
    }
}

fn lower(spec: &Spec, req: &RunRequest, meshes: Option<&Meshes>) -> Result<Scene, RunError> {
    let test = spec
        .tests
        .get(&req.test)
        .ok_or_else(|| RunError::Lower(format!("unknown test `{}`", req.test)))?;
    let fid = spec
        .fidelities
        .get(&req.fidelity)
        .ok_or_else(|| RunError::Lower(format!("unknown fidelity `{}`", req.fidelity)))?;
    let r = |v: &check::Val| resolve(v, req);
    let r3 = |v: &[check::Val; 3]| resolve3(v, req);
    let materials: Vec<dem::Material> = spec
        .materials
        .iter()
        .map(|(name, m)| {
            let (density, poisson) = (r(&m.density)?, r(&m.poisson)?);
            Ok(match &m.youngs_modulus {
                Some(e) => dem::Material::from_young(name, density, r(e)?, poisson),
                None => dem::Material {
                    name: name.clone(),
                    density,
                    poisson,
                    shear_modulus: r(&m.shear_modulus)?,
                },
            })
        })
        .collect::<Result<_, RequestError>>()?;
    let mat = |name: &str| {
        spec.materials
            .get_index_of(name)
            .ok_or_else(|| RunError::Lower(format!("unknown material `{name}`")))
    };
    let grain = |material: &str| fid.coarse_grain_of_material(&spec.particles, material);
    let interactions = spec
        .interactions
        .iter()
        .map(|i| {
            Ok(dem::Interaction {
                a: mat(&i.a)?,
                b: mat(&i.b)?,
                restitution: r(&i.restitution)?,
                static_friction: r(&i.static_friction)?,
                rolling_friction: r(&i.rolling_friction)?,
                // Coarse-graining keeps the cohesive stress: γ × k (Radl et al. 2011), k of the
                // coarsest particle type made of either material.
                surface_energy: r(&i.surface_energy)? * grain(&i.a).max(grain(&i.b)),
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
                let s = r3(size)?;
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
                    Cylinder::new(r(diameter)? / 2.0, r(height)?, bottom, top)
                        .map_err(geom(name))?,
                )
            }
            BodyShape::Cone {
                top,
                bottom,
                height,
            } => Arc::new(Cone::funnel(r(top)?, r(bottom)?, r(height)?).map_err(geom(name))?),
            BodyShape::Mesh { path, scale } => match meshes {
                None => Arc::new(MeshFile {
                    path: path.clone(),
                    sha256: spec.mesh_digests.get(path).cloned(),
                    scale: *scale,
                }),
                Some(meshes) => {
                    let bytes = meshes.get(path).ok_or_else(|| {
                        RunError::Lower(format!("body `{name}`: mesh `{path}` was not loaded"))
                    })?;
                    // The run is named by the bytes stamped in the spec: run no others.
                    if let Some(named) = spec.mesh_digests.get(path) {
                        if crate::run::store::digest(bytes) != *named {
                            return Err(RunError::Lower(format!(
                                "body `{name}`: mesh `{path}` is not the file the run is \
                                 named by (it changed after it was read)"
                            )));
                        }
                    }
                    Arc::new(
                        Mesh::from_stl(bytes, *scale)
                            .map_err(|e| RunError::Lower(format!("body `{name}`: {e}")))?,
                    )
                }
            },
        };
        let surface = match &b.rough {
            Some(rough) => rough_layer(name, &b.shape, rough, surface, &r)?,
            None => surface,
        };
        walls.push(dem::WallSpec {
            name: name.clone(),
            surface,
            position: r3(&b.position)?,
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
            let k = r(&feed.scale)? * fid.coarse_grain_for(&feed.particle);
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
                mass: r(&feed.mass)? * fid.mass_scale,
                rate: Some(r(&feed.rate)? * fid.mass_scale),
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
            check::Timestep::Stable(f) => dem::Timestep::Stable(f),
        },
        end_time: r(&run.max_time)?,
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
    r: &dyn Fn(&check::Val) -> Result<f64, RequestError>,
) -> Result<Arc<dyn Surface>, RunError> {
    let spheres = layer_of(name, shape, rough, r)?;
    Ok(Arc::new(
        crate::dem::geometry::FixedSpheres::new(spheres, Some(base))
            .map_err(|m| RunError::Lower(format!("body `{name}`: {m}")))?,
    ))
}

/// The fixed spheres `[x, y, z, r]` of body `name`'s rough layer in the body's frame (as
/// the built-in engine places them), or `None` for a smooth body: what another engine
/// needs to build the same layer (the LIGGGHTS backend's frozen atoms).
pub fn rough_spheres(
    name: &str,
    body: &check::Body,
    req: &RunRequest,
) -> Result<Option<Vec<[f64; 4]>>, RunError> {
    match &body.rough {
        None => Ok(None),
        Some(rough) => layer_of(name, &body.shape, rough, &|v| resolve(v, req)).map(Some),
    }
}

fn layer_of(
    name: &str,
    shape: &BodyShape,
    rough: &check::Rough,
    r: &dyn Fn(&check::Val) -> Result<f64, RequestError>,
) -> Result<Vec<[f64; 4]>, RunError> {
    use crate::dem::geometry::{layer, Face};
    let top = matches!(rough.face, check::Face::Top);
    let face = match shape {
        BodyShape::Cylinder {
            diameter, height, ..
        } => Face::Disc {
            radius: r(diameter)? / 2.0,
            z: if top { r(height)? } else { 0.0 },
        },
        BodyShape::Box { size, .. } => Face::Rect {
            half_x: r(&size[0])? / 2.0,
            half_y: r(&size[1])? / 2.0,
            z: if top { r(&size[2])? } else { 0.0 },
        },
        _ => {
            return Err(RunError::Lower(format!(
                "body `{name}`: only a cylinder or a box can be rough"
            )))
        }
    };
    layer(face, rough.radius, rough.coverage, rough.seed)
        .map_err(|m| RunError::Lower(format!("body `{name}`: {m}")))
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
    let r = |v: &check::Val| resolve(v, req).map_err(|e| e.to_string());
    let r3 = |v: &[check::Val; 3]| resolve3(v, req).map_err(|e| e.to_string());
    match reg {
        SpecRegion::Box { min, max } => Ok(dem::Region::Box {
            min: r3(min)?,
            max: r3(max)?,
        }),
        SpecRegion::Cylinder {
            at,
            diameter,
            height,
        } => {
            let p = r3(at)?;
            Ok(dem::Region::Cylinder {
                centre: [p[0], p[1]],
                radius: r(diameter)? / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height)?,
            })
        }
        SpecRegion::TopOf { body } => {
            let b = test
                .bodies
                .get(body)
                .ok_or_else(|| format!("unknown body `{body}`"))?;
            let p = r3(&b.position)?;
            let (radius_at, height): (Box<dyn Fn(f64) -> f64>, f64) = match &b.shape {
                BodyShape::Cone {
                    top,
                    bottom,
                    height,
                } => {
                    let (t, bt, h) = (r(top)? / 2.0, r(bottom)? / 2.0, r(height)?);
                    (Box::new(move |z| bt + (t - bt) * z / h), h)
                }
                BodyShape::Cylinder {
                    diameter, height, ..
                } => {
                    let d = r(diameter)? / 2.0;
                    (Box::new(move |_| d), r(height)?)
                }
                BodyShape::Box { size, .. } => {
                    let s = r3(size)?;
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

/// The end criteria of a run of `test`: settling where the responses measure (or where
/// `settled(on ...)` says), convergence of a response, the sink.
pub fn end_criteria<'a>(test: &'a check::Test, req: &'a RunRequest) -> Result<End<'a>, RunError> {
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
        Some(check::Sink::Below { z }) => Some(end::Sink::Below(r(z)?)),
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
