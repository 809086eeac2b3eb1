//! The reports end to end through `calib run`: report.html and the SVG plots of the
//! replayed study (specs/sugarcane_replay.calib, recorded backend: instant), and the
//! verification with its prediction interval on a small external-backend campaign.

mod stats_common;
use stats_common::EQ13;

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

/// `calib run SPEC --out DIR/out --store DIR/store -q`; the out dir.
fn run(spec: &Path, dir: &Path) -> PathBuf {
    let out = dir.join("out");
    let status = Command::new(env!("CARGO_BIN_EXE_calib"))
        .arg("run")
        .arg(spec)
        .arg("--out")
        .arg(&out)
        .arg("--store")
        .arg(dir.join("store"))
        .arg("-q")
        .status()
        .expect("calib run");
    assert!(status.success(), "calib run {}", spec.display());
    out
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Well-formed enough to be an SVG: one `<svg>` root, every element closed in order,
/// quotes respected inside tags, and no non-finite number anywhere.
fn check_svg(name: &str, svg: &str) {
    let s = svg.trim();
    assert!(s.starts_with("<svg"), "{name}: does not start with <svg");
    assert!(s.ends_with("</svg>"), "{name}: does not end with </svg>");
    let b = s.as_bytes();
    let mut stack: Vec<String> = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        // Find the end of the tag, skipping quoted attribute values.
        let mut j = i + 1;
        let mut quote = None;
        while j < b.len() {
            match (quote, b[j]) {
                (None, b'"') | (None, b'\'') => quote = Some(b[j]),
                (Some(q), c) if c == q => quote = None,
                (None, b'>') => break,
                _ => {}
            }
            j += 1;
        }
        assert!(j < b.len(), "{name}: unterminated tag at byte {i}");
        let tag = &s[i + 1..j];
        let tname: String = tag
            .trim_start_matches('/')
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == ':')
            .collect();
        if tag.starts_with('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(tname.as_str()),
                "{name}: </{tname}> closes the wrong element"
            );
        } else if !tag.ends_with('/') && !tag.starts_with('?') && !tag.starts_with('!') {
            stack.push(tname);
        }
        if stack.is_empty() {
            assert_eq!(j + 1, b.len(), "{name}: content after the root element");
        }
        i = j + 1;
    }
    assert!(stack.is_empty(), "{name}: unclosed {stack:?}");
    for tok in s.split(|c: char| !(c.is_ascii_alphanumeric() || "+-.".contains(c))) {
        let t = tok.trim_start_matches(['+', '-']).to_ascii_lowercase();
        assert!(
            !matches!(t.as_str(), "nan" | "inf" | "infinity"),
            "{name}: non-finite value `{tok}`"
        );
    }
}

/// Attribute `key` of a tag's text.
fn attr(tag: &str, key: &str) -> Option<f64> {
    let k = format!(" {key}=\"");
    let i = tag.find(&k)? + k.len();
    tag[i..].split('"').next()?.parse().ok()
}

/// The terms of a printed coded equation "Coded: y = b0 + b1 t1 − b2 t2 …".
fn parse_equation(line: &str) -> Vec<(String, f64)> {
    let rhs = line.split(" = ").nth(1).expect("equation");
    let mut toks = rhs.split_whitespace();
    let mut terms = vec![(
        "Intercept".to_string(),
        toks.next().expect("b0").parse().expect("b0"),
    )];
    while let (Some(sign), Some(v), Some(t)) = (toks.next(), toks.next(), toks.next()) {
        let v: f64 = v.parse().expect("coefficient");
        terms.push((t.to_string(), if sign == "−" { -v } else { v }));
    }
    terms
}

