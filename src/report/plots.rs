//! The campaign's plots as SVG text (plotters, SVG backend only: text is emitted as
//! `<text>` elements laid out by plotters' built-in size estimate, so no font library
//! is needed). One plot per figure of the study where its stage ran: the Pareto chart of
//! the screening effects, the climb path, contours and 3-D response surfaces of the
//! surface's significant two-factor interactions (the study's Fig. 8), predicted vs
//! actual, residuals, and the verification against the target and the prediction
//! interval.
//!
//! Every value is checked before it is drawn: a non-finite number is left out, and a
//! plot with nothing finite to show is not made. No NaN reaches an SVG.

use super::{diagplots, f4, short, FactorInfo};
use crate::run::campaign::{Campaign, DesignRow, StageResult};
use crate::stats::{self, dist::t_quantile_upper, Fit};
use indexmap::IndexMap;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One plot: where it goes under the out dir, a caption, the stage it belongs to, the SVG.
#[derive(Clone, Debug)]
pub struct Plot {
    /// Relative path, e.g. `plots/pareto.svg`.
    pub file: String,
    pub title: String,
    /// `screen`, `climb`, `surface` or `verify`.
    pub stage: &'static str,
    pub svg: String,
}

pub(crate) type Res<T> = Result<T, Box<dyn std::error::Error>>;

const W: u32 = 760;
const H: u32 = 480;
const FONT: &str = "sans-serif";
pub(crate) const BAR: RGBColor = RGBColor(70, 110, 170);
pub(crate) const SIG: RGBColor = RGBColor(200, 80, 40);
pub(crate) const GREY: RGBColor = RGBColor(120, 120, 120);

/// The plots of a campaign, in stage order, and the plots that could not be drawn
/// (nothing finite to show, no t values), each as "file: why".
pub fn plots(c: &Campaign, info: &IndexMap<String, FactorInfo>) -> (Vec<Plot>, Vec<String>) {
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let diag = super::diagnostics::diagnostics(c);
    let mut push = |file: String, title: String, stage: &'static str, svg: Res<String>| match svg {
        Ok(svg) if !svg.contains("NaN") => out.push(Plot {
            file,
            title,
            stage,
            svg,
        }),
        Ok(_) => skipped.push(format!("{file}: a value was not finite")),
        Err(e) => skipped.push(format!("{file}: {e}")),
    };
    for st in &c.stages {
        match st {
            StageResult::Calibrate(cal) => {
                for sl in &cal.solution_set.slices {
                    push(
                        format!(
                            "plots/{}_{}_{}.svg",
                            if cal.follow_up { "follow_up" } else { "calibrate" },
                            sl.factors[0],
                            sl.factors[1]
                        ),
                        format!(
                            "Probability that a verification passes over {} and {} (other factors at the calibrated point, ×); the black line is P = 0.5, the edge of the solution set",
                            sl.factors[0], sl.factors[1]
                        ),
                        if cal.follow_up { "follow-up" } else { "calibrate" },
                        solution_slice(sl, &cal.point),
                    );
                }
            }
            StageResult::Screen { fit, alpha, .. } => push(
                "plots/pareto.svg".into(),
                "Pareto chart of the standardised screening effects (orange positive, blue negative)".into(),
                "screen",
                pareto(fit, *alpha),
            ),
            StageResult::Climb {
                response,
                unit,
                steps,
                best_step,
                target,
                ..
            } => {
                let y: Vec<f64> = steps.iter().map(|s| s.response).collect();
                let rel: Vec<Option<f64>> =
                    steps.iter().map(|s| s.relative_error_percent).collect();
                push(
                    "plots/climb.svg".into(),
                    "Steepest climb: response and relative error per step".into(),
                    "climb",
                    climb(response, unit, &y, &rel, *best_step, *target),
                )
            }
            StageResult::Surface {
                response,
                unit,
                factors,
                ranges,
                design,
                reduced,
                alpha,
                ..
            } => {
                let optimum = super::diagnostics::optimum(c, factors);
                let at = optimum.clone().unwrap_or_else(|| vec![0.0; factors.len()]);
                let held = if optimum.is_some() {
                    "the optimum"
                } else {
                    "the centre"
                };
                let label = format!("{response} ({unit})");
                // The significant interactions' slices; without one, those of the
                // significant main effects (Design-Expert's contour of the main effects).
                let mut pairs = significant_interactions(reduced, *alpha);
                if pairs.is_empty() {
                    pairs = main_effect_pairs(reduced, *alpha);
                }
                for (i, j) in pairs {
                    let (a, b) = (&factors[i], &factors[j]);
                    let slice = Slice {
                        response: &label,
                        axes: [axis_label(a, info), axis_label(b, info)],
                        ij: (i, j),
                        ranges: [ranges[i], ranges[j]],
                        at: &at,
                        mark_optimum: optimum.is_some(),
                        caption: &format!("{a} × {b}, others at {held}"),
                    };
                    push(
                        format!("plots/contour_{a}_{b}.svg"),
                        format!(
                            "Contours of the reduced model over {a} and {b}, the other factors at {held}"
                        ),
                        "surface",
                        contour(reduced, &slice),
                    );
                    push(
                        format!("plots/surface_{a}_{b}.svg"),
                        format!(
                            "Response surface of the reduced model over {a} and {b}, the other factors at {held}"
                        ),
                        "surface",
                        surface(reduced, &slice, design),
                    );
                }
                push(
                    "plots/predicted_vs_actual.svg".into(),
                    "Predicted vs actual (reduced model)".into(),
                    "surface",
                    predicted_vs_actual(reduced, &label),
                );
                push(
                    "plots/residuals_vs_predicted.svg".into(),
                    "Residuals vs predicted (reduced model)".into(),
                    "surface",
                    residuals(reduced, &label, unit, false),
                );
                if let Some(d) = diag.iter().find(|d| d.stage == "surface") {
                    push(
                        "plots/normal_probability.svg".into(),
                        "Normal probability plot of the externally studentized residuals (reduced model)".into(),
                        "surface",
                        diagplots::normal_plot(d),
                    );
                    for (stem, title, svg) in diagplots::influence(reduced, d) {
                        push(format!("plots/{stem}.svg"), title, "surface", svg);
                    }
                    push(
                        "plots/box_cox.svg".into(),
                        "Box–Cox plot: residual sum of squares of the model refitted to power transforms of the response".into(),
                        "surface",
                        match &d.box_cox {
                            Some(b) => diagplots::box_cox(b),
                            None => Err("a response is not positive or the residual has no degrees of freedom".into()),
                        },
                    );
                    push(
                        "plots/perturbation.svg".into(),
                        format!("Perturbation: each factor moved from {held}, the others held"),
                        "surface",
                        diagplots::perturbation(&d.traces, &label, held),
                    );
                    for t in &d.traces {
                        push(
                            format!("plots/one_factor_{}.svg", t.factor),
                            format!("One-factor plot of {} with the 95 % confidence band, the others at {held}", t.factor),
                            "surface",
                            diagplots::one_factor(t, &axis_label(&t.factor, info), &label, held),
                        );
                    }
                }
            }
            StageResult::Verify {
                response,
                unit,
                runs,
                mean,
                predicted,
                target,
                tolerance_percent,
                prediction_level,
                prediction_interval,
                ..
            } => push(
                "plots/verify.svg".into(),
                "Verification runs against the target and the prediction interval".into(),
                "verify",
                verify(&Verify {
                    label: &format!("{response} ({unit})"),
                    unit,
                    runs,
                    mean: *mean,
                    predicted: *predicted,
                    target: *target,
                    tolerance_percent: *tolerance_percent,
                    level: *prediction_level,
                    interval: *prediction_interval,
                }),
            ),
            _ => {}
        }
    }
    (out, skipped)
}

