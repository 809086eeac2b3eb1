//! The pile view (EDEM's protractor view): the final pile seen from the side, its spheres
//! projected on the vertical plane of the view and coloured by height, above its mean
//! radial profile with the fitted flank and the angle of repose. Pure: a [`PileView`]
//! from a snapshot and the measurement made on it (what a campaign keeps of a run's final
//! state), an SVG from the view.

use super::plots::{builder, colour, legend, styled, svg_of, tick, Res, BAR, GREY, SIG};
use super::short;
use crate::dem::response::{ReposeAngle, ReposeOptions};
use crate::dem::snapshot::Snapshot;
use crate::run::campaign::{CalibrateOut, Campaign, StageResult};
use indexmap::IndexMap;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

/// At most this many discs are drawn: one per half-diameter cell of the side view (the
/// picture is the same), then every k-th.
const MAX_DISCS: usize = 4000;

/// The side view's discs: (u, height above the floor, radius), m.
fn side_discs(snap: &Snapshot, opts: &ReposeOptions, a: &ReposeAngle) -> Vec<[f64; 3]> {
    let (c, s) = (opts.view_azimuth.cos(), opts.view_azimuth.sin());
    let kept: Vec<&crate::dem::snapshot::SphereSnap> = snap
        .spheres
        .iter()
        .filter(|p| p.centre.iter().all(|v| v.is_finite()) && p.radius > 0.0)
        .filter(|p| opts.max_height.is_none_or(|z| p.centre[2] < z))
        .filter(|p| {
            opts.max_radius
                .is_none_or(|m| (p.centre[0] - a.axis[0]).hypot(p.centre[1] - a.axis[1]) <= m)
        })
        .collect();
    if kept.is_empty() {
        return Vec::new();
    }
    let d = 2.0 * kept.iter().map(|p| p.radius).sum::<f64>() / kept.len() as f64;
    let cell = d / 2.0;
    let mut seen = std::collections::BTreeMap::new();
    for p in kept {
        let u = (p.centre[0] - a.axis[0]) * c + (p.centre[1] - a.axis[1]) * s;
        let h = p.centre[2] - a.floor;
        let key = ((u / cell).floor() as i64, (h / cell).floor() as i64);
        let e = seen.entry(key).or_insert([u, h, p.radius]);
        if p.radius > e[2] {
            *e = [u, h, p.radius];
        }
    }
    let discs: Vec<[f64; 3]> = seen.into_values().collect();
    let k = discs.len().div_ceil(MAX_DISCS).max(1);
    discs.into_iter().step_by(k).collect()
}

/// What the pile view draws of a run's final state, SI: the side view's discs and the
/// measurement's profile, flank and angle. Small (at most [`MAX_DISCS`] discs) and
/// serialisable, so a campaign can keep it beside the run's record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PileView {
    /// (horizontal position in the view, height above the floor, radius), m.
    pub discs: Vec<[f64; 3]>,
    /// The mean radial profile: (radius from the axis, height above the floor), m.
    pub profile: Vec<[f64; 2]>,
    /// Radial range of the fitted flank, m.
    pub flank: [f64; 2],
    /// The angle of repose and its standard uncertainty, rad.
    pub angle: f64,
    pub uncertainty: f64,
    /// Pile height above the floor, m.
    pub height: f64,
}

impl PileView {
    /// The view of `snap`'s pile as `a` measured it with `opts`.
    pub fn new(snap: &Snapshot, opts: &ReposeOptions, a: &ReposeAngle) -> PileView {
        PileView {
            discs: side_discs(snap, opts, a),
            profile: a.profile.clone(),
            flank: a.flank,
            angle: a.angle,
            uncertainty: a.uncertainty,
            height: a.height,
        }
    }
}

/// The pile of `snap` as `a` measured it with `opts`: side view above, radial profile
/// below; `title` names the run.
pub fn pile_svg(
    snap: &Snapshot,
    opts: &ReposeOptions,
    a: &ReposeAngle,
    title: &str,
) -> Res<String> {
    view_svg(&PileView::new(snap, opts, a), title)
}

