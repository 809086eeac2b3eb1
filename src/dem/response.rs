//! Response functions: named, pure measurements of a [`Snapshot`] (angle of repose, pile
//! height, mass in a region, bulk density, discharge rate, kinetic energy), in SI units.
//! Failures (no particles, no pile flank, bad input) are errors, never NaN.
//! See `docs/responses.md` for the definitions and how the repose angle compares with the
//! photograph-and-line-fit method of bench tests.

use super::snapshot::{Snapshot, SphereSnap};
use std::f64::consts::{PI, TAU};
use thiserror::Error;

#[derive(Clone, Debug, Error, PartialEq)]
pub enum ResponseError {
    #[error("the snapshot holds no particles")]
    Empty,
    #[error("no particle lies in the region")]
    NoneInRegion,
    #[error("a particle has a non-finite position, velocity, radius or mass")]
    NonFinite,
    #[error("invalid argument: {0}")]
    Invalid(String),
    #[error("no pile flank found: {0}")]
    NoFlank(String),
}

pub type Result<T> = std::result::Result<T, ResponseError>;

/// A measured value (SI) with an uncertainty (one standard deviation or standard error,
/// as documented per function) where one is meaningful.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub value: f64,
    pub uncertainty: Option<f64>,
}

/// A region of space: an axis-aligned box, or a vertical cylinder (axis parallel to z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region {
    Box {
        min: [f64; 3],
        max: [f64; 3],
    },
    Cylinder {
        /// (x, y) of the axis.
        axis: [f64; 2],
        radius: f64,
        z_min: f64,
        z_max: f64,
    },
}

impl Region {
    fn check(&self) -> Result<()> {
        let ok = match *self {
            Region::Box { min, max } => {
                (0..3).all(|k| min[k].is_finite() && max[k].is_finite() && min[k] < max[k])
            }
            Region::Cylinder {
                axis,
                radius,
                z_min,
                z_max,
            } => {
                axis.iter().all(|v| v.is_finite())
                    && radius.is_finite()
                    && radius > 0.0
                    && z_min.is_finite()
                    && z_max.is_finite()
                    && z_min < z_max
            }
        };
        if ok {
            Ok(())
        } else {
            Err(ResponseError::Invalid(format!(
                "empty or non-finite region {self:?}"
            )))
        }
    }

    /// Whether point `p` is inside (boundary included).
    pub fn contains(&self, p: &[f64; 3]) -> bool {
        match *self {
            Region::Box { min, max } => (0..3).all(|k| min[k] <= p[k] && p[k] <= max[k]),
            Region::Cylinder {
                axis,
                radius,
                z_min,
                z_max,
            } => z_min <= p[2] && p[2] <= z_max && (p[0] - axis[0]).hypot(p[1] - axis[1]) <= radius,
        }
    }

    fn z_range(&self) -> (f64, f64) {
        match *self {
            Region::Box { min, max } => (min[2], max[2]),
            Region::Cylinder { z_min, z_max, .. } => (z_min, z_max),
        }
    }

    /// Volume of the part of the region below height `z`, m³.
    pub fn volume_below(&self, z: f64) -> f64 {
        let (lo, hi) = self.z_range();
        let h = (z.min(hi) - lo).max(0.0);
        match *self {
            Region::Box { min, max } => (max[0] - min[0]) * (max[1] - min[1]) * h,
            Region::Cylinder { radius, .. } => PI * radius * radius * h,
        }
    }