/// "x8 — JKR surface energy (J/m2)".
fn axis_label(name: &str, info: &IndexMap<String, FactorInfo>) -> String {
    match info.get(name) {
        Some(f) => {
            let mut s = name.to_string();
            if !f.label.is_empty() {
                s += &format!(" — {}", f.label);
            }
            if !f.unit.is_empty() {
                s += &format!(" ({})", f.unit);
            }
            s
        }
        None => name.to_string(),
    }
}

/// Two-factor interaction terms (x_i x_j) of the fit with p < alpha.
fn significant_interactions(fit: &Fit, alpha: f64) -> Vec<(usize, usize)> {
    fit.model
        .terms
        .iter()
        .zip(&fit.coefficients[1..])
        .filter(|(_, c)| c.p.is_some_and(|p| p < alpha))
        .filter_map(|(t, _)| {
            let ones: Vec<usize> = (0..t.powers.len()).filter(|&k| t.powers[k] == 1).collect();
            (t.degree() == 2 && ones.len() == 2).then(|| (ones[0], ones[1]))
        })
        .collect()
}

/// Pairs of the significant main effects (p < alpha), most significant first; at most 3.
fn main_effect_pairs(fit: &Fit, alpha: f64) -> Vec<(usize, usize)> {
    let mut mains: Vec<(usize, f64)> = fit
        .model
        .terms
        .iter()
        .zip(&fit.coefficients[1..])
        .filter_map(|(t, c)| {
            let p = c.p.filter(|p| *p < alpha)?;
            let k = (0..t.powers.len()).find(|&k| t.powers[k] == 1)?;
            (t.degree() == 1).then_some((k, p))
        })
        .collect();
    mains.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut pairs = Vec::new();
    for a in 0..mains.len() {
        for b in a + 1..mains.len() {
            let (i, j) = (mains[a].0.min(mains[b].0), mains[a].0.max(mains[b].0));
            pairs.push((i, j));
        }
    }
    pairs.truncate(3);
    pairs
}

/// A range around finite values with 5 % padding (± 1 when they are all equal);
/// `None` when none is finite.
pub(crate) fn span(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        lo.abs().max(1.0) * 0.05
    };
    Some((lo - pad, hi + pad))
}

pub(crate) fn svg_of(draw: impl FnOnce(DrawingArea<SVGBackend, Shift>) -> Res<()>) -> Res<String> {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (W, H)).into_drawing_area();
        root.fill(&WHITE)?;
        draw(root.clone())?;
        root.present()?;
    }
    Ok(s)
}

/// The mesh as every plot styles it: faint major grid lines, no minor ones.
pub(crate) fn styled<'m, 'a, 'b, X: Ranged, Y: Ranged>(
    m: &'m mut plotters::chart::MeshStyle<'a, 'b, X, Y, SVGBackend<'a>>,
) -> &'m mut plotters::chart::MeshStyle<'a, 'b, X, Y, SVGBackend<'a>> {
    m.light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.12))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
}

/// The legend box at `pos`.
pub(crate) fn legend<'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
    pos: SeriesLabelPosition,
) -> Res<()> {
    chart
        .configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .draw()?;
    Ok(())
}

/// A chart with a caption and room for tick labels and axis titles.
pub(crate) fn builder<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
) -> ChartBuilder<'a, 'b, SVGBackend<'b>> {
    let mut b = ChartBuilder::on(root);
    b.caption(caption, (FONT, 20))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(65);
    b
}

pub(crate) fn tick(v: &f64) -> String {
    short(*v)
}

/// A tick on an axis of whole numbers from 1 (steps, runs): blank between them.
fn whole_tick(v: &f64) -> String {
    let r = v.round();
    if (v - r).abs() < 1e-6 && r >= 1.0 {
        format!("{r}")
    } else {
        String::new()
    }
}