/// The boxes (x0, y0, x1, y1; pixels) of an SVG's `<text>` labels as a browser lays them
/// out, estimated: 0.55 em a character (DejaVu Sans and Arial average about 0.5 for
/// lower case, 0.55 for digits), ascent 0.76 em and descent 0.24 em about the baseline,
/// which `dy` moves (plotters writes 0.76em, 0.5ex = 0.25 em or −0.5ex); `text-anchor`
/// and `rotate(a, x, y)` applied.
fn text_boxes(svg: &str) -> Vec<(String, [f64; 4])> {
    let mut out = Vec::new();
    for part in svg.split("<text ").skip(1) {
        let Some((head, rest)) = part.split_once('>') else {
            continue;
        };
        let head = format!(" {head}");
        let head = head.as_str();
        let text = rest.split("</text>").next().unwrap_or("").trim();
        if text.is_empty() {
            continue;
        }
        let get = |k: &str| -> Option<String> {
            let key = format!("{k}=\"");
            let i = head.find(&key)? + key.len();
            Some(head[i..].split('"').next()?.to_string())
        };
        let (Some(x), Some(y), Some(size)) =
            (attr(head, "x"), attr(head, "y"), attr(head, "font-size"))
        else {
            continue;
        };
        let w = 0.55 * size * text.chars().count() as f64;
        let base = match get("dy").as_deref() {
            Some("0.76em") => 0.76 * size,
            Some("0.5ex") => 0.25 * size,
            Some("-0.5ex") => -0.25 * size,
            _ => 0.0,
        };
        let (top, bottom) = (base - 0.76 * size, base + 0.24 * size);
        let left = match get("text-anchor").as_deref() {
            Some("middle") => -w / 2.0,
            Some("end") => -w,
            _ => 0.0,
        };
        let theta = get("transform")
            .and_then(|t| {
                t.strip_prefix("rotate(")?
                    .split(',')
                    .next()?
                    .trim()
                    .parse::<f64>()
                    .ok()
            })
            .unwrap_or(0.0)
            .to_radians();
        let (c, s) = (theta.cos(), theta.sin());
        let corners = [
            (left, top),
            (left + w, top),
            (left, bottom),
            (left + w, bottom),
        ]
        .map(|(dx, dy)| (x + dx * c - dy * s, y + dx * s + dy * c));
        let b = corners.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, p| [b[0].min(p.0), b[1].min(p.1), b[2].max(p.0), b[3].max(p.1)],
        );
        out.push((text.to_string(), b));
    }
    out
}

/// Pairs of labels of an SVG whose boxes overlap by more than a pixel each way.
fn text_overlaps(svg: &str) -> Vec<String> {
    let b = text_boxes(svg);
    let mut bad = Vec::new();
    for (i, (ta, a)) in b.iter().enumerate() {
        for (tb, q) in &b[i + 1..] {
            if a[0] + 1.0 < q[2] && q[0] + 1.0 < a[2] && a[1] + 1.0 < q[3] && q[1] + 1.0 < a[3] {
                bad.push(format!("`{ta}` {a:?} and `{tb}` {q:?}"));
            }
        }
    }
    bad
}

/// Every plot report.md links and report.html captions exists; no label of any plot
/// under plots/ overlaps another.
fn check_plots_and_labels(out: &Path) {
    let md = read(&out.join("report.md"));
    let html = read(&out.join("report.html"));
    let mut linked = 0;
    for part in md.split("](").skip(1) {
        let file = part.split(')').next().unwrap_or("");
        if file.starts_with("plots/") {
            assert!(
                out.join(file).is_file(),
                "report.md links {file}, which is missing"
            );
            assert!(
                html.contains(&format!("({file})</figcaption>")),
                "report.html has no figure {file}"
            );
            linked += 1;
        }
    }
    let files: Vec<PathBuf> = std::fs::read_dir(out.join("plots"))
        .expect("plots/")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(linked, files.len(), "every plot written is in the report");
    for f in &files {
        let svg = read(f);
        let boxes = text_boxes(&svg);
        assert!(!boxes.is_empty(), "{}: no labels found", f.display());
        let bad = text_overlaps(&svg);
        assert!(bad.is_empty(), "{}: labels overlap: {bad:#?}", f.display());
    }
}

/// The overlap test finds an overlap it should: two labels at one place.
/// The entry of the array `json[list]` whose `key` is `value`.
fn entry<'a>(
    json: &'a serde_json::Value,
    list: &str,
    key: &str,
    value: &str,
) -> &'a serde_json::Value {
    json[list]
        .as_array()
        .unwrap_or_else(|| panic!("no array `{list}`"))
        .iter()
        .find(|d| d[key] == value)
        .unwrap_or_else(|| panic!("no `{list}` entry with {key} {value}"))
}

/// The numbers of an array (`field` of each of its objects, or each element itself).
fn floats(array: &serde_json::Value, field: Option<&str>) -> Vec<f64> {
    array
        .as_array()
        .expect("an array")
        .iter()
        .map(|x| match field {
            Some(f) => x[f]
                .as_f64()
                .unwrap_or_else(|| panic!("`{f}` is no number")),
            None => x.as_f64().expect("a number"),
        })
        .collect()
}

