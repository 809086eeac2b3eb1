//! Measurements: `measure` items, each a test's response at its conditions, written inline
//! or read from a CSV file (through [`crate::csv`]), checked against the test, its
//! conditions and the response's possible values.

use super::design::declared_tests;
use super::spec::*;
use super::{Bounds, Checker};
use crate::diagnostics::{did_you_mean, Code, Diagnostic};
use crate::syntax::ast::{self, Item, MeasureSource};
use crate::units::{parse_unit, Dim};
use indexmap::IndexMap;

impl Checker<'_> {
    pub(super) fn measurements(
        &mut self,
        file: &ast::File,
        tests: &IndexMap<String, Test>,
    ) -> Vec<Measurement> {
        let mut out = Vec::new();
        let test_names = declared_tests(file);
        for item in &file.items {
            let Item::Measure(m) = item else { continue };
            let [t, r] = m.target.as_slice() else {
                self.err(
                    Diagnostic::new(
                        Code::MeasureResponse,
                        m.target_span,
                        "a measurement names `test.response`",
                    )
                    .label("expected two names joined by `.`")
                    .help("write `measure funnel.stacking_angle = 41.27 deg`"),
                );
                continue;
            };
            if !test_names.contains(&t.name) {
                let c: Vec<&str> = test_names.iter().map(String::as_str).collect();
                self.unknown(
                    Code::MeasureResponse,
                    "test",
                    t,
                    &c,
                    "define the test first: `test NAME { ... }`",
                );
                continue;
            }
            // A test with errors is not in `tests`; its own diagnostics say why.
            let Some(test) = tests.get(&t.name) else {
                continue;
            };
            let Some(resp) = test.responses.get(&r.name) else {
                let c: Vec<&str> = test.responses.keys().map(String::as_str).collect();
                let mut d = Diagnostic::new(
                    Code::MeasureResponse,
                    r.span,
                    format!("test `{}` has no response `{}`", t.name, r.name),
                )
                .label("unknown response");
                d = d.did_you_mean(
                    &r.name,
                    c.iter().copied(),
                    format!("responses of `{}`: {}", t.name, c.join(", ")),
                );
                self.err(d);
                continue;
            };
            let dim = resp.dim();
            match &m.source {
                MeasureSource::Inline { value, sd, n } => {
                    let Some(at) = self.measure_at(m, test, &t.name) else {
                        continue;
                    };
                    let (bounds, kind) = measured_bounds(resp);
                    let what = format!("measured {kind} `{}`", r.name);
                    let Some(v) = self.bounded(value, dim, bounds, &what) else {
                        continue;
                    };
                    let sd = match sd {
                        Some(s) => {
                            match self.bounded(s, dim, Bounds::NON_NEGATIVE, "standard deviation") {
                                Some(x) => Some(x),
                                None => continue,
                            }
                        }
                        None => None,
                    };
                    let n = match n {
                        Some((0, span)) => {
                            self.err(
                                Diagnostic::new(
                                    Code::OutOfBounds,
                                    *span,
                                    "the number of repeats must be at least 1",
                                )
                                .label("zero repeats")
                                .help("write `(n 10)` for ten repeats"),
                            );
                            continue;
                        }
                        Some((k, _)) => Some(*k),
                        None => None,
                    };
                    out.push(Measurement {
                        test: t.name.clone(),
                        response: r.name.clone(),
                        at,
                        value: v,
                        sd,
                        n,
                        span: m.span,
                    });
                }
                MeasureSource::File(path) => {
                    if !m.at.is_empty() {
                        self.err(
                            Diagnostic::new(
                                Code::MeasureCondition,
                                m.target_span,
                                "a measurement file carries its own conditions",
                            )
                            .label("`at` with `from`")
                            .help("put the conditions in the file's columns"),
                        );
                        continue;
                    }
                    let Some(text) = self.files.read(&path.value) else {
                        self.err(
                            Diagnostic::new(
                                Code::FileNotFound,
                                path.span,
                                format!("measurement file `{}` does not exist", path.value),
                            )
                            .label("no such file")
                            .help("paths are relative to the folder of the spec"),
                        );
                        continue;
                    };
                    match parse_measure_csv(&text, test, dim, measured_bounds(resp)) {
                        Ok((rows, repeats)) => {
                            for e in repeats {
                                self.err(
                                    Diagnostic::new(Code::MeasureRowRepeated, path.span, format!("`{}`: {e}", path.value))
                                        .label("a row repeated")
                                        .help("delete the repeated row; repeats of a measurement are one row with `sd` and `n`"),
                                );
                            }
                            out.extend(rows.into_iter().map(|(at, value, sd, n)| Measurement { test: t.name.clone(), response: r.name.clone(), at, value, sd, n, span: m.span }))
                        }
                        Err(CsvError::Malformed(e)) => self.err(
                            Diagnostic::new(Code::MeasureFile, path.span, format!("`{}`: {e}", path.value))
                                .label("malformed file")
                                .help("header: one column per condition (`name [unit]`), then `value [unit]`, optional `sd [unit]` and `n`"),
                        ),
                        Err(CsvError::Conflict(e)) => self.err(
                            Diagnostic::new(Code::MeasureConflict, path.span, format!("`{}`: {e}", path.value))
                                .label("two values for one measurement")
                                .help("give one row per condition: the mean of the repeats, with `sd` and `n`"),
                        ),
                    }
                }
            }
        }
        out
    }

    /// The condition values of an inline measurement, one per test condition.
    fn measure_at(
        &mut self,
        m: &ast::Measure,
        test: &Test,
        tname: &str,
    ) -> Option<Vec<(String, f64)>> {
        let mut at: IndexMap<String, f64> = IndexMap::new();
        for a in &m.at {
            let Some(k) = &a.key else {
                self.err(
                    Diagnostic::new(
                        Code::MeasureCondition,
                        a.span,
                        "conditions are written `name value`",
                    )
                    .label("unnamed")
                    .help("write `at (drop_height 100 mm)`"),
                );
                return None;
            };
            let Some(c) = test.conditions.get(&k.name) else {
                let names: Vec<&str> = test.conditions.keys().map(String::as_str).collect();
                let mut d = Diagnostic::new(
                    Code::MeasureCondition,
                    k.span,
                    format!("test `{tname}` has no condition `{}`", k.name),
                )
                .label("unknown condition");
                d = match did_you_mean(&k.name, names.iter().copied()) {
                    Some(s) => d.help(format!("did you mean `{s}`?")),
                    None if names.is_empty() => d.help(format!(
                        "declare it in the test: `condition {} in [...]`",
                        k.name
                    )),
                    None => d.help(format!("conditions of `{tname}`: {}", names.join(", "))),
                };
                self.err(d);
                return None;
            };
            let x = self.literal(&a.value, c.dim, &format!("condition `{}`", k.name))?;
            if !c
                .values
                .iter()
                .any(|v| (v - x).abs() <= 1e-9 * v.abs().max(1e-300))
            {
                self.err(
                    Diagnostic::new(Code::MeasureCondition, a.value.span, format!("`{}` is not one of the values of condition `{}`", super::trim_number(x), k.name))
                        .label("not a declared value")
                        .help("measure at a value listed in the test's `condition`, or add the value there"),
                );
                return None;
            }
            at.insert(k.name.clone(), x);
        }
        let mut out = Vec::new();
        for (name, c) in &test.conditions {
            match at.get(name) {
                Some(x) => out.push((name.clone(), *x)),
                None if c.derived.is_some() => {
                    out.push((name.clone(), derived_value(c, &out)));
                }
                None if c.values.len() == 1 => out.push((name.clone(), c.values[0])),
                None => {
                    self.err(
                        Diagnostic::new(
                            Code::MeasureCondition,
                            m.target_span,
                            format!("the measurement does not say at which `{name}` it was taken"),
                        )
                        .label("condition missing")
                        .help(format!("add `at ({name} VALUE)` after the response")),
                    );
                    return None;
                }
            }
        }
        if let Err(msg) = consistent(test, &out) {
            self.err(
                Diagnostic::new(Code::MeasureCondition, m.target_span, msg)
                    .label("conditions that do not go together")
                    .help("give the values of one row of zipped lists, and derived conditions as their expression gives them (or leave them out)"),
            );
            return None;
        }
        Some(out)
    }
}