    /// Volume of the region, m³.
    pub fn volume(&self) -> f64 {
        self.volume_below(f64::INFINITY)
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn checked_spheres(snap: &Snapshot) -> Result<&[SphereSnap]> {
    if snap.spheres.is_empty() {
        return Err(ResponseError::Empty);
    }
    if snap
        .spheres
        .iter()
        .any(|s| !(finite(&s.centre) && s.radius.is_finite() && s.radius > 0.0))
    {
        return Err(ResponseError::NonFinite);
    }
    Ok(&snap.spheres)
}

fn checked_bodies(snap: &Snapshot) -> Result<()> {
    if snap.bodies.is_empty() {
        return Err(ResponseError::Empty);
    }
    if snap
        .bodies
        .iter()
        .any(|b| !finite(&b.position) || !finite(&b.velocity) || !b.mass.is_finite())
    {
        return Err(ResponseError::NonFinite);
    }
    Ok(())
}

/// A body faster than this (m/s) and touching no other body is in flight: on its way to
/// the pile or bouncing off it, not part of it (10 × the default settling speed).
pub const FLIGHT_SPEED: f64 = 0.05;

/// Two spheres closer than this multiple of their radii's sum count as touching.
const TOUCH: f64 = 1.05;

/// The snapshot without the bodies still in flight — faster than `speed` (m/s) with no
/// sphere within 5 % of touching a sphere of another body — and how many were left out.
/// A body sliding alone on a wall counts as in flight (walls are not in a snapshot).
pub fn without_flying(snap: &Snapshot, speed: f64) -> (Snapshot, usize) {
    let fast: Vec<bool> = snap
        .bodies
        .iter()
        .map(|b| b.velocity.iter().map(|v| v * v).sum::<f64>() > speed * speed)
        .collect();
    if !fast.contains(&true) {
        return (snap.clone(), 0);
    }
    let r_max = snap.spheres.iter().map(|s| s.radius).fold(0.0, f64::max);
    let h = 2.0 * TOUCH * r_max;
    if !(h.is_finite() && h > 0.0) || snap.spheres.iter().any(|s| !finite(&s.centre)) {
        return (snap.clone(), 0);
    }
    let cell = |c: &[f64; 3]| c.map(|x| (x / h).floor() as i64);
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> =
        std::collections::HashMap::new();
    for (k, s) in snap.spheres.iter().enumerate() {
        grid.entry(cell(&s.centre)).or_default().push(k);
    }
    let touching = |s: &SphereSnap| {
        let c = cell(&s.centre);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                        .is_some_and(|v| {
                            v.iter().any(|&j| {
                                let o = &snap.spheres[j];
                                let d2: f64 =
                                    (0..3).map(|k| (o.centre[k] - s.centre[k]).powi(2)).sum();
                                let reach = TOUCH * (o.radius + s.radius);
                                o.body != s.body && d2 < reach * reach
                            })
                        })
                })
            })
        })
    };
    let mut flying = fast.clone();
    for s in &snap.spheres {
        let b = s.body as usize;
        if flying.get(b).copied().unwrap_or(false) && touching(s) {
            flying[b] = false;
        }
    }
    let mut new_index = vec![u32::MAX; snap.bodies.len()];
    let mut bodies = Vec::with_capacity(snap.bodies.len());
    for (k, b) in snap.bodies.iter().enumerate() {
        if !flying[k] {
            new_index[k] = bodies.len() as u32;
            bodies.push(*b);
        }
    }
    let spheres = snap
        .spheres
        .iter()
        .filter_map(|s| {
            let k = *new_index.get(s.body as usize)?;
            (k != u32::MAX).then_some(SphereSnap { body: k, ..*s })
        })
        .collect();
    let left_out = snap.bodies.len() - bodies.len();
    (
        Snapshot {
            time: snap.time,
            spheres,
            bodies,
        },
        left_out,
    )
}

/// Total mass (kg) of the bodies whose centre of mass lies in `region`; 0 when none does.
/// Errors on a snapshot with no bodies.
pub fn mass_in_region(snap: &Snapshot, region: &Region) -> Result<f64> {
    region.check()?;
    checked_bodies(snap)?;
    Ok(snap
        .bodies
        .iter()
        .filter(|b| region.contains(&b.position))
        .map(|b| b.mass)
        .sum())
}

/// Which volume [`bulk_density`] divides by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BulkVolume {
    /// The whole container (a filled and struck-off container: the standard poured
    /// bulk-density test).
    Container,
    /// The container up to the fill level: the top of the highest sphere whose body
    /// lies in the container (a container that is not full).
    FillLevel,
}