#[test]
fn overlapping_labels_are_found() {
    let svg = r#"<svg><text x="10" y="10" dy="0.76em" text-anchor="start" font-size="14">label one</text><text x="40" y="12" dy="0.76em" text-anchor="start" font-size="14">two</text><text x="10" y="40" dy="0.76em" text-anchor="start" font-size="14">apart</text></svg>"#;
    let bad = text_overlaps(svg);
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(bad[0].contains("label one") && bad[0].contains("two"));
    // Rotated by 270° about its anchor, a long label runs upwards, clear of one beside it.
    let svg = r#"<svg><text x="100" y="100" dy="0.76em" text-anchor="middle" font-size="14" transform="rotate(270, 100, 100)">a long axis title</text><text x="130" y="95" dy="0.76em" text-anchor="start" font-size="14">tick</text></svg>"#;
    assert!(text_overlaps(svg).is_empty());
}

/// report.json's influence measures of the replay's reduced surface model (eq. 13's terms)
/// against statsmodels' OLSInfluence on Table 5 (tests/data/table5_influence_statsmodels.csv,
/// tools/statsmodels-influence.py), run by run (matched on the factor values and the
/// response), to 1e-9; and the normal plot's numbers are those residuals, in order.
/// The numbers of CSV lines, each without its first cell (a run number or a label).
fn cells_after_the_first<'a>(lines: impl Iterator<Item = &'a str>) -> Vec<Vec<f64>> {
    lines
        .map(|l| {
            l.split(',')
                .skip(1)
                .map(|v| v.parse().expect("number"))
                .collect()
        })
        .collect()
}