/// The values a measurement of `resp` can take, and what the response measures: a repose
/// angle lies strictly between a flat layer (0) and a vertical wall (90 deg); a bulk density
/// is positive; heights, masses, flow rates and energies cannot be negative (0 is a real
/// outcome: an empty cup, a blocked outlet).
fn measured_bounds(resp: &Response) -> (Bounds, &'static str) {
    match resp {
        Response::ReposeAngle { .. } => (
            Bounds {
                lo: 0.0,
                lo_open: true,
                hi: std::f64::consts::FRAC_PI_2,
                hi_open: true,
            },
            "repose angle",
        ),
        Response::PileHeight { .. } => (Bounds::NON_NEGATIVE, "pile height"),
        Response::MassIn { .. } => (Bounds::NON_NEGATIVE, "mass"),
        Response::BulkDensity { .. } => (Bounds::POSITIVE, "bulk density"),
        Response::DischargeRate { .. } => (Bounds::NON_NEGATIVE, "discharge rate"),
        Response::KineticEnergy => (Bounds::NON_NEGATIVE, "kinetic energy"),
    }
}
type Row = (Vec<(String, f64)>, f64, Option<f64>, Option<u64>);

/// The value of a derived condition given the conditions before it.
fn derived_value(c: &Condition, before: &[(String, f64)]) -> f64 {
    let known = |n: &str| before.iter().find(|(m, _)| m == n).map(|(_, x)| *x);
    c.derived
        .as_ref()
        .and_then(|e| e.eval(&|_| None, &known))
        .map_or(f64::NAN, crate::check::round_expression)
}

