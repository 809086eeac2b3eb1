//! Design-Expert's diagnostic plots of the reduced surface model, drawn from the numbers
//! of [`super::diagnostics`] (the same numbers report.json carries): the normal
//! probability plot of the externally studentized residuals, the influence measures by
//! run with their limits, Box–Cox, perturbation and one-factor plots.

use super::diagnostics::{BoxCox, ModelDiagnostics, Trace};
use super::plots::{builder, legend, span, styled, svg_of, tick, Res, BAR, GREY, SIG};
use super::{f4, short};
use crate::stats::Fit;
use plotters::prelude::*;

/// Colours of the perturbation traces, one per factor (cycled).
const TRACE_COLOURS: [RGBColor; 6] = [
    RGBColor(70, 110, 170),
    RGBColor(200, 80, 40),
    RGBColor(60, 150, 80),
    RGBColor(150, 80, 170),
    RGBColor(190, 150, 30),
    RGBColor(40, 160, 170),
];

/// Externally studentized residuals (x) against the normal quantile of their rank (y),
/// with the line through the quartiles that normal residuals follow.
pub(crate) fn normal_plot(d: &ModelDiagnostics) -> Res<String> {
    let pts: Vec<(f64, f64)> = d
        .normal
        .iter()
        .map(|p| (p.student_ext, p.normal_quantile))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    if pts.len() < 3 {
        return Err("fewer than 3 studentized residuals".into());
    }
    let (x0, x1) = span(pts.iter().map(|p| p.0).chain([-3.5, 3.5])).ok_or("nothing finite")?;
    let (y0, y1) = span(pts.iter().map(|p| p.1)).ok_or("nothing finite")?;
    super::plots::on_diagonal(
        "Normal plot of residuals (reduced model)",
        &pts,
        [(x0, x1), (y0, y1)],
        [
            "externally studentized residual",
            "normal quantile (Blom's position)",
        ],
        "standard normal residuals",
    )
}

/// A measure by run with its limit lines (value, label).
pub(crate) fn by_run(
    title: &str,
    measure: &str,
    values: &[(usize, f64)],
    limits: &[(f64, String)],
    bars: bool,
) -> Res<String> {
    let pts: Vec<(f64, f64)> = values
        .iter()
        .filter(|(_, v)| v.is_finite())
        .map(|(r, v)| (*r as f64, *v))
        .collect();
    if pts.is_empty() {
        return Err(format!("no finite {measure}").into());
    }
    let n = values.iter().map(|v| v.0).max().unwrap_or(1) as f64;
    let (y0, y1) = span(
        pts.iter()
            .map(|p| p.1)
            .chain(limits.iter().map(|l| l.0))
            .chain(bars.then_some(0.0)),
    )
    .ok_or("nothing finite")?;
    // Head room for the legend.
    let y1 = y0 + 1.3 * (y1 - y0);
    svg_of(|root| {
        let mut chart = builder(&root, title).build_cartesian_2d(0.5..n + 0.5, y0..y1)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("run (design order)")
            .y_desc(measure)
            .draw()?;
        if bars {
            chart.draw_series(pts.iter().map(|(x, v)| {
                Rectangle::new([(x - 0.3, 0.0), (x + 0.3, *v)], BAR.mix(0.8).filled())
            }))?;
        } else {
            chart.draw_series(LineSeries::new(pts.iter().copied(), BAR.mix(0.5)))?;
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, BAR.filled())))?;
        }
        for (k, (v, label)) in limits.iter().enumerate() {
            let s = chart.draw_series(DashedLineSeries::new(
                [(0.5, *v), (n + 0.5, *v)],
                6,
                4,
                SIG.stroke_width(2),
            ))?;
            // One legend entry for a pair of ± limits.
            if k == 0 || limits[k - 1].1 != *label {
                s.label(label.clone())
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], SIG.stroke_width(2)));
            }
        }
        if !limits.is_empty() {
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    })
}

/// The influence plots: (file stem, title, SVG).
pub(crate) fn influence(
    fit: &Fit,
    d: &ModelDiagnostics,
) -> Vec<(&'static str, String, Res<String>)> {
    let get = |f: fn(&crate::stats::RunDiagnostics) -> Option<f64>| -> Vec<(usize, f64)> {
        fit.runs
            .iter()
            .filter_map(|r| f(r).map(|v| (r.run, v)))
            .collect()
    };
    let lim = |v: f64, what: &str| vec![(v, format!("{what} {}", f4(v)))];
    // A pair of ± limits shares one legend entry.
    let pm = |v: f64, what: &str| {
        let l = lim(v, what);
        [l.clone(), vec![(-v, l[0].1.clone())]].concat()
    };
    let one =
        |stem, name: &str, measure, values: Vec<(usize, f64)>, limits: Vec<(f64, String)>, bars| {
            let title = format!("{name} (reduced model)");
            let svg = by_run(&title, measure, &values, &limits, bars);
            (stem, format!("{name} by run (reduced model)"), svg)
        };
    vec![
        one(
            "residuals_vs_run",
            "Externally studentized residuals",
            "externally studentized residual",
            get(|r| r.student_ext),
            pm(d.student_limit, "±"),
            false,
        ),
        one(
            "cooks_distance",
            "Cook's distance",
            "Cook's distance",
            get(|r| r.cooks),
            lim(d.cooks_limit, "limit"),
            true,
        ),
        one(
            "leverage",
            "Leverage",
            "leverage",
            get(|r| Some(r.leverage)),
            lim(d.leverage_limit, "2p/n ="),
            true,
        ),
        one(
            "dffits",
            "DFFITS",
            "DFFITS",
            get(|r| r.dffits),
            pm(d.dffits_limit, "± 2√(p/n) ="),
            false,
        ),
    ]
}