fn diagnostics_match_statsmodels(out: &Path) {
    let json: serde_json::Value =
        serde_json::from_str(&read(&out.join("report.json"))).expect("report.json");
    let surface = entry(&json, "stages", "kind", "surface");
    let table5 = read(&root().join("tests/data/table5_bbd_runs.csv"));
    let t5 = cells_after_the_first(table5.lines().skip(1));
    let reference = read(&root().join("tests/data/table5_influence_statsmodels.csv"));
    let sm = cells_after_the_first(
        reference
            .lines()
            .skip(1)
            .filter(|l| l.starts_with("reduced,")),
    );
    let design = surface["design"].as_array().expect("design");
    let runs = surface["reduced"]["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 29);
    let mut used = [false; 29];
    for (d, r) in design.iter().zip(runs) {
        let nat: Vec<f64> = floats(&d["natural"], None);
        let y = d["response"].as_f64().expect("y");
        let k = (0..29)
            .find(|&k| {
                !used[k]
                    && (0..4).all(|j| (t5[k][j] - nat[j]).abs() < 1e-9)
                    && (t5[k][4] - y).abs() < 1e-9
            })
            .expect("the run is a row of Table 5");
        used[k] = true;
        let row = &sm[k];
        assert_eq!(row[0] as usize, k + 1);
        for (key, col) in [
            ("leverage", 1),
            ("student_int", 2),
            ("student_ext", 3),
            ("cooks", 4),
            ("dffits", 5),
        ] {
            let got = r[key].as_f64().expect(key);
            assert!(
                (got - row[col]).abs() <= 1e-9,
                "Table 5 run {}: {key} {got} vs statsmodels {}",
                k + 1,
                row[col]
            );
        }
    }
    let d = entry(&json, "diagnostics", "stage", "surface");
    let normal: Vec<f64> = floats(&d["normal"], Some("student_ext"));
    let mut ext: Vec<f64> = runs
        .iter()
        .map(|r| r["student_ext"].as_f64().expect("t"))
        .collect();
    ext.sort_by(f64::total_cmp);
    assert_eq!(normal, ext, "the normal plot shows the sorted residuals");
    assert_eq!(d["student_limit"].as_f64(), Some(3.5));
}

#[test]
fn replay_writes_html_and_plots() {
    let dir = tmpdir("replay");
    let out = run(&root().join("specs/sugarcane_replay.calib"), &dir);
    for f in ["report.json", "report.md", "report.html", "runs.csv"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // Only the plots of stages that ran: no verification in the replay.
    let mut plots: Vec<String> = std::fs::read_dir(out.join("plots"))
        .expect("plots/")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    plots.sort();
    for f in [
        "pareto.svg",
        "climb.svg",
        "contour_x1_x8.svg",
        "contour_x4_x11.svg",
        "surface_x1_x8.svg",
        "surface_x4_x11.svg",
        "predicted_vs_actual.svg",
        "residuals_vs_predicted.svg",
        "residuals_vs_run.svg",
    ] {
        assert!(plots.iter().any(|p| p == f), "{f} missing from {plots:?}");
    }
    assert!(!plots.iter().any(|p| p == "verify.svg"));
    let html = read(&out.join("report.html"));
    for p in &plots {
        let svg = read(&out.join("plots").join(p));
        check_svg(p, &svg);
        // Inlined in the page, verbatim.
        assert!(
            html.contains(svg.trim()),
            "{p} is not inlined in report.html"
        );
    }

    // Pareto: the bars above the t-critical line are exactly x1, x4, x8 and x11 (Table
    // 3). The line is the first black polyline of width 2 (the legend's swatch is a
    // later one); bars are <rect>s whose horizontal extent holds their label.
    let svg = read(&out.join("plots/pareto.svg"));
    let tags: Vec<&str> = svg.split('<').collect();
    let line_y = tags
        .iter()
        .find(|t| {
            t.starts_with("polyline")
                && t.contains("stroke=\"#000000\"")
                && t.contains("stroke-width=\"2\"")
        })
        .and_then(|t| {
            let pts = t.split("points=\"").nth(1)?;
            pts.split([',', ' ']).nth(1)?.parse::<f64>().ok()
        })
        .expect("significance line");
    let labels: Vec<(String, f64)> = tags
        .iter()
        .filter(|t| t.starts_with("text") && t.contains("text-anchor=\"middle\""))
        .filter_map(|t| {
            let (head, body) = t.split_once('>')?;
            let name = body.trim();
            (name.starts_with('x') && name[1..].chars().all(|c| c.is_ascii_digit()))
                .then(|| (name.to_string(), attr(head, "x").unwrap_or(f64::NAN)))
        })
        .collect();
    assert_eq!(labels.len(), 13, "one label per effect: {labels:?}");
    let mut above = Vec::new();
    for t in tags.iter().filter(|t| t.starts_with("rect")) {
        let (Some(x), Some(y), Some(w), Some(h)) = (
            attr(t, "x"),
            attr(t, "y"),
            attr(t, "width"),
            attr(t, "height"),
        ) else {
            continue;
        };
        // A bar stands on the axis, below the line; legend swatches and the background
        // do not fit that.
        if let Some((name, _)) = labels.iter().find(|(_, lx)| *lx > x && *lx < x + w) {
            if w < 100.0 && y + h > line_y && y < line_y {
                above.push(name.clone());
            }
        }
    }
    above.sort();
    assert_eq!(above, ["x1", "x11", "x4", "x8"]);

    // report.html: the reduced model's coded equation is eq. 13.
    let plain = html.replace("&#39;", "'").replace("&amp;", "&");
    let reduced = plain
        .lines()
        .filter(|l| l.contains("Coded: funnel.stacking_angle = "))
        .nth(1)
        .expect("the reduced model's coded equation");
    let line = reduced.trim_start_matches("<p>").trim_end_matches("</p>");
    let terms = parse_equation(line);
    assert_eq!(terms.len(), EQ13.len(), "{line}");
    // Reference: the study's eq. 13 (stats_common::EQ13); tolerance its printed digits
    // plus half the report's last (4 significant digits: 5e-5 at most here).
    for (term, v, tol) in EQ13 {
        let got = terms
            .iter()
            .find(|(t, _)| t == term)
            .unwrap_or_else(|| panic!("no term `{term}` in {line}"))
            .1;
        assert!((got - v).abs() <= tol + 5e-5, "eq. 13 {term}: {got} vs {v}");
    }
    check_plots_and_labels(&out);
    for f in [
        "normal_probability.svg",
        "residuals_vs_run.svg",
        "cooks_distance.svg",
        "leverage.svg",
        "dffits.svg",
        "box_cox.svg",
        "perturbation.svg",
        "one_factor_x1.svg",
    ] {
        assert!(plots.iter().any(|p| p == f), "{f} missing from {plots:?}");
    }
    diagnostics_match_statsmodels(&out);
    // Self-contained: no script, no external resource, no link.
    for bad in ["<script", "<link", "src=", "href=", "@import", "url("] {
        assert!(!html.contains(bad), "report.html contains {bad}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A campaign on a smooth "simulator" with a little deterministic noise (a shell awk
/// one-liner), ending in 3 verification runs at the optimum. The study name carries
/// markup, which report.html must escape.
fn verify_spec(dir: &Path) -> PathBuf {
    let spec = r#"study "verify <b>bold</b> & co" { seed 5 }
material m { density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }
particle p { material m  shape sphere(diameter 1 mm) }
contact hertz_mindlin
parameter a "a" in 0.2 .. 0.8
parameter b "b" in 0.2 .. 0.8
parameter c "c" in 0.2 .. 0.8
interaction m ~ m { restitution 0.5  static_friction a  rolling_friction 0 }
interaction default { restitution 0.5  static_friction b }
test t {
  body floor plane() { material m }
  factory f { region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }
  run { end 1 s }
  response y = kinetic_energy()
  backend external(command "awk 'BEGIN { n = 0.05*sin(1000*{a} + 37*{b} + 13*{c} + {seed}); print \"{\\\"y\\\": \" 1 + {a} + 2*{b}*{b} - {c} + 0.3*{a}*{c} + n \"}\" }'")
}
measure t.y = 2.1 J
design {
  surface box_behnken(centers 3)
  optimise target(t.y)
  verify replicates(3)
}
"#;
    let path = dir.join("verify.calib");
    std::fs::write(&path, spec).expect("write spec");
    path
}

#[test]
fn verification_reports_its_prediction_interval() {
    let dir = tmpdir("verify");
    let out = run(&verify_spec(&dir), &dir);
    let json: serde_json::Value =
        serde_json::from_str(&read(&out.join("report.json"))).expect("report.json");
    let v = entry(&json, "stages", "kind", "verify");
    let runs: Vec<f64> = floats(&v["runs"], None);
    assert_eq!(runs.len(), 3);
    let mean = v["mean"].as_f64().expect("mean");
    assert!((mean - runs.iter().sum::<f64>() / 3.0).abs() < 1e-12);
    assert_eq!(v["prediction_level"].as_f64(), Some(0.95));
    let pi = v["prediction_interval"].as_array().expect("an interval");
    let (lo, hi) = (pi[0].as_f64().expect("lo"), pi[1].as_f64().expect("hi"));
    let predicted = v["predicted"].as_f64().expect("predicted");
    // Symmetric about the prediction, and wider than nothing (the noise is ±0.05).
    assert!(lo < predicted && predicted < hi);
    assert!((0.5 * (lo + hi) - predicted).abs() < 1e-9);
    assert!(hi - lo > 0.01 && hi - lo < 1.0, "width {}", hi - lo);
    let inside = v["inside_prediction_interval"].as_bool().expect("inside");
    assert_eq!(inside, lo <= mean && mean <= hi);

    let html = read(&out.join("report.html"));
    let word = if inside { "inside" } else { "outside" };
    assert!(
        html.contains(&format!("the mean is <strong>{word}</strong>")),
        "report.html states the verification is {word}"
    );
    assert!(read(&out.join("report.md")).contains(&format!("the mean is **{word}**")));
    // Escaped, never markup.
    assert!(html.contains("verify &lt;b&gt;bold&lt;/b&gt; &amp; co"));
    assert!(!html.contains("<b>bold"));
    check_plots_and_labels(&out);
    let svg = read(&out.join("plots/verify.svg"));
    check_svg("verify.svg", &svg);
    assert!(svg.contains("95 % prediction interval"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pile view of a 35° cone of 1 mm spheres on a cubic grid (as in
/// tests/response_repose.rs): a well-formed SVG with no overlapping labels, one disc per
/// sphere column cell, the measured angle in its legend, and the measured mean profile on
/// the cone (each flank point within 1.5 grain diameters of h0 − ρ tan 35°: the grid's
/// staircase and the bin's highest sphere top).
#[test]
fn pile_view_of_a_cone() {
    use calib::dem::response::{repose_angle, ReposeOptions};
    use calib::dem::snapshot::{BodySnap, Snapshot, SphereSnap};
    let (r, h0, deg) = (0.001, 0.03, 35.0f64);
    let mut snap = Snapshot::default();
    let reach = (h0 / deg.to_radians().tan() / (2.0 * r)) as i32 + 2;
    for i in -reach..=reach {
        for j in -reach..=reach {
            let (x, y) = (i as f64 * 2.0 * r, j as f64 * 2.0 * r);
            let surface = h0 - x.hypot(y) * deg.to_radians().tan();
            let mut z = r;
            while z + r <= surface {
                snap.spheres.push(SphereSnap {
                    centre: [x, y, z],
                    radius: r,
                    body: snap.bodies.len() as u32,
                });
                snap.bodies.push(BodySnap {
                    position: [x, y, z],
                    velocity: [0.0; 3],
                    angular_velocity: [0.0; 3],
                    mass: 1e-5,
                    kind: 0,
                });
                z += 2.0 * r;
            }
        }
    }
    let opts = ReposeOptions::default();
    let a = repose_angle(&snap, &opts).expect("angle");
    assert!((a.angle.to_degrees() - deg).abs() < 1.0);
    let on_flank: Vec<&[f64; 2]> = a
        .profile
        .iter()
        .filter(|p| p[0] >= a.flank[0] && p[0] <= a.flank[1])
        .collect();
    assert!(on_flank.len() >= 4, "{:?}", a.profile);
    for p in on_flank {
        let cone = h0 - p[0] * deg.to_radians().tan();
        assert!(
            (p[1] - cone).abs() < 1.5 * 2.0 * r,
            "profile {p:?} vs cone {cone}"
        );
    }
    let svg = calib::report::pile::pile_svg(&snap, &opts, &a, "t.angle").expect("svg");
    check_svg("pile", &svg);
    let bad = text_overlaps(&svg);
    assert!(bad.is_empty(), "labels overlap: {bad:#?}");
    let text = format!(
        "angle of repose {}°",
        (a.angle.to_degrees() * 100.0).round() / 100.0
    );
    assert!(svg.contains(&text), "{text} missing");
    // The side view: one disc per occupied half-diameter cell of the projection (at most
    // the spheres), plus the profile's points and the legend's marker.
    let circles = svg.matches("<circle").count();
    assert!(circles > a.profile.len() + 1 && circles < snap.spheres.len() + a.profile.len() + 2);
}

/// A one-factor calibration of a small heap (about 300 beads of 2 mm on a 30 mm plate,
/// 1 s simulated) with a verification of 2 runs, on the built-in engine.
fn heap_campaign(dir: &Path) -> PathBuf {
    let spec = r#"study "small heap" { seed 1 }
material glass { density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }
particle bead { material glass  shape sphere(diameter 2 mm) }
contact hertz_mindlin + rolling(constant_torque)
parameter mu "friction" in 0.4 .. 0.8
interaction glass ~ glass { restitution 0.3  static_friction mu  rolling_friction 0.2 }
test heap {
  body plate cylinder(diameter 30 mm, height 2 mm) { material glass }
  body table plane() { material glass  at (0, 0, -30) mm }
  factory fill {
    region box(min (-2, -2, 8) mm, max (2, 2, 20) mm)
    feed bead(mass 5 g, rate 20 g/s)
  }
  run { timestep 20 %  end settled(max 1 s) }
  response angle = repose_angle(on plate)
}
measure heap.angle = 38 deg ± 3 deg (n 5)
design {
  calibrate bayesian(budget 5, initial 3)
  verify    replicates(2, tolerance 20 %)
}
"#;
    let path = dir.join("heap.calib");
    std::fs::write(&path, spec).expect("write spec");
    path
}

/// `calib run` (not quiet): its stderr.
fn run_loud(spec: &Path, out: &Path, store: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_calib"))
        .arg("run")
        .arg(spec)
        .arg("--out")
        .arg(out)
        .arg("--store")
        .arg(store)
        .args(["--jobs", "2"])
        .output()
        .expect("calib run");
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{err}");
    err
}

/// The piles of a calibration (#17.2): plots/pile_<stage>_<n>.svg for the start design's
/// centre run and each verification run, in report.md and report.html under "Piles";
/// drawn by running each again once (its angle bit for bit the stored one), then kept in
/// the store and drawn from there (no run, the same SVG); a kept view that no longer
/// matches its run's record is not trusted: the run is run again.
#[test]
fn the_piles_of_a_calibration_are_drawn_and_kept() {
    let dir = tmpdir("piles");
    let spec = heap_campaign(&dir);
    let store = dir.join("store");
    let err = run_loud(&spec, &dir.join("out1"), &store);
    let again = err.matches("again to draw its pile").count();
    assert!(again >= 2, "{err}");
    assert!(!err.contains("plot not drawn"), "{err}");
    let out = dir.join("out1");
    let piles: Vec<String> = std::fs::read_dir(out.join("plots"))
        .expect("plots")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with("pile_calibrate_"))
        .collect();
    assert_eq!(piles.len(), again, "{piles:?}");
    let report: serde_json::Value =
        serde_json::from_str(&read(&out.join("report.json"))).expect("json");
    let cal = &report["stages"][0];
    let verified = cal["verifications"]
        .as_array()
        .and_then(|v| v.last())
        .expect("a verification");
    let n_verify = verified["targets"][0]["runs"]
        .as_array()
        .expect("runs")
        .len();
    assert_eq!(
        piles.len(),
        1 + n_verify,
        "the centre run and each verification run"
    );
    let md = read(&out.join("report.md"));
    let html = read(&out.join("report.html"));
    assert!(md.contains("## Piles") && html.contains(">Piles</h2>"));
    check_plots_and_labels(&out);
    for p in &piles {
        let svg = read(&out.join("plots").join(p));
        check_svg(p, &svg);
        assert!(svg.contains("angle of repose"), "{p}");
    }
    let kept: Vec<PathBuf> = std::fs::read_dir(store.join("piles"))
        .expect("piles kept in the store")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(kept.len(), piles.len());
    // From the store: nothing run, the same pictures.
    let err = run_loud(&spec, &dir.join("out2"), &store);
    assert!(!err.contains("again to draw its pile"), "{err}");
    for p in &piles {
        assert_eq!(
            read(&out.join("plots").join(p)),
            read(&dir.join("out2/plots").join(p)),
            "{p}"
        );
    }
    // A kept view whose angle is not its record's: run again, and the same picture.
    let mut v: serde_json::Value = serde_json::from_str(&read(&kept[0])).expect("kept json");
    let a = v["views"][0][1]["angle"].as_f64().expect("angle");
    v["views"][0][1]["angle"] = serde_json::json!(a * 1.01);
    std::fs::write(&kept[0], v.to_string()).expect("tamper");
    let err = run_loud(&spec, &dir.join("out3"), &store);
    assert_eq!(err.matches("again to draw its pile").count(), 1, "{err}");
    for p in &piles {
        assert_eq!(
            read(&out.join("plots").join(p)),
            read(&dir.join("out3/plots").join(p)),
            "{p}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The runs a classic chain's report shows the piles of (#17.2): the surface design's
/// first centre point and each verification run, numbered as the runs table numbers
/// them (.ci/browser-small.calib: Box–Behnken with 3 centres, 3 verification runs).
#[test]
fn the_piles_of_a_classic_chain_are_its_centre_and_verification_runs() {
    use calib::run::campaign::{self, Options, StageResult};
    let path = root().join(".ci/browser-small.calib");
    let (spec, d) = calib::check::check(&read(&path), &calib::cli::check::DiskFiles::beside(&path));
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let store = calib::run::store::MemoryStore::default();
    let opts = Options {
        fidelity: "full".into(),
        jobs: 2,
    };
    let c = campaign::run(&spec, &opts, &store, &Default::default(), &|_| {}).expect("campaign");
    let picked = calib::report::pile::pile_runs(&c);
    let centre = c
        .stages
        .iter()
        .find_map(|s| match s {
            StageResult::Surface { design, .. } => design
                .iter()
                .find(|d| d.coded.iter().all(|x| *x == 0.0))
                .map(|d| d.run),
            _ => None,
        })
        .expect("a centre point");
    let stems: Vec<&str> = picked.iter().map(|p| p.stem.as_str()).collect();
    let want = format!("pile_surface_{centre}");
    assert_eq!(
        stems,
        [
            want.as_str(),
            "pile_verify_1",
            "pile_verify_2",
            "pile_verify_3"
        ]
    );
    assert_eq!(c.runs[picked[0].row].stage, "surface");
    assert!(picked[1..].iter().all(|p| c.runs[p.row].stage == "verify"));
    assert!(
        picked[1].label.contains("verification run 1 of 3"),
        "{}",
        picked[1].label
    );
}