/// Whether condition values go together: zipped ones from one row of their lists, derived
/// ones as their expression gives them (relative 1e-9).
fn consistent(test: &Test, at: &[(String, f64)]) -> Result<(), String> {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300);
    let get = |n: &str| at.iter().find(|(m, _)| m == n).map(|(_, x)| *x);
    for group in &test.zip {
        let rows: Vec<Option<usize>> = group
            .iter()
            .map(|n| {
                let x = get(n)?;
                test.conditions
                    .get(n)?
                    .values
                    .iter()
                    .position(|v| close(*v, x))
            })
            .collect();
        if rows.windows(2).any(|w| w[0] != w[1]) {
            return Err(format!(
                "the zipped conditions {} take values of different rows",
                group
                    .iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    for (k, (name, x)) in at.iter().enumerate() {
        let Some(c) = test.conditions.get(name).filter(|c| c.derived.is_some()) else {
            continue;
        };
        let want = derived_value(c, &at[..k]);
        if !close(want, *x) {
            return Err(format!(
                "condition `{name}` is {} here, but its expression gives {}",
                super::trim_number(*x),
                super::trim_number(want)
            ));
        }
    }
    Ok(())
}

/// Why a measurement file cannot be used.
enum CsvError {
    /// Its layout or a cell (E0802).
    Malformed(String),
    /// Two rows at the same conditions with different values (E0805).
    Conflict(String),
}

impl From<String> for CsvError {
    fn from(e: String) -> Self {
        CsvError::Malformed(e)
    }
}

/// Parse a measurement CSV: one column per test condition (`name [unit]`), `value [unit]`,
/// optional `sd [unit]` and `n`; each value within `bounds` (a `kind` of response). Errors
/// name the row and column. A row that repeats an earlier one exactly is counted once and
/// named in the second list; two rows at the same conditions with different values are an
/// error (one row is one measurement: repeats are its `sd` and `n`).
fn parse_measure_csv(
    text: &str,
    test: &Test,
    dim: Dim,
    bounds: (Bounds, &str),
) -> Result<(Vec<Row>, Vec<String>), CsvError> {
    let mut rows: Vec<Row> = Vec::new();
    // Per kept row: its line and its value as written.
    let mut seen: Vec<(usize, String)> = Vec::new();
    let mut repeats = Vec::new();
    for (lineno, row, written, at) in measure_rows(text, test, dim, bounds)? {
        match rows.iter().position(|r| r.0 == row.0) {
            Some(k) if rows[k] == row => repeats.push(format!(
                "line {lineno} repeats line {} ({at}): counted once",
                seen[k].0
            )),
            Some(k) => {
                return Err(CsvError::Conflict(format!(
                    "lines {} and {lineno} both measure at {at}: {} and {written}",
                    seen[k].0, seen[k].1
                )))
            }
            None => {
                rows.push(row);
                seen.push((lineno, written));
            }
        }
    }
    Ok((rows, repeats))
}

/// The rows of a measurement file, each with its line, its value as written and its
/// conditions as written.
fn measure_rows(
    text: &str,
    test: &Test,
    dim: Dim,
    (bounds, kind): (Bounds, &str),
) -> Result<Vec<(usize, Row, String, String)>, String> {
    let (header, table) = crate::csv::numeric(text)?;
    struct Col {
        name: String,
        factor: f64,
        /// ` UNIT` as the header writes it (empty without a unit).
        unit: String,
    }
    let mut cols = Vec::new();
    for cell in &header {
        let (name, unit) = match cell.find('[') {
            Some(i) => (
                cell[..i].trim(),
                Some(cell[i + 1..].trim_end_matches(']').trim()),
            ),
            None => (cell.as_str(), None),
        };
        let want = match name {
            "value" | "sd" => dim,
            "n" => Dim::NONE,
            c => match test.conditions.get(c) {
                Some(cond) => cond.dim,
                None => {
                    let known: Vec<&str> = test.conditions.keys().map(String::as_str).collect();
                    return Err(format!(
                        "column `{c}` is no condition of the test (conditions: {})",
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ));
                }
            },
        };
        let factor = match unit {
            Some(u) => match parse_unit(u) {
                Some((f, d)) if d == want => f,
                Some((_, d)) => {
                    return Err(format!(
                        "column `{name}` is in `{u}`, {}, but needs {}",
                        d.name(),
                        want.name()
                    ))
                }
                None => return Err(format!("column `{name}`: unknown unit `{u}`")),
            },
            None if want == Dim::NONE => 1.0,
            None => {
                return Err(format!(
                    "column `{name}` needs a unit: write `{name} [{}]`",
                    want.example_unit()
                ))
            }
        };
        cols.push(Col {
            name: name.to_string(),
            factor,
            unit: unit.map(|u| format!(" {u}")).unwrap_or_default(),
        });
    }
    if !cols.iter().any(|c| c.name == "value") {
        return Err("the header has no `value` column".into());
    }
    for cname in test.conditions.keys() {
        let cond = &test.conditions[cname];
        if cond.derived.is_none() && cond.values.len() > 1 && !cols.iter().any(|c| &c.name == cname)
        {
            return Err(format!("the header has no column for condition `{cname}`"));
        }
    }
    let mut rows = Vec::new();
    for (lineno, cells) in table {
        let (mut written, mut where_) = (String::new(), Vec::new());
        let mut at = Vec::new();
        let (mut value, mut sd, mut n) = (None, None, None);
        for (col, &x) in cols.iter().zip(&cells) {
            let si = x * col.factor;
            match col.name.as_str() {
                "value" if !bounds.contains(si) => {
                    return Err(format!(
                        "line {lineno}: a {kind} of {x}{} is impossible: it must be {}{}",
                        col.unit,
                        bounds.describe(col.factor),
                        col.unit
                    ))
                }
                "value" => {
                    value = Some(si);
                    written = format!("{x}{}", col.unit);
                }
                "sd" if si < 0.0 => {
                    return Err(format!("line {lineno}: a negative standard deviation"))
                }
                "sd" => sd = Some(si),
                "n" if x < 1.0 || x.fract() != 0.0 => {
                    return Err(format!("line {lineno}: `n` must be a whole number ≥ 1"))
                }
                "n" => n = Some(x as u64),
                c => {
                    let cond = &test.conditions[c];
                    if !cond
                        .values
                        .iter()
                        .any(|v| (v - si).abs() <= 1e-9 * v.abs().max(1e-300))
                    {
                        return Err(format!(
                            "line {lineno}: `{x}` is not one of the values of condition `{c}`"
                        ));
                    }
                    at.push((c.to_string(), si));
                    where_.push(format!("{c} {x}{}", col.unit));
                }
            }
        }
        // Conditions in the test's order; single-valued conditions may be left out.
        let mut ordered = Vec::new();
        for (cname, cond) in &test.conditions {
            match at.iter().find(|(n, _)| n == cname) {
                Some(p) => ordered.push(p.clone()),
                None if cond.derived.is_some() => {
                    ordered.push((cname.clone(), derived_value(cond, &ordered)))
                }
                None => ordered.push((cname.clone(), cond.values[0])),
            }
        }
        consistent(test, &ordered).map_err(|m| format!("line {lineno}: {m}"))?;
        let where_ = if where_.is_empty() {
            "the test's conditions".to_string()
        } else {
            where_.join(", ")
        };
        rows.push((
            lineno,
            (ordered, value.unwrap_or_default(), sd, n),
            written,
            where_,
        ));
    }
    Ok(rows)
}
