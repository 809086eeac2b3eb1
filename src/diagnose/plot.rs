//! SVG plots written directly (no plotting crate): measured vs simulated per condition with
//! error bars, and misfit over revisions. Kept apart so a shared plotting module can
//! replace it.

use super::compare::Comparison;
use super::history::Entry;
use std::fmt::Write;

const W: f64 = 640.0;
const H: f64 = 360.0;
const L: f64 = 70.0;
const R: f64 = 20.0;
const T: f64 = 40.0;
const B: f64 = 70.0;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.1).max(hi.abs().max(1e-12) * 0.02);
    (lo - pad, hi + pad)
}

fn axes(s: &mut String, title: &str, ylabel: &str, lo: f64, hi: f64) {
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" font-size="14" text-anchor="middle">{}</text>"#,
        W / 2.0,
        esc(title)
    );
    let _ = writeln!(
        s,
        r#"<line x1="{L}" y1="{T}" x2="{L}" y2="{}" stroke="black"/>"#,
        H - B
    );
    let _ = writeln!(
        s,
        r#"<line x1="{L}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#,
        H - B,
        W - R,
        H - B
    );
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        let y = H - B - (H - B - T) * k as f64 / 4.0;
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" font-size="10" text-anchor="end">{}</text>"#,
            L - 4.0,
            y + 3.0,
            fmt(v)
        );
        let _ = writeln!(
            s,
            r##"<line x1="{L}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/>"##,
            W - R
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="14" y="{}" font-size="11" transform="rotate(-90 14 {})" text-anchor="middle">{}</text>"#,
        (H - B + T) / 2.0,
        (H - B + T) / 2.0,
        esc(ylabel)
    );
}

fn fmt(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e4) {
        format!("{v:.2e}")
    } else {
        format!("{v:.3}")
    }
}

/// One panel per (test, response): measured (black, ±u) and simulated (blue, ± replicate
/// sd) at each measured condition. `unit` gives each response's display (factor, unit).
pub fn comparison(c: &Comparison, unit: &dyn Fn(&str, &str) -> (f64, String)) -> String {
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &c.rows {
        let k = (r.test.clone(), r.response.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{}" font-family="sans-serif">"#,
        H * keys.len().max(1) as f64
    );
    s.push('\n');
    for (pi, (test, resp)) in keys.iter().enumerate() {
        let (f, u) = unit(test, resp);
        let rows: Vec<_> = c
            .rows
            .iter()
            .filter(|r| &r.test == test && &r.response == resp)
            .collect();
        let (lo, hi) = range(rows.iter().flat_map(|r| {
            [
                (r.measured - r.measured_u) * f,
                (r.measured + r.measured_u) * f,
                (r.simulated - r.simulated_sd) * f,
                (r.simulated + r.simulated_sd) * f,
            ]
        }));
        let _ = writeln!(s, r#"<g transform="translate(0 {})">"#, H * pi as f64);
        axes(
            &mut s,
            &format!(
                "{test}.{resp}: measured (black) vs simulated (blue), χ²/ν = {:.2}",
                c.chi2_nu
            ),
            &format!("{resp} [{u}]"),
            lo,
            hi,
        );
        let n = rows.len().max(1) as f64;
        let y = |v: f64| H - B - (H - B - T) * (v * f - lo) / (hi - lo);
        for (i, r) in rows.iter().enumerate() {
            let x = L + (W - L - R) * (i as f64 + 0.5) / n;
            for (dx, v, e, col) in [
                (-6.0, r.measured, r.measured_u, "black"),
                (6.0, r.simulated, r.simulated_sd, "#1f5fbf"),
            ] {
                let xx = x + dx;
                let _ = writeln!(
                    s,
                    r#"<line x1="{xx}" y1="{:.1}" x2="{xx}" y2="{:.1}" stroke="{col}"/>"#,
                    y(v - e),
                    y(v + e)
                );
                let _ = writeln!(
                    s,
                    r#"<circle cx="{xx}" cy="{:.1}" r="3.5" fill="{col}"/>"#,
                    y(v)
                );
            }
            // the first condition only: several overlap (the table has them all)
            let label =
                r.at.first()
                    .map_or(String::new(), |(n, v)| format!("{n} = {}", fmt(*v)));
            let _ = writeln!(
                s,
                r#"<text x="{x}" y="{}" font-size="9" text-anchor="middle">{}</text>"#,
                H - B + 14.0,
                esc(&label)
            );
            let _ = writeln!(
                s,
                r#"<text x="{x}" y="{}" font-size="9" text-anchor="middle" fill="{}">z = {:.1}</text>"#,
                H - B + 28.0,
                if r.pass { "black" } else { "#c00" },
                r.z
            );
        }
        s.push_str("</g>\n");
    }
    s.push_str("</svg>\n");
    s
}

/// χ²/ν of each entry in order, with the revision's short hash below.
pub fn history(entries: &[&Entry], title: &str) -> String {
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif">"#
    );
    s.push('\n');
    let (_, hi) = range(entries.iter().map(|e| e.chi2_nu).chain([1.0]));
    let lo = 0.0;
    axes(&mut s, title, "χ²/ν", lo, hi);
    let n = entries.len().max(1) as f64;
    let y = |v: f64| H - B - (H - B - T) * (v - lo) / (hi - lo);
    let _ = writeln!(
        s,
        r##"<line x1="{L}" y1="{:.1}" x2="{}" y2="{:.1}" stroke="#2a2" stroke-dasharray="4 3"/>"##,
        y(1.0),
        W - R,
        y(1.0)
    );
    let mut path = String::new();
    for (i, e) in entries.iter().enumerate() {
        let x = L + (W - L - R) * (i as f64 + 0.5) / n;
        let _ = write!(
            path,
            "{}{x:.1},{:.1} ",
            if i == 0 { "M" } else { "L" },
            y(e.chi2_nu)
        );
        let _ = writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{:.1}" r="4" fill="#1f5fbf"/>"##,
            y(e.chi2_nu)
        );
        let _ = writeln!(
            s,
            r#"<text x="{x:.1}" y="{}" font-size="9" text-anchor="middle">{} {}</text>"#,
            H - B + 14.0,
            esc(&e.kind),
            esc(&e.spec_hash[..e.spec_hash.len().min(8)])
        );
    }
    let _ = writeln!(s, r##"<path d="{path}" fill="none" stroke="#1f5fbf"/>"##);
    s.push_str("</svg>\n");
    s
}