fn pareto(fit: &Fit, alpha: f64) -> Res<String> {
    let mut effects: Vec<(String, f64, bool)> = fit.coefficients[1..]
        .iter()
        .filter_map(|c| {
            c.t.filter(|t| t.is_finite())
                .map(|t| (c.term.clone(), t.abs(), t >= 0.0))
        })
        .collect();
    if effects.is_empty() {
        return Err("no t values (the residual has no degrees of freedom)".into());
    }
    effects.sort_by(|a, b| b.1.total_cmp(&a.1));
    let df = fit.residual_df as f64;
    let k = effects.len();
    let t_crit = t_quantile_upper(alpha / 2.0, df).filter(|v| v.is_finite());
    let bonf = t_quantile_upper(alpha / (2.0 * k as f64), df).filter(|v| v.is_finite());
    let top = effects
        .iter()
        .map(|e| e.1)
        .chain(t_crit)
        .chain(bonf)
        .fold(0.0f64, f64::max)
        * 1.1;
    svg_of(|root| {
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Pareto chart of standardised effects (screening)",
                (FONT, 20),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(60)
            // Integer ranges are inclusive in plotters: k segments are 0..k−1.
            .build_cartesian_2d(
                (0..k.saturating_sub(1).max(1)).into_segmented(),
                0.0..top.max(1.0),
            )?;
        let names: Vec<String> = effects.iter().map(|e| e.0.clone()).collect();
        styled(&mut chart.configure_mesh())
            .disable_x_mesh()
            .x_labels(k)
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .y_label_formatter(&tick)
            .x_desc("effect (sorted by |t|)")
            .y_desc("|t| of the coded coefficient")
            .draw()?;
        let bar = |i: usize, t: f64, colour: RGBColor| {
            let mut r = Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), t),
                ],
                colour.filled(),
            );
            r.set_margin(0, 0, 6, 6);
            r
        };
        // Design-Expert's colours: orange a positive effect, blue a negative one; the
        // significant ones stand above the t-critical line.
        for (positive, colour, label) in [
            (true, SIG, "positive effect"),
            (false, BAR, "negative effect"),
        ] {
            let bars: Vec<_> = effects
                .iter()
                .enumerate()
                .filter(|(_, (_, _, p))| *p == positive)
                .map(|(i, (_, t, _))| bar(i, *t, colour))
                .collect();
            if !bars.is_empty() {
                chart.draw_series(bars)?.label(label).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled())
                });
            }
        }
        if let Some(c) = t_crit {
            chart
                .draw_series(LineSeries::new(
                    [(SegmentValue::Exact(0), c), (SegmentValue::Last, c)],
                    BLACK.stroke_width(2),
                ))?
                .label(format!("t critical {} (α = {alpha}, df {df})", f4(c)))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        }
        if let Some(b) = bonf {
            chart
                .draw_series(DashedLineSeries::new(
                    [(SegmentValue::Exact(0), b), (SegmentValue::Last, b)],
                    6,
                    4,
                    GREY.stroke_width(2),
                ))?
                .label(format!("Bonferroni limit {} ({k} effects)", f4(b)))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

fn climb(
    response: &str,
    unit: &str,
    y: &[f64],
    rel: &[Option<f64>],
    best: usize,
    target: Option<f64>,
) -> Res<String> {
    let n = y.len();
    let (lo, hi) = span(y.iter().copied().chain(target)).ok_or("no finite response")?;
    // Head room above the data for the legend.
    let hi = lo + 1.45 * (hi - lo);
    let rels: Vec<(f64, f64)> = rel
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.filter(|v| v.is_finite()).map(|v| ((i + 1) as f64, v)))
        .collect();
    let rel_top = rels.iter().map(|r| r.1).fold(0.0f64, f64::max).max(1.0) * 1.5;
    let pts: Vec<(f64, f64)> = y
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .map(|(i, v)| ((i + 1) as f64, *v))
        .collect();
    svg_of(|root| {
        let xr = 0.5..n as f64 + 0.5;
        let mut chart = ChartBuilder::on(&root)
            .caption("Steepest climb", (FONT, 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .right_y_label_area_size(65)
            .build_cartesian_2d(xr.clone(), lo..hi)?
            .set_secondary_coord(xr, 0.0..rel_top);
        styled(&mut chart.configure_mesh())
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&whole_tick)
            .y_label_formatter(&tick)
            .x_desc("step")
            .y_desc(format!("{response} ({unit})"))
            .draw()?;
        if !rels.is_empty() {
            chart
                .configure_secondary_axes()
                .y_desc("relative error (%)")
                .y_label_formatter(&tick)
                .draw()?;
            chart
                .draw_secondary_series(DashedLineSeries::new(
                    rels.iter().copied(),
                    6,
                    4,
                    SIG.stroke_width(2),
                ))?
                .label("relative error to the target (right axis)")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], SIG.stroke_width(2)));
            chart.draw_secondary_series(
                rels.iter()
                    .map(|p| TriangleMarker::new(*p, 6, SIG.filled())),
            )?;
        }
        if let Some(t) = target.filter(|t| t.is_finite()) {
            chart
                .draw_series(LineSeries::new(
                    [(0.5, t), (n as f64 + 0.5, t)],
                    GREY.stroke_width(1),
                ))?
                .label(format!("target {} {unit}", f4(t)))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
        }
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), BAR.stroke_width(2)))?
            .label(format!("{response} (left axis)"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BAR.stroke_width(2)));
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, BAR.filled())))?;
        if let Some(p) = pts.iter().find(|p| p.0 as usize == best) {
            chart
                .draw_series([Circle::new(*p, 9, BLACK.stroke_width(2))])?
                .label(format!("best step ({best})"))
                .legend(|(x, y)| Circle::new((x + 10, y), 6, BLACK.stroke_width(2)));
            chart.draw_series([Text::new(
                format!("best: step {best}"),
                (p.0 + 0.12, p.1),
                (FONT, 14),
            )])?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

/// A two-factor slice of the fitted surface, drawn as a contour and as a 3-D surface.
struct Slice<'a> {
    /// The response with its unit, "funnel.stacking_angle (deg)".
    response: &'a str,
    axes: [String; 2],
    ij: (usize, usize),
    ranges: [crate::doe::Range; 2],
    /// Coded values of all factors (the two plotted are overwritten).
    at: &'a [f64],
    mark_optimum: bool,
    caption: &'a str,
}

/// A perceptually ordered colour scale (viridis anchors), t in [0, 1].
pub(crate) fn colour(t: f64) -> RGBColor {
    const A: [(u8, u8, u8); 6] = [
        (68, 1, 84),
        (65, 68, 135),
        (42, 120, 142),
        (34, 168, 132),
        (122, 209, 81),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * (A.len() - 1) as f64;
    let k = (t.floor() as usize).min(A.len() - 2);
    let f = t - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    RGBColor(
        mix(A[k].0, A[k + 1].0),
        mix(A[k].1, A[k + 1].1),
        mix(A[k].2, A[k + 1].2),
    )
}

/// Round contour levels spanning [lo, hi] in steps of 1, 2, 2.5 or 5 × 10ᵏ: at most
/// about `n` bands.
fn levels(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).floor() * step;
    let mut v = vec![start];
    while v[v.len() - 1] < hi && v.len() < 64 {
        v.push(start + v.len() as f64 * step);
    }
    v
}

/// Marching squares on a grid of node values: line segments where z crosses `level`,
/// in grid coordinates (column, row).
fn crossings(z: &[Vec<f64>], level: f64) -> Vec<[(f64, f64); 2]> {
    let mut segs = Vec::new();
    let rows = z.len();
    let cols = z.first().map_or(0, |r| r.len());
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            // corners: (c, r), (c+1, r), (c+1, r+1), (c, r+1)
            let corners = [
                ((c as f64, r as f64), z[r][c]),
                (((c + 1) as f64, r as f64), z[r][c + 1]),
                (((c + 1) as f64, (r + 1) as f64), z[r + 1][c + 1]),
                ((c as f64, (r + 1) as f64), z[r + 1][c]),
            ];
            let mut pts = Vec::new();
            for e in 0..4 {
                let (p, a) = corners[e];
                let (q, b) = corners[(e + 1) % 4];
                if (a < level) != (b < level) {
                    let f = (level - a) / (b - a);
                    pts.push((p.0 + f * (q.0 - p.0), p.1 + f * (q.1 - p.1)));
                }
            }
            if pts.len() == 2 {
                segs.push([pts[0], pts[1]]);
            } else if pts.len() == 4 {
                // saddle: pair by the cell-centre value
                let centre = 0.25 * corners.iter().map(|c| c.1).sum::<f64>();
                if (centre < level) == (corners[0].1 < level) {
                    segs.push([pts[0], pts[3]]);
                    segs.push([pts[1], pts[2]]);
                } else {
                    segs.push([pts[0], pts[1]]);
                    segs.push([pts[2], pts[3]]);
                }
            }
        }
    }
    segs
}

