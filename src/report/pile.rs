//! The pile view (EDEM's protractor view): the final pile seen from the side, its spheres
//! projected on the vertical plane of the view and coloured by height, above its mean
//! radial profile with the fitted flank and the angle of repose. Pure: an SVG from a
//! snapshot and the measurement made on it.

use super::plots::{builder, colour, legend, styled, svg_of, tick, Res, BAR, GREY, SIG};
use super::short;
use crate::dem::response::{ReposeAngle, ReposeOptions};
use crate::dem::snapshot::Snapshot;
use plotters::prelude::*;

/// At most this many discs are drawn: one per half-diameter cell of the side view (the
/// picture is the same), then every k-th.
const MAX_DISCS: usize = 4000;

/// The side view's discs: (u, height above the floor, radius), m, and the mean diameter.
fn side_discs(snap: &Snapshot, opts: &ReposeOptions, a: &ReposeAngle) -> (Vec<[f64; 3]>, f64) {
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
        return (Vec::new(), 0.0);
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
    (discs.into_iter().step_by(k).collect(), d)
}

/// The pile of `snap` as `a` measured it with `opts`: side view above, radial profile
/// below; `title` names the run.
pub fn pile_svg(
    snap: &Snapshot,
    opts: &ReposeOptions,
    a: &ReposeAngle,
    title: &str,
) -> Res<String> {
    let (discs, _) = side_discs(snap, opts, a);
    if discs.is_empty() || a.profile.is_empty() {
        return Err("no sphere in the pile".into());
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
