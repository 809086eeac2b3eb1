//! Responses: what a run measured, from its final (and intermediate) snapshots, whichever
//! engine produced them; each response fails alone, with its reason.

use super::RunError;
use crate::check::{self, BodyShape, Response, Spec};
use crate::dem::end::Ended;
use crate::dem::response::{self, BulkVolume, Region, ReposeOptions};
use crate::dem::snapshot::Snapshot;
use crate::plan::{resolve, resolve3, RunRequest};
use indexmap::IndexMap;
use std::borrow::Borrow;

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
                Some((name.clone(), repose_options(test, on, &region, req).ok()?))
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
                let why = match (resp, held_in_funnel(test, req, snap)) {
                    (Response::ReposeAngle { .. } | Response::PileHeight { .. }, Some(held)) => {
                        format!("{why}; {held}")
                    }
                    _ => why,
                };
                out.failed.insert(name.clone(), why);
            }
        }
    }
    Ok(out)
}

/// The mean speed (m/s) below which the bodies held in a funnel count as jammed there.
const JAMMED_SPEED: f64 = 0.01;

/// Where a pile too small to measure has gone: a funnel (a cone body) still holding at
/// least a tenth of the mass at the end, said as "N of M bodies (P % of the mass) are
/// still in funnel `F`, at rest: its outlet jammed (…)" or ", still draining …". None when no funnel holds that much.
fn held_in_funnel(test: &check::Test, req: &RunRequest, snap: &Snapshot) -> Option<String> {
    let total: f64 = snap.bodies.iter().map(|b| b.mass).sum();
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    test.bodies
        .iter()
        .filter(|(_, b)| matches!(b.shape, BodyShape::Cone { .. }))
        .filter_map(|(name, _)| {
            let (region, _) = body_region(test, name, req).ok()?;
            let inside: Vec<_> = snap
                .bodies
                .iter()
                .filter(|b| region.contains(&b.position))
                .collect();
            let share = inside.iter().map(|b| b.mass).sum::<f64>() / total;
            let speed = |b: &&crate::dem::snapshot::BodySnap| {
                let v = b.velocity;
                (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
            };
            let mean_speed = inside.iter().map(speed).sum::<f64>() / inside.len().max(1) as f64;
            let why = if mean_speed < JAMMED_SPEED {
                "at rest: its outlet jammed (an outlet under about 6 particle diameters \
                 can arch; widen it, or lower the friction)"
                    .to_string()
            } else {
                format!(
                    "still draining at {:.3} s (mean speed {mean_speed:.2} m/s): the run \
                     ended before the funnel emptied (raise its maximum time)",
                    snap.time
                )
            };
            (share >= 0.1).then(|| {
                format!(
                    "{} of {} bodies ({:.0} % of the mass) are still in funnel `{name}`, {why}",
                    inside.len(),
                    snap.bodies.len(),
                    100.0 * share
                )
            })
        })
        .next()
}

/// One response: (value, uncertainty) in SI, or why it cannot be measured. `steady` is
/// `snap` without the bodies in flight.
pub(super) fn response_of<S: Borrow<Snapshot>>(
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
            let opts = repose_options(test, on, &region, req)?;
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
            let outlet = resolve(&test.bodies[body].position[2], req).map_err(|e| e.to_string())?;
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
pub fn ended_at(
    test: &check::Test,
    req: &RunRequest,
    simulated: f64,
    dt: f64,
) -> Result<Ended, RunError> {
    let max = resolve(&test.run.max_time, req)?;
    let early = simulated + 2.0 * dt < max;
    Ok(match (&test.run.settle, &test.run.converge) {
        (None, None) => Ended::EndTime,
        (_, Some(_)) if early => Ended::Converged,
        _ if early => Ended::Settled,
        _ => Ended::Unsettled,
    })
}

/// The volume a body encloses as a response region, and its floor height.
pub(super) fn body_region(
    test: &check::Test,
    body: &str,
    req: &RunRequest,
) -> Result<(Region, f64), String> {
    let r = |v: &check::Val| resolve(v, req).map_err(|e| e.to_string());
    let b = test
        .bodies
        .get(body)
        .ok_or_else(|| format!("unknown body `{body}`"))?;
    let p = resolve3(&b.position, req).map_err(|e| e.to_string())?;
    match &b.shape {
        BodyShape::Cylinder {
            diameter, height, ..
        } => Ok((
            Region::Cylinder {
                axis: [p[0], p[1]],
                radius: r(diameter)? / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height)?,
            },
            p[2],
        )),
        BodyShape::Box { size, .. } => {
            let s = resolve3(size, req).map_err(|e| e.to_string())?;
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
                radius: r(top)? / 2.0,
                z_min: p[2],
                z_max: p[2] + r(height)?,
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
pub(super) fn unbounded_above(r: Region) -> Region {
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
) -> Result<ReposeOptions, String> {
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
    let mut outlet: Option<f64> = None;
    for (n, b) in &test.bodies {
        if n != on && matches!(b.shape, BodyShape::Cone { .. }) {
            let z = resolve(&b.position[2], req).map_err(|e| e.to_string())?;
            if z > floor {
                outlet = Some(outlet.map_or(z, |a| a.min(z)));
            }
        }
    }
    Ok(ReposeOptions {
        axis,
        floor: Some(floor),
        max_radius: radius,
        max_height: outlet,
        ..ReposeOptions::default()
    })
}