/// ln(residual SS) against λ, the interval's cut, the best and the current λ.
pub(crate) fn box_cox(b: &BoxCox) -> Res<String> {
    let pts: Vec<(f64, f64)> = b.curve.iter().map(|p| (p[0], p[1])).collect();
    let min = b.curve.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let (y0, y1) = span(pts.iter().map(|p| p.1).chain([b.threshold])).ok_or("nothing finite")?;
    let y1 = y0 + 1.35 * (y1 - y0);
    let (l0, l1) = (pts[0].0, pts[pts.len() - 1].0);
    svg_of(|root| {
        let mut chart = builder(&root, "Box–Cox plot for power transforms")
            .build_cartesian_2d(l0..l1, y0..y1)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("λ")
            .y_desc("ln(residual sum of squares)")
            .draw()?;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), BAR.stroke_width(2)))?
            .label("ln SS of the refitted model")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BAR.stroke_width(2)));
        let band = RGBColor(120, 160, 220).mix(0.25);
        chart
            .draw_series([Rectangle::new(
                [(b.ci[0], y0), (b.ci[1], b.threshold)],
                band.filled(),
            )])?
            .label(format!(
                "{} % interval of λ: {} .. {}",
                short(100.0 * b.level),
                short(b.ci[0]),
                short(b.ci[1])
            ))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], band.filled()));
        chart
            .draw_series(DashedLineSeries::new(
                [(l0, b.threshold), (l1, b.threshold)],
                6,
                4,
                GREY.stroke_width(1),
            ))?
            .label("interval threshold")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREY));
        chart
            .draw_series([Circle::new((b.best, min), 5, SIG.filled())])?
            .label(format!("best λ {}", short(b.best)))
            .legend(|(x, y)| Circle::new((x + 10, y), 4, SIG.filled()));
        chart
            .draw_series([Cross::new((1.0, b.current), 6, BLACK.stroke_width(2))])?
            .label("current (λ = 1)")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// Every factor's trace through the reference point against its coded deviation.
pub(crate) fn perturbation(traces: &[Trace], response: &str, held: &str) -> Res<String> {
    let all = || {
        traces
            .iter()
            .flat_map(|t| t.points.iter().map(|p| p.predicted))
    };
    let (y0, y1) = span(all()).ok_or("nothing finite")?;
    let y1 = y0 + 1.3 * (y1 - y0);
    svg_of(|root| {
        let mut chart = builder(&root, &format!("Perturbation (others at {held})"))
            .build_cartesian_2d(-1.05..1.05, y0..y1)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc("deviation from the reference point (coded)")
            .y_desc(response)
            .draw()?;
        for (k, t) in traces.iter().enumerate() {
            let c = TRACE_COLOURS[k % TRACE_COLOURS.len()];
            chart
                .draw_series(LineSeries::new(
                    t.points.iter().map(|p| (p.coded, p.predicted)),
                    c.stroke_width(2),
                ))?
                .label(t.factor.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// One factor over its natural range, the others held, with the 95 % confidence band of
/// the mean prediction.
pub(crate) fn one_factor(t: &Trace, axis: &str, response: &str, held: &str) -> Res<String> {
    let (x0, x1) = span(t.points.iter().map(|p| p.natural)).ok_or("nothing finite")?;
    let (y0, y1) = span(
        t.points
            .iter()
            .flat_map(|p| [p.predicted].into_iter().chain(p.ci.into_iter().flatten())),
    )
    .ok_or("nothing finite")?;
    let y1 = y0 + 1.3 * (y1 - y0);
    svg_of(|root| {
        let mut chart = builder(
            &root,
            &format!("One factor: {} (others at {held})", t.factor),
        )
        .build_cartesian_2d(x0..x1, y0..y1)?;
        styled(&mut chart.configure_mesh())
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(axis)
            .y_desc(response)
            .draw()?;
        let band: Vec<(f64, f64)> = t
            .points
            .iter()
            .filter_map(|p| p.ci.map(|c| (p.natural, c[1])))
            .chain(
                t.points
                    .iter()
                    .rev()
                    .filter_map(|p| p.ci.map(|c| (p.natural, c[0]))),
            )
            .collect();
        if band.len() > 2 {
            let fill = RGBColor(120, 160, 220).mix(0.3);
            chart
                .draw_series([Polygon::new(band, fill.filled())])?
                .label("95 % confidence band of the mean")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill.filled()));
        }
        chart
            .draw_series(LineSeries::new(
                t.points.iter().map(|p| (p.natural, p.predicted)),
                BAR.stroke_width(2),
            ))?
            .label("prediction")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BAR.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A limit line pair and bars: finite SVG, both limits drawn, one legend entry.
    #[test]
    fn by_run_draws_limits() {
        let svg = by_run(
            "t",
            "m",
            &[(1, 0.5), (2, -4.0), (3, f64::NAN)],
            &[(3.5, "± 3.5".into()), (-3.5, "± 3.5".into())],
            false,
        )
        .expect("svg");
        assert!(!svg.contains("NaN"));
        assert_eq!(svg.matches("\n± 3.5\n").count(), 1, "one legend entry");
        assert!(by_run("t", "m", &[(1, f64::NAN)], &[], true).is_err());
    }
}