/// Joins segments sharing end points into polylines.
fn chain(mut segs: Vec<[(f64, f64); 2]>) -> Vec<Vec<(f64, f64)>> {
    let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
    let mut lines = Vec::new();
    while let Some([a, b]) = segs.pop() {
        let mut line = std::collections::VecDeque::from([a, b]);
        loop {
            let mut grew = false;
            let mut k = 0;
            while k < segs.len() {
                let [p, q] = segs[k];
                let (front, back) = (line[0], line[line.len() - 1]);
                if close(p, back) {
                    line.push_back(q);
                } else if close(q, back) {
                    line.push_back(p);
                } else if close(p, front) {
                    line.push_front(q);
                } else if close(q, front) {
                    line.push_front(p);
                } else {
                    k += 1;
                    continue;
                }
                segs.swap_remove(k);
                grew = true;
            }
            if !grew {
                break;
            }
        }
        lines.push(line.into_iter().collect());
    }
    lines
}

/// Cells per side of the grid over coded [−1, 1]² on which a slice is evaluated.
const N: usize = 160;

/// The fitted response at the (N+1)² nodes of the slice's grid, the other factors at
/// `s.at`: `z[row][col]`, the column along the first factor, the row along the second.
/// An error when a value is not finite.
fn slice_grid(fit: &Fit, s: &Slice) -> Res<Vec<Vec<f64>>> {
    let (i, j) = s.ij;
    let mut z = vec![vec![0.0; N + 1]; N + 1];
    let mut x = s.at.to_vec();
    for (r, row) in z.iter_mut().enumerate() {
        for (col, v) in row.iter_mut().enumerate() {
            x[i] = coded(col as f64);
            x[j] = coded(r as f64);
            *v = stats::predict(fit, &x);
        }
    }
    if z.iter().flatten().any(|v| !v.is_finite()) {
        return Err("non-finite surface".into());
    }
    Ok(z)
}

/// The natural value of a coded one over `r`.
fn natural(coded: f64, r: &crate::doe::Range) -> f64 {
    r.natural(coded)
}

/// The coded value of grid position k (0 ..= N, fractions allowed).
fn coded(k: f64) -> f64 {
    -1.0 + 2.0 * k / N as f64
}

/// The natural value of grid position k over `r`.
fn node(k: f64, r: &crate::doe::Range) -> f64 {
    natural(coded(k), r)
}

/// Round levels over a slice's values; the bands between them, coloured on the scale.
struct Bands(Vec<f64>);

impl Bands {
    fn new(z: &[Vec<f64>]) -> Bands {
        let zmin = z.iter().flatten().copied().fold(f64::INFINITY, f64::min);
        let zmax = z
            .iter()
            .flatten()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        // A flat surface (to rounding) gets one band around its value.
        Bands(
            if zmax - zmin > 1e-9 * zmax.abs().max(zmin.abs()).max(1e-300) {
                levels(zmin, zmax, 10)
            } else {
                vec![zmin - 0.5, zmin + 0.5]
            },
        )
    }

    /// The lowest and the highest level.
    fn span(&self) -> (f64, f64) {
        let l0 = self.0[0];
        (l0, *self.0.last().unwrap_or(&(l0 + 1.0)))
    }

    fn count(&self) -> usize {
        self.0.len().saturating_sub(1).max(1)
    }

    /// The band holding v.
    fn of(&self, v: f64) -> usize {
        self.0
            .iter()
            .rposition(|l| v >= *l)
            .unwrap_or(0)
            .min(self.count() - 1)
    }

    fn colour(&self, b: usize) -> RGBColor {
        colour((b as f64 + 0.5) / self.count() as f64)
    }

    /// The colour legend in `area`: one box per band, labelled with the levels.
    fn legend(&self, area: &DrawingArea<SVGBackend, Shift>, response: &str) -> Res<()> {
        let (l0, l1) = self.span();
        let mut legend = ChartBuilder::on(area)
            .margin_top(37)
            .margin_bottom(62)
            .margin_right(8)
            .y_label_area_size(75)
            .build_cartesian_2d(0.0..1.0, l0..l1)?;
        styled(&mut legend.configure_mesh())
            .disable_mesh()
            .disable_x_axis()
            .y_labels(self.0.len())
            .y_label_formatter(&tick)
            .y_desc(response)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        legend.draw_series(
            self.0
                .windows(2)
                .enumerate()
                .map(|(b, w)| Rectangle::new([(0.0, w[0]), (1.0, w[1])], self.colour(b).filled())),
        )?;
        Ok(())
    }
}

/// The width in pixels a sans-serif text of `size` px takes, estimated generously
/// (0.6 em a character): what the label placement and the overlap test assume.
pub(crate) fn text_width(text: &str, size: i32) -> i32 {
    (text.chars().count() as f64 * 0.6 * size as f64).ceil() as i32
}

/// Whether two boxes [x0, y0, x1, y1] overlap.
pub(crate) fn overlaps(a: &[i32; 4], b: &[i32; 4]) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

/// The held point in natural units of the slice's two factors, when finite.
fn optimum_at(s: &Slice) -> Option<(f64, f64)> {
    let (i, j) = s.ij;
    let [ri, rj] = s.ranges;
    let p = (natural(s.at[i], &ri), natural(s.at[j], &rj));
    (s.mark_optimum && p.0.is_finite() && p.1.is_finite()).then_some(p)
}