/// The SVG of a pile view: side view above, radial profile below; `title` names the run.
pub fn view_svg(a: &PileView, title: &str) -> Res<String> {
    let discs = &a.discs;
    if discs.is_empty() || a.profile.is_empty() {
        return Err("no sphere in the pile".into());
    }
    let finite = discs.iter().flatten().chain(a.profile.iter().flatten());
    if !finite
        .chain(&a.flank)
        .chain([&a.angle, &a.uncertainty, &a.height])
        .all(|v| v.is_finite())
    {
        return Err("a value of the pile is not finite".into());
    }
    let mm = 1e3;
    let r_max = discs
        .iter()
        .map(|p| p[0].abs() + p[2])
        .chain(a.profile.iter().map(|p| p[0]))
        .fold(0.0f64, f64::max)
        * mm
        * 1.05;
    let h_max = discs
        .iter()
        .map(|p| p[1] + p[2])
        .fold(0.0f64, f64::max)
        .max(a.height)
        * mm
        * 1.1;
    if !(r_max > 0.0 && h_max > 0.0) {
        return Err("the pile has no extent".into());
    }
    // The flank's points and their centroid: the drawn flank line has the measured angle
    // and passes through it.
    let flank: Vec<[f64; 2]> = a
        .profile
        .iter()
        .filter(|p| p[0] >= a.flank[0] && p[0] <= a.flank[1])
        .map(|p| [p[0] * mm, p[1] * mm])
        .collect();
    let centroid = if flank.is_empty() {
        None
    } else {
        let n = flank.len() as f64;
        Some((
            flank.iter().map(|p| p[0]).sum::<f64>() / n,
            flank.iter().map(|p| p[1]).sum::<f64>() / n,
        ))
    };
    let slope = a.angle.tan();
    let line = |r0: f64, r1: f64| -> Option<[(f64, f64); 2]> {
        let (rc, hc) = centroid?;
        Some([(r0, hc - slope * (r0 - rc)), (r1, hc - slope * (r1 - rc))])
    };
    let deg = a.angle.to_degrees();
    let u_deg = a.uncertainty.to_degrees();
    let angle_text = format!(
        "angle of repose {}° ± {}°",
        short((deg * 100.0).round() / 100.0),
        short((u_deg * 100.0).round() / 100.0)
    );
    svg_of(|root| {
        let (top, bottom) = root.split_vertically(250);
        // One scale on both axes of the side view (the angle as seen): the plot area is
        // about (760 − 89) × (250 − 91) pixels.
        let (w, h) = (top.dim_in_pixel().0 as f64 - 89.0, 159.0);
        let scale = (w / (2.0 * r_max)).min(h / h_max);
        let (half_w, side_h) = (w / scale / 2.0, h / scale);
        let mut side = builder(&top, &format!("{title}: the pile from the side"))
            .x_label_area_size(35)
            .build_cartesian_2d(-half_w..half_w, 0.0..side_h)?;
        styled(&mut side.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("horizontal position in the view (mm)")
            .y_desc("height (mm)")
            .draw()?;
        // The disc radii in pixels: the chart's x scale.
        let (px, _) = side.plotting_area().get_pixel_range();
        let per_mm = (px.end - px.start) as f64 / (2.0 * half_w);
        side.draw_series(discs.iter().map(|p| {
            let t = (p[1] + p[2]) * mm / (a.height * mm).max(1e-12);
            Circle::new(
                (p[0] * mm, p[1] * mm),
                ((p[2] * mm * per_mm).round() as i32).max(1),
                colour(t).filled(),
            )
        }))?;
        for sign in [-1.0, 1.0] {
            if let Some([p, q]) = line(a.flank[0] * mm, a.flank[1] * mm) {
                side.draw_series([PathElement::new(
                    [(sign * p.0, p.1), (sign * q.0, q.1)],
                    SIG.stroke_width(2),
                )])?;
            }
        }
        let mut prof = builder(&bottom, "Mean radial profile and the fitted flank")
            .x_label_area_size(40)
            .build_cartesian_2d(0.0..r_max, 0.0..h_max)?;
        styled(&mut prof.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("distance from the pile axis (mm)")
            .y_desc("height (mm)")
            .draw()?;
        let band = RGBColor(120, 160, 220).mix(0.25);
        prof.draw_series([Rectangle::new(
            [(a.flank[0] * mm, 0.0), (a.flank[1] * mm, h_max)],
            band.filled(),
        )])?
        .label("flank (fitted range)")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], band.filled()));
        prof.draw_series(
            a.profile
                .iter()
                .map(|p| Circle::new((p[0] * mm, p[1] * mm), 3, BAR.filled())),
        )?
        .label("surface height per radial bin")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BAR.filled()));
        if let Some([p, q]) = line(a.flank[0] * mm, a.flank[1] * mm) {
            prof.draw_series([PathElement::new([p, q], SIG.stroke_width(2))])?
                .label(angle_text.clone())
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], SIG.stroke_width(2)));
        }
        prof.draw_series([PathElement::new(
            [(0.0, a.height * mm), (r_max, a.height * mm)],
            GREY.mix(0.6),
        )])?;
        legend(&mut prof, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    })
}

/// A run whose pile a campaign's report shows.
#[derive(Clone, Debug, PartialEq)]
pub struct PileRun {
    /// Index into [`Campaign::runs`].
    pub row: usize,
    /// Its file stem under `plots/`: `pile_<stage>_<n>`, `n` its number in the stage (as
    /// the runs table and runs.csv number it).
    pub stem: String,
    /// What the run is, for the caption.
    pub label: String,
}