/// Bulk density (kg/m³): mass of the bodies whose centre of mass is in `container`,
/// divided by the container volume, or by the volume below the fill level.
pub fn bulk_density(snap: &Snapshot, container: &Region, volume: BulkVolume) -> Result<f64> {
    let mass = mass_in_region(snap, container)?;
    let v = match volume {
        BulkVolume::Container => container.volume(),
        BulkVolume::FillLevel => {
            checked_spheres(snap)?;
            let inside = |s: &&SphereSnap| {
                snap.bodies
                    .get(s.body as usize)
                    .is_some_and(|b| container.contains(&b.position))
            };
            let level = snap
                .spheres
                .iter()
                .filter(inside)
                .map(|s| s.centre[2] + s.radius)
                .fold(f64::NEG_INFINITY, f64::max);
            if level == f64::NEG_INFINITY {
                return Err(ResponseError::NoneInRegion);
            }
            container.volume_below(level)
        }
    };
    if v > 0.0 {
        Ok(mass / v)
    } else {
        Err(ResponseError::NoneInRegion)
    }
}

/// Mass (kg) of the bodies whose centre of mass is below the horizontal plane z = `z`.
pub fn mass_below(snap: &Snapshot, z: f64) -> Result<f64> {
    if !z.is_finite() {
        return Err(ResponseError::Invalid(format!("plane height {z}")));
    }
    checked_bodies(snap)?;
    Ok(snap
        .bodies
        .iter()
        .filter(|b| b.position[2] < z)
        .map(|b| b.mass)
        .sum())
}

/// Mass flow rate (kg/s) through the plane z = `plane_z` between two snapshots: the
/// increase of the mass below the plane divided by the time between them.
pub fn discharge_rate_between(a: &Snapshot, b: &Snapshot, plane_z: f64) -> Result<f64> {
    let dt = b.time - a.time;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ResponseError::Invalid(format!(
            "snapshots must be in time order (Δt = {dt} s)"
        )));
    }
    Ok((mass_below(b, plane_z)? - mass_below(a, plane_z)?) / dt)
}

/// Discharge rate (kg/s) from a series of (time s, cumulative mass passed kg): the
/// least-squares slope, with its standard error as uncertainty (from 3 points on).
pub fn discharge_rate(series: &[(f64, f64)]) -> Result<Measured> {
    if series.len() < 2 {
        return Err(ResponseError::Invalid(
            "a discharge rate needs at least 2 (time, mass) points".into(),
        ));
    }
    if series.iter().any(|(t, m)| !t.is_finite() || !m.is_finite()) {
        return Err(ResponseError::NonFinite);
    }
    let n = series.len() as f64;
    let tm = series.iter().map(|p| p.0).sum::<f64>() / n;
    let mm = series.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = series.iter().map(|p| (p.0 - tm).powi(2)).sum();
    if sxx <= 0.0 {
        return Err(ResponseError::Invalid("all times are equal".into()));
    }
    let sxy: f64 = series.iter().map(|p| (p.0 - tm) * (p.1 - mm)).sum();
    let slope = sxy / sxx;
    if !slope.is_finite() {
        return Err(ResponseError::NonFinite);
    }
    let uncertainty = (series.len() > 2).then(|| {
        let ssr: f64 = series
            .iter()
            .map(|p| (p.1 - mm - slope * (p.0 - tm)).powi(2))
            .sum();
        (ssr / (n - 2.0) / sxx).sqrt()
    });
    Ok(Measured {
        value: slope,
        uncertainty,
    })
}

/// Translational kinetic energy Σ ½ m |v|² of all bodies, J. (Rotational energy needs
/// the inertia tensors, which a snapshot does not carry.)
pub fn kinetic_energy(snap: &Snapshot) -> Result<f64> {
    checked_bodies(snap)?;
    Ok(snap
        .bodies
        .iter()
        .map(|b| 0.5 * b.mass * b.velocity.iter().map(|v| v * v).sum::<f64>())
        .sum())
}

/// Height (m) of the pile: the top of the highest sphere above `floor` (default: the
/// bottom of the lowest sphere), counting only spheres whose centre is in `region` if
/// given.
pub fn pile_height(snap: &Snapshot, floor: Option<f64>, region: Option<&Region>) -> Result<f64> {
    let spheres = checked_spheres(snap)?;
    if let Some(r) = region {
        r.check()?;
    }
    let selected = spheres
        .iter()
        .filter(|s| region.iter().all(|r| r.contains(&s.centre)));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in selected {
        lo = lo.min(s.centre[2] - s.radius);
        hi = hi.max(s.centre[2] + s.radius);
    }
    if hi == f64::NEG_INFINITY {
        return Err(ResponseError::NoneInRegion);
    }
    let floor = floor.unwrap_or(lo);
    if !floor.is_finite() {
        return Err(ResponseError::Invalid(format!("floor height {floor}")));
    }
    Ok((hi - floor).max(0.0))
}