fn contour(fit: &Fit, c: &Slice) -> Res<String> {
    // Contour lines on every STRIDE-th node of the grid.
    const STRIDE: usize = 4;
    let [ri, rj] = c.ranges;
    let z = slice_grid(fit, c)?;
    let coarse: Vec<Vec<f64>> = z
        .iter()
        .step_by(STRIDE)
        .map(|row| row.iter().step_by(STRIDE).copied().collect())
        .collect();
    let bands = Bands::new(&z);
    svg_of(|root| {
        let (left, right) = root.split_horizontally(W - 120);
        let mut chart = ChartBuilder::on(&left)
            .caption(c.caption, (FONT, 19))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(ri.low..ri.high, rj.low..rj.high)?;
        // Filled bands: cells coloured by the band of their centre, merged along rows.
        let mut cells = Vec::new();
        for r in 0..N {
            let mut start = 0;
            while start < N {
                let centre = |col: usize| {
                    0.25 * (z[r][col] + z[r][col + 1] + z[r + 1][col] + z[r + 1][col + 1])
                };
                let b = bands.of(centre(start));
                let mut end = start + 1;
                while end < N && bands.of(centre(end)) == b {
                    end += 1;
                }
                // Each cell reaches OVER grid units into the next one (drawn later,
                // over it): no hairline gaps between cells where the background would
                // show through as stripes.
                const OVER: f64 = 0.6;
                cells.push(Rectangle::new(
                    [
                        (node(start as f64, &ri), node(r as f64, &rj)),
                        (
                            node((end as f64 + OVER).min(N as f64), &ri),
                            node((r as f64 + 1.0 + OVER).min(N as f64), &rj),
                        ),
                    ],
                    bands.colour(b).filled(),
                ));
                start = end;
            }
        }
        chart.draw_series(cells)?;
        // Boxes (pixels) taken by labels: the optimum's first, then each level's.
        let (px, py) = chart.plotting_area().get_pixel_range();
        let mut taken: Vec<[i32; 4]> = Vec::new();
        let optimum = optimum_at(c).map(|p| {
            let (x, y) = chart.backend_coord(&p);
            let width = text_width("optimum", 14);
            // Right of the marker, or left of it near the right edge.
            let right = x + 10 + width < px.end;
            let b = if right {
                [x + 8, y - 24, x + 12 + width, y - 6]
            } else {
                [x - 12 - width, y - 24, x - 8, y - 6]
            };
            taken.push(b);
            taken.push([x - 8, y - 8, x + 8, y + 8]);
            (p, right)
        });
        let mut labels = Vec::new();
        for l in &bands.0 {
            for line in chain(crossings(&coarse, *l)) {
                let k = STRIDE as f64;
                let pts: Vec<(f64, f64)> = line
                    .iter()
                    .map(|(col, row)| (node(k * col, &ri), node(k * row, &rj)))
                    .collect();
                chart.draw_series([PathElement::new(
                    pts.clone(),
                    BLACK.mix(0.55).stroke_width(1),
                )])?;
                // The level's value on the line, at the first point from its middle
                // outwards where the label fits inside the plot and clear of others.
                let text = short(*l);
                let (w, h) = (text_width(&text, 12), 12);
                let mid = pts.len() / 2;
                let order = (0..pts.len()).map(|d| {
                    if d % 2 == 0 {
                        mid + d / 2
                    } else {
                        mid.wrapping_sub(d / 2 + 1)
                    }
                });
                for i in order.filter(|i| *i < pts.len()) {
                    let (x, y) = chart.backend_coord(&pts[i]);
                    let b = [x - w / 2 - 2, y - h / 2 - 1, x + w / 2 + 2, y + h / 2 + 1];
                    let inside = b[0] > px.start + 2
                        && b[2] < px.end - 2
                        && b[1] > py.start + 2
                        && b[3] < py.end - 2;
                    if pts.len() >= 4 && inside && !taken.iter().any(|t| overlaps(t, &b)) {
                        taken.push(b);
                        labels.push((text.clone(), pts[i]));
                        break;
                    }
                }
            }
        }
        let ink = |p: (f64, f64)| {
            let mut x = c.at.to_vec();
            let (i, j) = c.ij;
            x[i] = ri.coded(p.0);
            x[j] = rj.coded(p.1);
            // White on the dark lower bands, black on the light upper ones.
            if 2 * bands.of(stats::predict(fit, &x)) + 1 < bands.count() {
                WHITE
            } else {
                BLACK
            }
        };
        for (text, p) in labels {
            chart.draw_series([Text::new(
                text,
                p,
                TextStyle::from((FONT, 12).into_font())
                    .color(&ink(p))
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            )])?;
        }
        styled(&mut chart.configure_mesh())
            .disable_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(c.axes[0].as_str())
            .y_desc(c.axes[1].as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 14))
            .draw()?;
        if let Some((p, right)) = optimum {
            chart.draw_series([Cross::new(p, 7, WHITE.stroke_width(3))])?;
            chart.draw_series([Cross::new(p, 6, RED.stroke_width(2))])?;
            let (dx, h) = if right {
                (10, HPos::Left)
            } else {
                (-10, HPos::Right)
            };
            chart.draw_series([EmptyElement::at(p)
                + Text::new(
                    "optimum",
                    (dx, -8),
                    TextStyle::from((FONT, 14).into_font())
                        .color(&ink(p))
                        .pos(Pos::new(h, VPos::Bottom)),
                )])?;
        }
        bands.legend(&right, c.response)
    })
}

/// The slice as a 3-D response surface (the study's Fig. 8): facets coloured by the
/// contour's bands, drawn back to front; the design runs that lie on the slice (the
/// other factors at the held values) as markers at their measured response, drawn over
/// the surface.
fn surface(fit: &Fit, s: &Slice, design: &[DesignRow]) -> Res<String> {
    // Facets of STRIDE × STRIDE grid cells: 20 per side.
    const STRIDE: usize = 8;
    let (i, j) = s.ij;
    let [ri, rj] = s.ranges;
    let z = slice_grid(fit, s)?;
    let bands = Bands::new(&z);
    let on_slice: Vec<(f64, f64, f64)> = design
        .iter()
        .filter(|d| {
            d.coded.len() == s.at.len()
                && (0..s.at.len()).all(|k| k == i || k == j || (d.coded[k] - s.at[k]).abs() < 1e-6)
                && [i, j].iter().all(|&k| d.coded[k].abs() <= 1.0 + 1e-9)
        })
        .map(|d| {
            (
                natural(d.coded[i], &ri),
                d.response,
                natural(d.coded[j], &rj),
            )
        })
        .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
        .collect();
    let (l0, l1) = bands.span();
    let (y0, y1) = on_slice
        .iter()
        .fold((l0, l1), |(a, b), p| (a.min(p.1), b.max(p.1)));
    svg_of(|root| {
        let (left, right) = root.split_horizontally(W - 120);
        let mut chart = ChartBuilder::on(&left)
            .caption(s.caption, (FONT, 19))
            .margin(12)
            .build_cartesian_3d(ri.low..ri.high, y0..y1, rj.low..rj.high)?;
        chart.with_projection(|mut p| {
            p.yaw = 0.6;
            p.pitch = 0.35;
            p.scale = 0.85;
            p.into_matrix()
        });
        let coord = chart.as_coord_spec().clone();
        // The two bottom axes meet at the corner nearest the viewer: the second factor's
        // label there is left out so that the first's can be read.
        let nearest = |a: (f64, f64, f64), b: (f64, f64, f64)| {
            if coord.depth(&a) <= coord.depth(&b) {
                a
            } else {
                b
            }
        };
        let corner = nearest(
            nearest((ri.low, y0, rj.low), (ri.high, y0, rj.low)),
            nearest((ri.low, y0, rj.high), (ri.high, y0, rj.high)),
        );
        let z_tick = |v: &f64| {
            // (and the ones next to it, where they would run into the first's).
            if (v - corner.2).abs() <= 0.15 * (rj.high - rj.low).abs() {
                String::new()
            } else {
                short(*v)
            }
        };
        chart
            .configure_axes()
            .light_grid_style(TRANSPARENT)
            .bold_grid_style(BLACK.mix(0.12))
            .axis_panel_style(BLACK.mix(0.04))
            .label_style((FONT, 12))
            .x_labels(4)
            .y_labels(6)
            .z_labels(4)
            .x_formatter(&tick)
            .y_formatter(&tick)
            .z_formatter(&z_tick)
            .draw()?;
        let mut facets = Vec::new();
        for r in (0..N).step_by(STRIDE) {
            for c in (0..N).step_by(STRIDE) {
                let vertex =
                    |c: usize, r: usize| (node(c as f64, &ri), z[r][c], node(r as f64, &rj));
                let quad = [
                    vertex(c, r),
                    vertex(c + STRIDE, r),
                    vertex(c + STRIDE, r + STRIDE),
                    vertex(c, r + STRIDE),
                ];
                let centre = 0.25 * quad.iter().map(|p| p.1).sum::<f64>();
                let half = (c + STRIDE / 2, r + STRIDE / 2);
                let depth =
                    coord.depth(&(node(half.0 as f64, &ri), centre, node(half.1 as f64, &rj)));
                facets.push((depth, quad, bands.of(centre)));
            }
        }
        // Far facets first (plotters' depth grows away from the viewer); the sort is
        // stable, so ties keep grid order.
        facets.sort_by_key(|f| std::cmp::Reverse(f.0));
        for (_, quad, b) in &facets {
            chart.draw_series([Polygon::new(quad.to_vec(), bands.colour(*b).filled())])?;
            chart.draw_series([PathElement::new(
                quad.iter().chain(&quad[..1]).copied().collect::<Vec<_>>(),
                BLACK.mix(0.3).stroke_width(1),
            )])?;
        }
        chart.draw_series(on_slice.iter().map(|p| Circle::new(*p, 4, BLACK.filled())))?;
        if let Some((a, b)) = optimum_at(s) {
            let y = stats::predict(fit, s.at);
            if y.is_finite() {
                chart.draw_series([Cross::new((a, y, b), 7, WHITE.stroke_width(3))])?;
                chart.draw_series([Cross::new((a, y, b), 6, RED.stroke_width(2))])?;
            }
        }
        // Axis titles below the middle of the front edges, the response's above the
        // vertical axis.
        let title = |text: &str, at: (f64, f64, f64), dx: i32, dy: i32, h: HPos, v: VPos| {
            EmptyElement::at(at)
                + Text::new(
                    text.to_string(),
                    (dx, dy),
                    TextStyle::from((FONT, 14).into_font()).pos(Pos::new(h, v)),
                )
        };
        chart.draw_series([
            title(
                &s.axes[0],
                (ri.center(), y0, corner.2),
                -24,
                30,
                HPos::Right,
                VPos::Top,
            ),
            title(
                &s.axes[1],
                (corner.0, y0, rj.center()),
                24,
                30,
                HPos::Left,
                VPos::Top,
            ),
            title(
                s.response,
                (ri.low + ri.high - corner.0, y1, corner.2),
                0,
                -14,
                HPos::Center,
                VPos::Bottom,
            ),
        ])?;
        bands.legend(&right, s.response)
    })
}