/// At most this many runs' piles in a report.
pub const MAX_PILES: usize = 8;

/// The runs whose piles the report shows: the centre run of each surface design and of
/// each calibration's start design (its most central point), and the runs of the last
/// verification (the verify stage's, or the calibration's at its calibrated point). A run
/// is listed once; at most [`MAX_PILES`].
pub fn pile_runs(c: &Campaign) -> Vec<PileRun> {
    let mut picked: Vec<(usize, String)> = Vec::new();
    let rows_of = |stage: &str| -> Vec<usize> {
        (0..c.runs.len())
            .filter(|&i| c.runs[i].stage == stage)
            .collect()
    };
    let at = |stage: &str, point: &IndexMap<String, f64>| -> Vec<usize> {
        rows_of(stage)
            .into_iter()
            .filter(|&i| same_point(&c.runs[i].factors, point))
            .collect()
    };
    for st in &c.stages {
        match st {
            StageResult::Surface {
                factors, design, ..
            } => {
                if let Some(d) = design.iter().find(|d| d.coded.iter().all(|x| *x == 0.0)) {
                    let point = factors
                        .iter()
                        .cloned()
                        .zip(d.natural.iter().copied())
                        .collect();
                    if let Some(&i) = at("surface", &point).first() {
                        picked.push((i, "the centre run of the surface design".into()));
                    }
                }
            }
            StageResult::Calibrate(cal) => {
                let stage = if cal.follow_up {
                    "follow-up"
                } else {
                    "calibrate"
                };
                // The start design's centre: the point it runs twice (for a pure-error
                // estimate), else its most central one.
                let start: Vec<&IndexMap<String, f64>> = cal
                    .history
                    .iter()
                    .filter(|r| r.purpose == crate::calibrate::Purpose::Initial)
                    .map(|r| &r.factors)
                    .collect();
                let twice = start
                    .iter()
                    .find(|p| start.iter().filter(|q| same_point(p, q)).count() > 1);
                let centre = twice.or_else(|| {
                    start
                        .iter()
                        .min_by(|a, b| centrality(a, cal).total_cmp(&centrality(b, cal)))
                });
                if let Some(p) = centre {
                    if let Some(&i) = at(stage, p).first() {
                        picked.push((i, format!("the centre run of the {stage} start design")));
                    }
                }
                if let Some(v) = cal.verifications.last() {
                    let runs = at(stage, &v.factors);
                    let n = runs.len();
                    let what = if v.passed { "passed" } else { "failed" };
                    for (k, i) in runs.into_iter().enumerate() {
                        picked.push((
                            i,
                            format!(
                                "verification run {} of {n} at the {stage} point (the verification {what})",
                                k + 1
                            ),
                        ));
                    }
                }
            }
            StageResult::Verify { passed, .. } => {
                let runs = rows_of("verify");
                let n = runs.len();
                let what = match passed {
                    Some(true) => " (the verification passed)",
                    Some(false) => " (the verification failed)",
                    None => "",
                };
                for (k, i) in runs.into_iter().enumerate() {
                    picked.push((i, format!("verification run {} of {n}{what}", k + 1)));
                }
            }
            _ => {}
        }
    }
    let numbers = super::run_numbers(c);
    let mut out: Vec<PileRun> = Vec::new();
    for (row, label) in picked {
        if out.len() == MAX_PILES || out.iter().any(|p| c.runs[p.row].hash == c.runs[row].hash) {
            continue;
        }
        let (r, n) = (&c.runs[row], numbers[row]);
        out.push(PileRun {
            row,
            stem: format!(
                "pile_{}_{n}",
                r.stage.replace(|ch: char| !ch.is_ascii_alphanumeric(), "_")
            ),
            label,
        });
    }
    out
}

/// The same factor settings (to 1e-9 of each value: the campaign hands the same numbers
/// to the rows and the stage results, this only absorbs a unit conversion's rounding).
fn same_point(a: &IndexMap<String, f64>, b: &IndexMap<String, f64>) -> bool {
    a.len() == b.len()
        && b.iter().all(|(k, v)| {
            a.get(k)
                .is_some_and(|x| (x - v).abs() <= 1e-9 * x.abs().max(v.abs()).max(1e-300))
        })
}

/// Squared distance of a calibration run from the centre of the factor box, coded.
fn centrality(point: &IndexMap<String, f64>, cal: &CalibrateOut) -> f64 {
    cal.factors
        .iter()
        .zip(&cal.ranges)
        .map(|(f, r)| {
            let x = point.get(f).copied().unwrap_or(f64::NAN);
            let half = (r.high - r.low) / 2.0;
            let z = (x - (r.low + r.high) / 2.0) / half;
            if z.is_finite() {
                z * z
            } else {
                f64::INFINITY
            }
        })
        .sum()
}