/// Settings of [`repose_angle`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReposeOptions {
    /// (x, y) of the vertical pile axis; `None`: the volume-weighted centroid of the
    /// spheres (pass the container axis when the pile sits on one).
    pub axis: Option<[f64; 2]>,
    /// Height of the floor the pile rests on; `None`: the bottom of the lowest sphere.
    pub floor: Option<f64>,
    /// Only spheres within this horizontal distance of the axis count (e.g. the radius of
    /// the base plate), `None`: all.
    pub max_radius: Option<f64>,
    /// Only spheres whose centre is below this height count (e.g. leave out particles
    /// still held in the funnel above the pile), `None`: all.
    pub max_height: Option<f64>,
    /// Number of azimuth sectors of the radial profile (2 to 3600).
    pub sectors: usize,
    /// Width of the radial (and side-view) bins; `None`: the mean sphere diameter.
    pub bin_width: Option<f64>,
    /// Direction the side view looks along, as an azimuth (rad) from +x: 0 looks along
    /// +y, so the image's horizontal axis is x (left = −x, right = +x).
    pub view_azimuth: f64,
}

impl Default for ReposeOptions {
    fn default() -> Self {
        ReposeOptions {
            axis: None,
            floor: None,
            max_radius: None,
            max_height: None,
            sectors: 8,
            bin_width: None,
            view_azimuth: 0.0,
        }
    }
}

/// A pile lower than this many mean sphere diameters has no measurable flank.
pub const MIN_PILE_DIAMETERS: f64 = 4.0;
/// The flank line is fitted over at least this many profile points, spanning at least
/// this many mean grain diameters of radius (bin widths included).
pub const MIN_FLANK_BINS: usize = 4;
pub const MIN_FLANK_DIAMETERS: f64 = 4.0;
/// Outer profile points lower than this many diameters above the floor are the foot (the
/// run-out layer of single grains) and are left out.
pub const FOOT_DIAMETERS: f64 = 1.5;

/// The angle of repose of a pile (radians) and its parts.
#[derive(Clone, Debug, PartialEq)]
pub struct ReposeAngle {
    /// Mean of the sector angles, rad: the response value.
    pub angle: f64,
    /// Standard uncertainty of `angle`, rad: the standard error of the mean over sectors
    /// combined (root sum of squares) with the standard error of the slope of the
    /// least-squares line through the mean flank profile.
    pub uncertainty: f64,
    /// Sample standard deviation of the sector angles (0 with one sector), rad: the
    /// azimuthal non-uniformity of the pile.
    pub spread: f64,
    /// Angle of each azimuth sector, rad (`None`: fewer than 3 flank points, or a profile
    /// that does not descend, in the sector). Sector k spans azimuths
    /// [k, k + 1) · 2π / sectors from +x.
    pub sectors: Vec<Option<f64>>,
    /// Left and right flanks of the side silhouette (as a photograph), rad.
    pub left: Option<f64>,
    pub right: Option<f64>,
    /// Pile height above the floor, m.
    pub height: f64,
    /// Radial range (m from the axis) of the flank that was fitted: from the end of the
    /// cap to the start of the foot.
    pub flank: [f64; 2],
    /// The pile axis used, (x, y) m.
    pub axis: [f64; 2],
    /// The mean radial profile the flank was found on: (radius from the axis, height
    /// above the floor) per radial bin, m.
    pub profile: Vec<[f64; 2]>,
    /// The floor height used, m.
    pub floor: f64,
}

impl ReposeAngle {
    /// The mean of the left and right silhouette angles: the analogue of the
    /// photograph-and-line-fit measurement. `None` when a side has no flank.
    pub fn side_mean(&self) -> Option<f64> {
        Some((self.left? + self.right?) / 2.0)
    }