fn predicted_vs_actual(fit: &Fit, label: &str) -> Res<String> {
    let pts: Vec<(f64, f64)> = fit
        .runs
        .iter()
        .map(|r| (r.actual, r.predicted))
        .filter(|(a, p)| a.is_finite() && p.is_finite())
        .collect();
    let (lo, hi) = span(pts.iter().flat_map(|p| [p.0, p.1])).ok_or("nothing finite")?;
    on_diagonal(
        "Predicted vs actual (reduced model)",
        &pts,
        [(lo, hi), (lo, hi)],
        [&format!("actual {label}"), &format!("predicted {label}")],
        "predicted = actual",
    )
}

/// One dot per run over `ranges` (x, y) with the grey line y = x (`line`, its legend);
/// `desc`: the axes' titles.
pub(crate) fn on_diagonal(
    title: &str,
    pts: &[(f64, f64)],
    ranges: [(f64, f64); 2],
    desc: [&str; 2],
    line: &str,
) -> Res<String> {
    let [(x0, x1), (y0, y1)] = ranges;
    svg_of(|root| {
        let mut chart = builder(&root, title).build_cartesian_2d(x0..x1, y0..y1)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(desc[0])
            .y_desc(desc[1])
            .draw()?;
        let (lo, hi) = (x0.max(y0), x1.min(y1));
        chart
            .draw_series(LineSeries::new([(lo, lo), (hi, hi)], GREY.stroke_width(1)))?
            .label(line)
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 4, BAR.filled())))?
            .label("run")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BAR.filled()));
        legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}

fn residuals(fit: &Fit, label: &str, unit: &str, by_run: bool) -> Res<String> {
    let pts: Vec<(f64, f64)> = fit
        .runs
        .iter()
        .map(|r| (if by_run { r.run as f64 } else { r.predicted }, r.residual))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    let (x0, x1) = if by_run {
        (0.5, pts.len() as f64 + 0.5)
    } else {
        span(pts.iter().map(|p| p.0)).ok_or("nothing finite")?
    };
    let m = pts.iter().map(|p| p.1.abs()).fold(0.0f64, f64::max);
    let m = if m > 0.0 { 1.15 * m } else { 1.0 };
    let title = if by_run {
        "Residuals vs run order (reduced model)"
    } else {
        "Residuals vs predicted (reduced model)"
    };
    svg_of(|root| {
        let mut chart = builder(&root, title).build_cartesian_2d(x0..x1, -m..m)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(if by_run {
                "run (design order)".to_string()
            } else {
                format!("predicted {label}")
            })
            .y_desc(format!("residual, actual − predicted ({unit})"))
            .draw()?;
        chart.draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], BLACK))?;
        if by_run {
            chart.draw_series(LineSeries::new(pts.iter().copied(), BAR.mix(0.5)))?;
        }
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, BAR.filled())))?;
        Ok(())
    })
}

struct Verify<'a> {
    label: &'a str,
    unit: &'a str,
    runs: &'a [f64],
    mean: f64,
    predicted: Option<f64>,
    target: Option<f64>,
    tolerance_percent: f64,
    level: f64,
    interval: Option<[f64; 2]>,
}

fn verify(v: &Verify) -> Res<String> {
    let pts: Vec<(f64, f64)> = v
        .runs
        .iter()
        .enumerate()
        .filter(|(_, y)| y.is_finite())
        .map(|(i, y)| ((i + 1) as f64, *y))
        .collect();
    if pts.is_empty() {
        return Err("no finite run".into());
    }
    let tol = v
        .target
        .filter(|t| t.is_finite() && v.tolerance_percent.is_finite())
        .map(|t| {
            let d = t.abs() * v.tolerance_percent / 100.0;
            [t - d, t + d]
        });
    let interval = v.interval.filter(|[a, b]| a.is_finite() && b.is_finite());
    let (lo, hi) = span(
        pts.iter()
            .map(|p| p.1)
            .chain([v.mean])
            .chain(v.predicted)
            .chain(v.target)
            .chain(tol.into_iter().flatten())
            .chain(interval.into_iter().flatten()),
    )
    .ok_or("nothing finite")?;
    // Head room above the data for the legend.
    let hi = lo + 1.6 * (hi - lo);
    let n = pts.len() as f64;
    let (x0, x1) = (0.5, n + 0.5);
    svg_of(|root| {
        let mut chart = builder(&root, "Verification").build_cartesian_2d(x0..x1, lo..hi)?;
        styled(&mut chart.configure_mesh())
            .disable_x_mesh()
            .x_labels(pts.len())
            .x_label_formatter(&whole_tick)
            .y_label_formatter(&tick)
            .x_desc("verification run")
            .y_desc(v.label)
            .draw()?;
        if let Some([a, b]) = interval {
            let band = RGBColor(120, 160, 220).mix(0.3);
            chart
                .draw_series([Rectangle::new([(x0, a), (x1, b)], band.filled())])?
                .label(format!(
                    "{} % prediction interval {} .. {} {}",
                    short(100.0 * v.level),
                    f4(a),
                    f4(b),
                    v.unit
                ))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], band.filled()));
        }
        if let Some([a, b]) = tol {
            chart
                .draw_series(
                    [a, b].map(|y| {
                        PathElement::new([(x0, y), (x1, y)], SIG.mix(0.6).stroke_width(1))
                    }),
                )?
                .label(format!(
                    "target ± {} % (tolerance)",
                    short(v.tolerance_percent)
                ))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], SIG.mix(0.6)));
        }
        if let Some(p) = v.predicted.filter(|p| p.is_finite()) {
            chart
                .draw_series(LineSeries::new([(x0, p), (x1, p)], BAR.stroke_width(2)))?
                .label(format!("predicted {} {}", f4(p), v.unit))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BAR.stroke_width(2)));
        }
        if let Some(t) = v.target.filter(|t| t.is_finite()) {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, t), (x1, t)],
                    8,
                    4,
                    SIG.stroke_width(2),
                ))?
                .label(format!("target {} {}", f4(t), v.unit))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], SIG.stroke_width(2)));
        }
        if v.mean.is_finite() {
            chart
                .draw_series(LineSeries::new(
                    [(x0, v.mean), (x1, v.mean)],
                    BLACK.stroke_width(2),
                ))?
                .label(format!("mean of the runs {} {}", f4(v.mean), v.unit))
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        }
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 5, BLACK.filled())))?
            .label("run")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// A calibration's solution-set slice: the probability that a verification passes over