    pub fn as_measured(&self) -> Measured {
        Measured {
            value: self.angle,
            uncertainty: Some(self.uncertainty),
        }
    }
}

/// Theil–Sen slope: the median of the slopes of all pairs of points with distinct x.
fn theil_sen(points: &[(f64, f64)]) -> Option<f64> {
    let mut slopes = Vec::with_capacity(points.len() * points.len() / 2);
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            let dx = b.0 - a.0;
            if dx.abs() > 1e-12 * (a.0.abs() + b.0.abs() + 1e-300) {
                slopes.push((b.1 - a.1) / dx);
            }
        }
    }
    if slopes.is_empty() {
        return None;
    }
    slopes.sort_by(f64::total_cmp);
    let m = slopes.len();
    Some(if m % 2 == 1 {
        slopes[m / 2]
    } else {
        (slopes[m / 2 - 1] + slopes[m / 2]) / 2.0
    })
}

/// Least-squares line y = a + s x: (s, standard error of s); the error is infinite with
/// fewer than 3 points.
fn least_squares(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let s = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let se = if points.len() > 2 {
        let ssr: f64 = points
            .iter()
            .map(|p| (p.1 - my - s * (p.0 - mx)).powi(2))
            .sum();
        (ssr / (n - 2.0) / sxx).sqrt()
    } else {
        f64::INFINITY
    };
    Some((s, se))
}

/// Sum of squared residuals of the continuous two-piece line with its knot at `x[knot]`
/// (cap for x < knot, flank beyond; `knot` 0: one line) fitted to `pts` by least squares,
/// and the (cap, flank) slopes.
fn hinge_fit(pts: &[(f64, f64)], knot: usize) -> Option<(f64, f64, f64)> {
    let t = pts[knot].0;
    let basis = |x: f64| [1.0, x, (x - t).max(0.0)];
    let m = if knot == 0 { 2 } else { 3 };
    let mut a = [[0.0; 4]; 3];
    for &(x, y) in pts {
        let b = basis(x);
        for i in 0..m {
            for j in 0..m {
                a[i][j] += b[i] * b[j];
            }
            a[i][3] += b[i] * y;
        }
    }
    // Gauss–Jordan with partial pivoting on the m × m normal equations.
    for c in 0..m {
        let p = (c..m).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        for r in 0..m {
            if r != c {
                let f = a[r][c] / a[c][c];
                let pivot = a[c];
                for (x, p) in a[r].iter_mut().zip(pivot) {
                    *x -= f * p;
                }
            }
        }
    }
    let coef: Vec<f64> = (0..m).map(|i| a[i][3] / a[i][i]).collect();
    let ssr = pts
        .iter()
        .map(|&(x, y)| {
            let b = basis(x);
            let f: f64 = (0..m).map(|i| coef[i] * b[i]).sum();
            (f - y).powi(2)
        })
        .sum::<f64>();
    let cap = coef[1];
    let flank = if knot == 0 { cap } else { cap + coef[2] };
    (ssr.is_finite() && flank.is_finite()).then_some((ssr, cap, flank))
}

/// The flank of a mean radial profile (points in order of radius, heights above the
/// floor): the indices [i, j] of its first and last point. The foot is the outer points
/// lower than [`FOOT_DIAMETERS`] diameters; the cap is found by shape: a continuous
/// two-piece line (cap, flank) is fitted with its knot at each profile point in turn, the
/// flank keeping at least [`MIN_FLANK_BINS`] points over [`MIN_FLANK_DIAMETERS`] grain
/// diameters (bins of width `w`), descending, and steeper than the cap; the knot with the
/// least squared residual ends the cap.
fn find_flank(pts: &[(f64, f64)], d: f64, w: f64) -> std::result::Result<(usize, usize), String> {
    let mut m = pts.len();
    while m > 0 && pts[m - 1].1 < FOOT_DIAMETERS * d {
        m -= 1;
    }
    if m < MIN_FLANK_BINS || pts[m - 1].0 - pts[0].0 + w < MIN_FLANK_DIAMETERS * d {
        return Err(format!(
            "the surface profile above the foot has {m} radial bins over {:.1} grain \
             diameters, fewer than {MIN_FLANK_BINS} over {MIN_FLANK_DIAMETERS}",
            if m > 0 {
                (pts[m - 1].0 - pts[0].0 + w) / d
            } else {
                0.0
            }
        ));
    }
    let body = &pts[..m];
    let mut best: Option<(f64, usize)> = None;
    for knot in 0..=m - MIN_FLANK_BINS {
        if body[m - 1].0 - body[knot].0 + w < MIN_FLANK_DIAMETERS * d {
            break;
        }
        if let Some((ssr, cap, flank)) = hinge_fit(body, knot) {
            if flank < 0.0 && (knot == 0 || cap > flank) && best.is_none_or(|b| ssr < b.0) {
                best = Some((ssr, knot));
            }
        }
    }
    match best {
        Some((_, i)) => Ok((i, m - 1)),
        None => Err("the surface profile does not descend away from the axis".into()),
    }
}

fn fit_angle(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 3 {
        return None;
    }
    theil_sen(points).filter(|s| *s < 0.0).map(|s| (-s).atan())
}

/// Angle of repose of the pile formed by the spheres of `snap`.
///
/// The free surface is sampled as radial profiles around the vertical pile axis: the
/// horizontal plane is split into `sectors` azimuth sectors and radial bins (one grain
/// diameter by default); in each bin the highest sphere top (z + r) is the surface height
/// at that sphere's radius. Near the axis a sector is narrower than a grain, so each
/// sector's profile also takes the spheres within one diameter of its centre line (a
/// strip at least two grains wide): no bin holds only buried spheres. The mean of the
/// sector profiles, bin by bin, gives the pile's profile, on which the flank is found by
/// shape (see [`find_flank`]): the foot (outer points under 1.5 diameters) and the cap
/// (inside the knot of the best two-piece line) are left out. Each sector's points in the
/// flank's radial range are fitted with a Theil–Sen line and the sector angle is
/// atan(−slope) (a sector whose profile does not descend has none). The value is the mean
/// over sectors; see [`ReposeAngle::uncertainty`]. The same fit on the side silhouette
/// (the projection on the vertical plane of `view_azimuth`) over the same range gives
/// the left and right angles a photograph would show.
///
/// Errors: a pile lower than [`MIN_PILE_DIAMETERS`] mean diameters, a profile with no
/// descending flank of [`MIN_FLANK_DIAMETERS`] diameters, or fewer than half the sectors with a flank angle.
pub fn repose_angle(snap: &Snapshot, opts: &ReposeOptions) -> Result<ReposeAngle> {
    let bad = |what: &str| Err(ResponseError::Invalid(what.to_string()));
    let all: Vec<&SphereSnap> = match opts.max_height {
        Some(z) if z.is_finite() => checked_spheres(snap)?
            .iter()
            .filter(|s| s.centre[2] < z)
            .collect(),
        Some(_) => return bad("non-finite max height"),
        None => checked_spheres(snap)?.iter().collect(),
    };
    if all.is_empty() {
        return Err(ResponseError::NoneInRegion);
    }
    if !(2..=3600).contains(&opts.sectors) {
        return bad("between 2 and 3600 sectors");
    }
    if !opts.view_azimuth.is_finite() {
        return bad("view azimuth must be finite");
    }
    let axis = match opts.axis {
        Some(a) if finite(&a) => a,
        Some(_) => return bad("non-finite pile axis"),
        None => {
            let (mut w, mut x, mut y) = (0.0, 0.0, 0.0);
            for s in &all {
                let v = s.radius.powi(3);
                w += v;
                x += v * s.centre[0];
                y += v * s.centre[1];
            }
            [x / w, y / w]
        }
    };
    let rho = |s: &SphereSnap| (s.centre[0] - axis[0]).hypot(s.centre[1] - axis[1]);
    let spheres: Vec<&SphereSnap> = match opts.max_radius {
        Some(m) if m.is_finite() && m > 0.0 => all.into_iter().filter(|s| rho(s) <= m).collect(),
        Some(_) => return bad("max radius must be finite and > 0"),
        None => all,
    };
    if spheres.is_empty() {
        return Err(ResponseError::NoneInRegion);
    }
    let floor = match opts.floor {
        Some(f) if f.is_finite() => f,
        Some(_) => return bad("non-finite floor"),
        None => spheres
            .iter()
            .map(|s| s.centre[2] - s.radius)
            .fold(f64::INFINITY, f64::min),
    };
    let d = 2.0 * spheres.iter().map(|s| s.radius).sum::<f64>() / spheres.len() as f64;
    let w = match opts.bin_width {
        Some(w) if w.is_finite() && w > 0.0 => w,
        Some(_) => return bad("bin width must be finite and > 0"),
        None => d,
    };
    let top = |s: &SphereSnap| s.centre[2] + s.radius - floor;
    let height = spheres.iter().map(|s| top(s)).fold(0.0, f64::max);
    if height <= 0.0 {
        return Err(ResponseError::NoFlank("the pile has no height".into()));
    }
    if height < MIN_PILE_DIAMETERS * d {
        return Err(ResponseError::NoFlank(format!(
            "the pile is too small to measure: {:.1} mean grain diameters tall \
             ({:.3e} m); a flank needs at least {MIN_PILE_DIAMETERS}",
            height / d,
            height
        )));
    }
    let r_max = spheres.iter().map(|s| rho(s)).fold(0.0, f64::max);
    let n_r = (r_max / w).floor() as usize + 1;
    if n_r > 1_000_000 {
        return bad("bin width too small for the pile size");
    }
    // Radial profile per sector: (radius, top) of the highest sphere per bin.
    let n_s = opts.sectors;
    let mut prof = vec![(f64::NAN, f64::NEG_INFINITY); n_s * n_r];
    // Side silhouette: bins of |u| on each side.
    let mut side = vec![(f64::NAN, f64::NEG_INFINITY); 2 * n_r];
    let (cv, sv) = (opts.view_azimuth.cos(), opts.view_azimuth.sin());
    let half = PI / n_s as f64;
    for s in &spheres {
        let (dx, dy) = (s.centre[0] - axis[0], s.centre[1] - axis[1]);
        let r = dx.hypot(dy);
        let h = top(s);
        let phi = dy.atan2(dx).rem_euclid(TAU);
        let b = ((r / w) as usize).min(n_r - 1);
        let own = ((phi / TAU * n_s as f64) as usize).min(n_s - 1);
        for k in 0..n_s {
            // Angle from the sector's centre line, in (−π, π].
            let dphi = (phi - (k as f64 + 0.5) * 2.0 * half + PI).rem_euclid(TAU) - PI;
            let inside = k == own
                || r < d
                || (dphi.abs() < PI / 2.0 && r * dphi.sin().abs() < d)
                || dphi.abs() <= half;
            if inside {
                let cell = &mut prof[k * n_r + b];
                if h > cell.1 {
                    *cell = (r, h);
                }
            }
        }
        let u = dx * cv + dy * sv;
        let bu = ((u.abs() / w) as usize).min(n_r - 1);
        let cell = &mut side[usize::from(u > 0.0) * n_r + bu];
        if h > cell.1 {
            *cell = (u.abs(), h);
        }
    }
    // Mean profile: bins where at least half the sectors have a point.
    let mut mean = Vec::new();
    for b in 0..n_r {
        let cells: Vec<(f64, f64)> = (0..n_s)
            .map(|k| prof[k * n_r + b])
            .filter(|c| c.0.is_finite())
            .collect();
        if 2 * cells.len() >= n_s {
            let n = cells.len() as f64;
            mean.push((
                cells.iter().map(|c| c.0).sum::<f64>() / n,
                cells.iter().map(|c| c.1).sum::<f64>() / n,
            ));
        }
    }
    let (i, j) = find_flank(&mean, d, w).map_err(ResponseError::NoFlank)?;
    let drop = mean[i].1 - mean[j].1;
    if drop < d {
        return Err(ResponseError::NoFlank(format!(
            "the flank descends only {:.1} grain diameters",
            drop / d
        )));
    }
    let (fit_slope, fit_se) = least_squares(&mean[i..=j])
        .ok_or_else(|| ResponseError::NoFlank("degenerate flank profile".into()))?;
    // Radial range of the flank, out to the middle of the neighbouring bins.
    let r_lo = if i == 0 { 0.0 } else { mean[i].0 - w / 2.0 };
    let r_hi = mean[j].0 + w / 2.0;
    let in_flank = |cells: &[(f64, f64)]| -> Vec<(f64, f64)> {
        cells
            .iter()
            .copied()
            .filter(|&(x, _)| x.is_finite() && x >= r_lo && x <= r_hi)
            .collect()
    };
    let sectors: Vec<Option<f64>> = (0..n_s)
        .map(|k| fit_angle(&in_flank(&prof[k * n_r..(k + 1) * n_r])))
        .collect();
    let left = fit_angle(&in_flank(&side[..n_r]));
    let right = fit_angle(&in_flank(&side[n_r..]));
    let vals: Vec<f64> = sectors.iter().flatten().copied().collect();
    if 2 * vals.len() < n_s {
        return Err(ResponseError::NoFlank(format!(
            "only {} of {n_s} sectors have a descending flank between {r_lo:.3e} and \
             {r_hi:.3e} m from the axis",
            vals.len()
        )));
    }
    let n = vals.len() as f64;
    let angle = vals.iter().sum::<f64>() / n;
    let spread = if vals.len() > 1 {
        (vals.iter().map(|a| (a - angle).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    // Slope error → angle error: d atan(s) = ds / (1 + s²).
    let fit_err = fit_se / (1.0 + fit_slope * fit_slope);
    let uncertainty = (spread * spread / n + fit_err * fit_err).sqrt();
    Ok(ReposeAngle {
        angle,
        uncertainty,
        spread,
        sectors,
        left,
        right,
        height,
        flank: [r_lo, r_hi],
        axis,
        profile: mean.iter().map(|&(r, h)| [r, h]).collect(),
        floor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::snapshot::BodySnap;

    fn body(x: [f64; 3], v: [f64; 3]) -> BodySnap {
        BodySnap {
            position: x,
            velocity: v,
            angular_velocity: [0.0; 3],
            mass: 1e-5,
            kind: 0,
        }
    }

    /// A 7 mm heap of touching 1 mm grains (at rest), and two grains flying above it at
    /// 0.64 m/s (the case of issue #15: an 18 mm "pile"). The pile height leaves the two
    /// out, and says so; counted, they would make it 18 mm.
    #[test]
    fn pile_height_leaves_out_grains_in_flight() {
        let r = 0.5e-3;
        let mut snap = Snapshot::default();
        for k in 0..7 {
            // A column of touching grains, top at 7 mm.
            let c = [0.0, 0.0, r + 2.0 * r * k as f64];
            snap.spheres.push(SphereSnap {
                centre: c,
                radius: r,
                body: snap.bodies.len() as u32,
            });
            snap.bodies.push(body(c, [0.0; 3]));
        }
        for (k, z) in [12e-3, 17.5e-3].iter().enumerate() {
            let c = [1e-3 * k as f64, 0.0, *z];
            snap.spheres.push(SphereSnap {
                centre: c,
                radius: r,
                body: snap.bodies.len() as u32,
            });
            snap.bodies.push(body(c, [0.0, 0.0, -0.64]));
        }
        let all = pile_height(&snap, Some(0.0), None).expect("height");
        assert!((all - 18e-3).abs() < 1e-12, "counted: {all} m");
        let (steady, left_out) = without_flying(&snap, FLIGHT_SPEED);
        assert_eq!(left_out, 2);
        let h = pile_height(&steady, Some(0.0), None).expect("height");
        assert!((h - 7e-3).abs() < 1e-12, "without the flying grains: {h} m");
        // A fast grain touching the heap is part of it (landing, or the heap moving).
        snap.bodies[8].position = [0.0, 0.0, 7e-3 + r];
        snap.spheres[8].centre = [0.0, 0.0, 7e-3 + r];
        let (steady, left_out) = without_flying(&snap, FLIGHT_SPEED);
        assert_eq!(left_out, 1);
        assert_eq!(steady.bodies.len(), 8);
        assert!(steady.spheres.iter().all(|s| (s.body as usize) < 8));
    }
}