/// two factors (the others at the calibrated point), cells coloured on the viridis scale
/// from 0 to 1, the calibrated point marked.
fn solution_slice(
    sl: &crate::run::campaign::SliceOut,
    point: &IndexMap<String, f64>,
) -> Res<String> {
    let n = sl.x.len();
    if n < 2 || sl.y.len() != n || sl.probability.len() != n {
        return Err("a slice needs a square grid of at least 2 × 2".into());
    }
    let edges = |v: &[f64]| -> Vec<f64> {
        let mut e = vec![v[0] - 0.5 * (v[1] - v[0])];
        e.extend(v.windows(2).map(|w| 0.5 * (w[0] + w[1])));
        e.push(v[n - 1] + 0.5 * (v[n - 1] - v[n - 2]));
        e
    };
    let (ex, ey) = (edges(&sl.x), edges(&sl.y));
    let caption = format!(
        "P(verification passes): {} × {}",
        sl.factors[0], sl.factors[1]
    );
    svg_of(|root| {
        let (left, right) = root.split_horizontally(W - 120);
        let mut chart = ChartBuilder::on(&left)
            .caption(caption.as_str(), (FONT, 19))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(ex[0]..ex[n], ey[0]..ey[n])?;
        let mut cells = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let p = sl.probability[i][j];
                cells.push(Rectangle::new(
                    [(ex[i], ey[j]), (ex[i + 1], ey[j + 1])],
                    colour(if p.is_finite() { p } else { 0.0 }).filled(),
                ));
            }
        }
        chart.draw_series(cells)?;
        styled(&mut chart.configure_mesh())
            .disable_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(sl.factors[0].as_str())
            .y_desc(sl.factors[1].as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 14))
            .draw()?;
        // The solution set's edge: P = 0.5 between the grid's nodes (node (i, j) at
        // (x[i], y[j]); marching squares reads rows, so y first).
        let z: Vec<Vec<f64>> = (0..n)
            .map(|j| (0..n).map(|i| sl.probability[i][j]).collect())
            .collect();
        let at = |v: &[f64], k: f64| {
            let i = (k.floor() as usize).min(n - 2);
            v[i] + (k - i as f64) * (v[i + 1] - v[i])
        };
        for line in chain(crossings(&z, 0.5)) {
            let pts: Vec<(f64, f64)> = line
                .iter()
                .map(|(c, r)| (at(&sl.x, *c), at(&sl.y, *r)))
                .collect();
            chart.draw_series([PathElement::new(pts, BLACK.stroke_width(2))])?;
        }
        if let (Some(x), Some(y)) = (point.get(&sl.factors[0]), point.get(&sl.factors[1])) {
            chart.draw_series([Cross::new((*x, *y), 7, WHITE.stroke_width(3))])?;
            chart.draw_series([Cross::new((*x, *y), 6, RED.stroke_width(2))])?;
        }
        // The scale, 0 at the bottom and 1 at the top, level with the map.
        let mut legend = ChartBuilder::on(&right)
            .margin_top(45)
            .margin_bottom(62)
            .margin_left(4)
            .margin_right(40)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
        legend.draw_series((0..20).map(|k| {
            let a = k as f64 / 20.0;
            Rectangle::new([(0.0, a), (1.0, a + 0.05)], colour(a + 0.025).filled())
        }))?;
        styled(&mut legend.configure_mesh())
            .disable_mesh()
            .disable_x_axis()
            .y_labels(6)
            .label_style((FONT, 12))
            .draw()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A saddle z = x·y on a 3×3 grid: the zero contour passes through the centre; a
    /// level above the maximum crosses nothing.
    #[test]
    fn marching_squares() {
        let z: Vec<Vec<f64>> = (0..3)
            .map(|r| {
                (0..3)
                    .map(|c| (c as f64 - 1.0) * (r as f64 - 1.0))
                    .collect()
            })
            .collect();
        assert!(crossings(&z, 2.0).is_empty());
        // z = 1 at two opposite corners: one segment cuts off each.
        let segs = crossings(&z, 0.5);
        assert_eq!(segs.len(), 2);
        for [p, q] in &segs {
            for (c, r) in [p, q] {
                let v = (c - 1.0) * (r - 1.0);
                assert!(
                    (v - 0.5).abs() < 1e-12,
                    "on an edge, linear interpolation: {v}"
                );
            }
        }
        assert_eq!(chain(segs).len(), 2);
        // A level line across a 3×1 strip is one polyline of two segments.
        let strip = vec![vec![0.0, 0.0, 0.0], vec![1.0, 1.0, 1.0]];
        let lines = chain(crossings(&strip, 0.5));
        assert_eq!(lines.len(), 1);
        assert_eq!(lines[0].len(), 3);
    }

    #[test]
    fn round_levels() {
        // A span of 6.7 in at most 10 bands: steps of 1 (0.5 would need 14).
        let l = levels(38.2, 44.9, 10);
        assert_eq!(l, [38.0, 39.0, 40.0, 41.0, 42.0, 43.0, 44.0, 45.0]);
        let l = levels(0.012, 0.031, 10);
        assert!(l[0] <= 0.012 && *l.last().expect("levels") >= 0.031);
        assert!((l[1] - l[0] - 0.002).abs() < 1e-12, "{l:?}");
    }

    /// Non-finite inputs are left out, a flat surface still draws, a fit without t
    /// values has no Pareto chart: never a NaN in the SVG.
    #[test]
    fn degenerate_inputs_draw_no_nan() {
        let clean = |svg: &str| !svg.contains("NaN") && !svg.contains("inf");
        let v = verify(&Verify {
            label: "t.y (J)",
            unit: "J",
            runs: &[1.0, f64::NAN, 1.0],
            mean: 1.0,
            predicted: Some(f64::INFINITY),
            target: None,
            tolerance_percent: 5.0,
            level: 0.95,
            interval: Some([f64::NAN, 2.0]),
        })
        .expect("svg");
        assert!(clean(&v));
        let x = vec![
            vec![-1.0, -1.0],
            vec![1.0, -1.0],
            vec![-1.0, 1.0],
            vec![1.0, 1.0],
            vec![0.0, 0.0],
        ];
        let names = vec!["a".to_string(), "b".to_string()];
        let model = stats::Model::standard(stats::Order::TwoFi, &names);
        let flat = stats::fit(&x, &[2.0; 5], &model, &Default::default()).expect("fit");
        let svg = contour(
            &flat,
            &Slice {
                response: "t.y (J)",
                axes: ["a".into(), "b".into()],
                ij: (0, 1),
                ranges: [crate::doe::Range::new(0.2, 0.8); 2],
                at: &[0.0, 0.0],
                mark_optimum: true,
                caption: "a × b",
            },
        )
        .expect("svg");
        assert!(clean(&svg));
        assert!(pareto(&flat, 0.05).is_err(), "no t values, no chart");
        assert!(climb("t.y", "J", &[f64::NAN], &[None], 1, None).is_err());
    }

    /// An exact fit of y = 40 + a + 3ab + 0.5c on a 3 × 3 grid of (a, b) at c = 0 and
    /// the four (a, b) corners at c = ±1: a saddle in the slice c = 0.
    fn saddle() -> (Fit, Vec<DesignRow>) {
        let mut x = Vec::new();
        for a in [-1.0, 0.0, 1.0] {
            for b in [-1.0, 0.0, 1.0] {
                x.push(vec![a, b, 0.0]);
            }
        }
        for (a, b, c) in [
            (-1.0, -1.0, 1.0),
            (1.0, -1.0, -1.0),
            (-1.0, 1.0, -1.0),
            (1.0, 1.0, 1.0),
        ] {
            x.push(vec![a, b, c]);
        }
        let y: Vec<f64> = x
            .iter()
            .map(|p| 40.0 + p[0] + 3.0 * p[0] * p[1] + 0.5 * p[2])
            .collect();
        let names: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let model = stats::Model::standard(stats::Order::TwoFi, &names);
        let fit = stats::fit(&x, &y, &model, &Default::default()).expect("fit");
        let design = x
            .iter()
            .zip(&y)
            .enumerate()
            .map(|(k, (p, v))| DesignRow {
                run: k + 1,
                coded: p.clone(),
                natural: p.clone(),
                response: *v,
            })
            .collect();
        (fit, design)
    }

    fn slice<'a>(at: &'a [f64], caption: &'a str) -> Slice<'a> {
        Slice {
            response: "t.y (J)",
            axes: ["a — first (m)".into(), "b — second (kg)".into()],
            ij: (0, 1),
            ranges: [
                crate::doe::Range::new(0.2, 0.8),
                crate::doe::Range::new(10.0, 30.0),
            ],
            at,
            mark_optimum: false,
            caption,
        }
    }

    /// The `fill` colours of the SVG's polygons (surface facets) or rects (contour cells).
    fn fills(svg: &str, tag: &str) -> Vec<String> {
        svg.split('<')
            .filter(|t| t.starts_with(tag))
            .filter_map(|t| Some(t.split("fill=\"").nth(1)?.split('"').next()?.to_string()))
            .collect()
    }

    /// The saddle's surface: one facet per 8 × 8 grid cells, coloured with the contour's
    /// band colours, the nine runs of the slice c = 0 marked (not the four at c = ±1),
    /// labelled axes; the same input gives the same bytes.
    #[test]
    fn surface_of_a_saddle() {
        let (fit, design) = saddle();
        let at = [0.0; 3];
        let svg = surface(&fit, &slice(&at, "a × b"), &design).expect("svg");
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert_eq!(
            svg,
            surface(&fit, &slice(&at, "a × b"), &design).expect("svg")
        );
        let facets = fills(&svg, "polygon");
        // Three more polygons are the axis panels, drawn first.
        assert_eq!(facets.len(), 3 + (N / 8) * (N / 8), "facets");
        let contour_fills = fills(&contour(&fit, &slice(&at, "a × b")).expect("svg"), "rect");
        for f in &facets[3..] {
            assert!(
                contour_fills.contains(f),
                "facet colour {f} not in the contour"
            );
        }
        // y spans 36 ..= 44 over the slice: levels in steps of 1 from 36 to 44 (45 when
        // the fit's rounding puts the maximum a hair above 44).
        let bands = Bands::new(&slice_grid(&fit, &slice(&at, "")).expect("grid"));
        let (l0, l1) = bands.span();
        assert!(l0 == 36.0 && (l1 == 44.0 || l1 == 45.0), "{l0} .. {l1}");
        let distinct: std::collections::BTreeSet<&String> = facets[3..].iter().collect();
        assert!(
            distinct.len() >= 6,
            "the facets use most bands: {distinct:?}"
        );
        assert_eq!(svg.matches("<circle").count(), 9, "the runs at c = 0");
        for t in ["a — first (m)", "b — second (kg)", "t.y (J)"] {
            assert!(svg.contains(t), "{t} missing");
        }
        // The slice c = 0.5 holds none of the runs.
        let off = surface(&fit, &slice(&[0.0, 0.0, 0.5], "c = 0.5"), &design).expect("svg");
        assert_eq!(off.matches("<circle").count(), 0);
    }

    /// A flat surface draws one band; a non-finite one is an error, not an SVG.
    #[test]
    fn surface_flat_and_non_finite() {
        let (mut fit, design) = saddle();
        for c in &mut fit.coefficients[1..] {
            c.coded = 0.0;
        }
        let at = [0.0; 3];
        let mut s = slice(&at, "flat");
        s.mark_optimum = true;
        let svg = surface(&fit, &s, &design).expect("svg");
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert_eq!(
            fills(&svg, "polygon")[3..]
                .iter()
                .collect::<std::collections::BTreeSet<_>>()
                .len(),
            1
        );
        fit.coefficients[4].coded = f64::INFINITY;
        assert!(surface(&fit, &s, &design).is_err());
        assert!(contour(&fit, &s).is_err());
        fit.coefficients[4].coded = 0.0;
        let nan_at = [0.0, 0.0, f64::NAN];
        assert!(surface(&fit, &slice(&nan_at, "nan"), &design).is_err());
    }

    #[test]
    fn colours_span_the_scale() {
        assert_eq!(colour(0.0), RGBColor(68, 1, 84));
        assert_eq!(colour(1.0), RGBColor(253, 231, 37));
        assert_eq!(colour(f64::NAN), colour(0.0));
    }
}
