//! Measurements (inline or from CSV) and the design sequence.

use super::spec::*;
use super::{Bounds, Checker};
use crate::diagnostics::{did_you_mean, Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, Item, MeasureSource, ValueKind};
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
                d = match did_you_mean(&r.name, c.iter().copied()) {
                    Some(s) => d.help(format!("did you mean `{s}`?")),
                    None => d.help(format!("responses of `{}`: {}", t.name, c.join(", "))),
                };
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

    pub(super) fn design(
        &mut self,
        file: &ast::File,
        params: &IndexMap<String, Parameter>,
        measurements: &[Measurement],
        tests: &IndexMap<String, Test>,
    ) -> Vec<Stage> {
        let mut blocks = file.items.iter().filter_map(|i| match i {
            Item::Design { block, span } => Some((block, *span)),
            _ => None,
        });
        let Some((block, design_span)) = blocks.next() else {
            return Vec::new();
        };
        if declared_tests(file).is_empty() {
            self.err(
                Diagnostic::new(
                    Code::MissingItem,
                    Span::new(design_span.start, design_span.start + "design".len()),
                    "the spec has a `design` but no `test`",
                )
                .label("nothing for the design to run")
                .help("add the test the design calibrates against: `test NAME { body ...  factory ...  run { ... }  response ... }`"),
            );
        }
        for (_, span) in blocks {
            self.err(
                Diagnostic::new(Code::Duplicate, span, "a spec has one `design` block")
                    .label("second design")
                    .help("merge the stages into one block"),
            );
        }
        const ORDER: [&str; 6] = [
            "screen",
            "climb",
            "surface",
            "optimise",
            "calibrate",
            "verify",
        ];
        // Free parameters as declared: one with an error in its range is still a factor, so
        // the design's factor counts do not echo that error.
        let free: Vec<String> = self
            .params
            .iter()
            .filter(|(_, p)| p.fixed.is_none())
            .map(|(n, _)| n.clone())
            .collect();
        let declared_tests = declared_tests(file);
        let declared_measures: Vec<(String, String)> = file
            .items
            .iter()
            .filter_map(|i| match i {
                Item::Measure(m) => match m.target.as_slice() {
                    [t, r] => Some((t.name.clone(), r.name.clone())),
                    _ => None,
                },
                _ => None,
            })
            .collect();
        let mut stages = Vec::new();
        let mut last: Option<(usize, Span)> = None;
        let mut seen: Vec<&str> = Vec::new();
        for p in &block.props {
            let key = p.key.name.as_str();
            let key = if key == "optimize" { "optimise" } else { key };
            let Some(rank) = ORDER.iter().position(|s| *s == key) else {
                let mut d = Diagnostic::new(
                    Code::DesignStage,
                    p.key.span,
                    format!("unknown design stage `{key}`"),
                )
                .label("not a stage");
                d = match did_you_mean(key, ORDER) {
                    Some(s) => d.help(format!("did you mean `{s}`?")),
                    None => d.help(
                        "stages, in order: screen, climb, surface, optimise, calibrate, verify",
                    ),
                };
                self.err(d);
                continue;
            };
            if seen.contains(&key) {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        p.key.span,
                        format!("stage `{key}` appears twice"),
                    )
                    .label("repeated stage")
                    .help("give each stage once"),
                );
                continue;
            }
            if let Some((r, span)) = last {
                if rank < r {
                    self.err(
                        Diagnostic::new(
                            Code::DesignStage,
                            p.key.span,
                            format!("`{key}` must come before `{}`", ORDER[r]),
                        )
                        .label("out of order")
                        .also(span, "later stage given first")
                        .help("stages run in order: screen, climb, surface, optimise, calibrate, verify"),
                    );
                    continue;
                }
            }
            seen.push(key);
            last = Some((rank, p.key.span));
            let prior: Vec<&str> = seen[..seen.len() - 1].to_vec();
            let stage = match key {
                "screen" => self.screen(&p.value, free.len()),
                "climb" => self.climb(&p.value, params, &prior),
                "surface" => self.surface(&p.value, params, &prior, &free),
                "optimise" => self.optimise(
                    &p.value,
                    measurements,
                    tests,
                    &declared_tests,
                    &declared_measures,
                    &prior,
                ),
                "calibrate" => {
                    self.calibrate(&p.value, params, !declared_measures.is_empty(), &prior)
                }
                _ => self.verify(&p.value, &prior),
            };
            if let Some(s) = stage {
                stages.push(s);
            }
        }
        stages
    }

    fn stage_call<'v>(
        &mut self,
        v: &'v ast::Value,
        stage: &str,
        names: &[&str],
        example: &str,
    ) -> Option<&'v ast::Call> {
        match &v.kind {
            ValueKind::Call(c) if names.contains(&c.name.name.as_str()) => Some(c),
            ValueKind::Call(c) => {
                let mut d = Diagnostic::new(
                    Code::DesignStage,
                    c.name.span,
                    format!("unknown {stage} method `{}`", c.name.name),
                )
                .label("not a method");
                d = match did_you_mean(&c.name.name, names.iter().copied()) {
                    Some(s) => d.help(format!("did you mean `{s}`?")),
                    None => d.help(format!("{stage} methods: {}", names.join(", "))),
                };
                self.err(d);
                None
            }
            _ => {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        v.span,
                        format!("the {stage} stage takes a method call"),
                    )
                    .label("not a call")
                    .help(format!("write `{stage} {example}`")),
                );
                None
            }
        }
    }

    fn count_arg(&mut self, c: &ast::Call, key: &str, default: u32, min: u32) -> Option<u32> {
        match c.named(key) {
            Some(a) => self.count(&a.value, min, key),
            None => Some(default),
        }
    }

    fn screen(&mut self, v: &ast::Value, nfree: usize) -> Option<Stage> {
        let c = self.stage_call(
            v,
            "screen",
            &["plackett_burman"],
            "plackett_burman(runs 20, centers 1)",
        )?;
        self.args_only(c, &["runs", "centers", "alpha"], "plackett_burman");
        let runs = self
            .arg(c, "runs", "plackett_burman", "20")
            .and_then(|a| self.count(&a.value, 1, "runs"));
        let centers = self.count_arg(c, "centers", 0, 0);
        let alpha = match c.named("alpha") {
            Some(a) => self.bounded(
                &a.value,
                Dim::NONE,
                Bounds {
                    lo: 0.0,
                    lo_open: true,
                    hi: 1.0,
                    hi_open: true,
                },
                "alpha",
            ),
            None => Some(0.05),
        };
        let runs = runs?;
        let span = c.named("runs").map_or(c.span, |a| a.value.span);
        const SIZES: [u32; 10] = [8, 12, 16, 20, 24, 28, 32, 36, 44, 48];
        if runs % 4 != 0 || !SIZES.contains(&runs) {
            let ok = SIZES
                .iter()
                .find(|&&n| n as usize > nfree)
                .copied()
                .unwrap_or(48);
            self.err(
                Diagnostic::new(Code::PlackettBurman, span, format!("a Plackett-Burman design has 8, 12, 16, 20, 24, 28, 32, 36, 44 or 48 runs, not {runs}"))
                    .label("not a Plackett-Burman size")
                    .help(format!("with {nfree} free parameters use `runs {ok}`")),
            );
            return None;
        }
        // A parameter lost to a syntax error would make the counts below echoes of it.
        let lost = self.broken.iter().any(|(k, _)| k == "parameter");
        if lost {
            return None;
        }
        if runs as usize <= nfree {
            let ok = SIZES.iter().find(|&&n| n as usize > nfree);
            let help = match ok {
                Some(n) => format!("use `runs {n}`, or fix some parameters with `fixed VALUE`"),
                None => {
                    "screen at most 47 parameters: fix the others with `fixed VALUE`".to_string()
                }
            };
            self.err(
                Diagnostic::new(Code::PlackettBurman, span, format!("{runs} runs cannot screen {nfree} free parameters: the runs must exceed the factors"))
                    .label("too few runs")
                    .help(help),
            );
            return None;
        }
        if nfree == 0 {
            self.err(
                Diagnostic::new(
                    Code::PlackettBurman,
                    c.span,
                    "there are no free parameters to screen",
                )
                .label("nothing to screen")
                .help("declare parameters with `parameter NAME in LOW .. HIGH`"),
            );
            return None;
        }
        Some(Stage::Screen {
            runs,
            centers: centers?,
            alpha: alpha?,
        })
    }

    /// The `factors [a, b]` argument, names checked against the parameters.
    fn factors_arg(
        &mut self,
        c: &ast::Call,
        params: &IndexMap<String, Parameter>,
    ) -> Option<Option<Vec<String>>> {
        let Some(a) = c.named("factors") else {
            return Some(None);
        };
        let ValueKind::List(items) = &a.value.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    a.value.span,
                    "`factors` is a list of parameter names",
                )
                .label("not a list")
                .help("write `factors [x1, x4]`"),
            );
            return None;
        };
        let mut out = Vec::new();
        for v in items {
            match v.as_ident() {
                Some(id) if params.contains_key(&id.name) => out.push(id.name.clone()),
                Some(id) => {
                    let names: Vec<&str> = params.keys().map(String::as_str).collect();
                    self.unknown(
                        Code::UndeclaredParameter,
                        "parameter",
                        id,
                        &names,
                        "declare it with `parameter NAME in LOW .. HIGH`",
                    );
                    return None;
                }
                None => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            v.span,
                            "`factors` lists parameter names",
                        )
                        .label("not a name")
                        .help("write `factors [x1, x4]`"),
                    );
                    return None;
                }
            }
        }
        Some(Some(out))
    }

    fn climb(
        &mut self,
        v: &ast::Value,
        params: &IndexMap<String, Parameter>,
        prior: &[&str],
    ) -> Option<Stage> {
        let c = self.stage_call(v, "climb", &["steepest", "gradient"], "steepest(steps 6)")?;
        let method = if c.name.name == "gradient" {
            self.args_only(c, &["steps", "step", "factors"], "gradient");
            let step = match c.named("step") {
                Some(a) => {
                    self.bounded(&a.value, Dim::NONE, Bounds::POSITIVE, "step (coded units)")?
                }
                None => 0.5,
            };
            ClimbMethod::Gradient { step }
        } else {
            self.args_only(c, &["steps", "factors"], "steepest");
            ClimbMethod::Path
        };
        let steps = self.count_arg(c, "steps", 6, 2)?;
        let factors = self.factors_arg(c, params)?;
        if factors.is_none() && !prior.contains(&"screen") {
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    c.span,
                    "the climb has no factors: there is no screen before it",
                )
                .label("which parameters to climb?")
                .help("add a `screen` stage, or name them: `steepest(steps 6, factors [x1, x4])`"),
            );
            return None;
        }
        Some(Stage::Climb {
            method,
            steps,
            factors: factors.unwrap_or_default(),
        })
    }

    fn surface(
        &mut self,
        v: &ast::Value,
        params: &IndexMap<String, Parameter>,
        prior: &[&str],
        free: &[String],
    ) -> Option<Stage> {
        let c = self.stage_call(
            v,
            "surface",
            &["box_behnken", "central_composite"],
            "box_behnken(centers 5)",
        )?;
        let design = if c.name.name == "box_behnken" {
            self.args_only(c, &["centers", "factors"], "box_behnken");
            SurfaceDesign::BoxBehnken
        } else {
            self.args_only(c, &["centers", "factors", "alpha"], "central_composite");
            let alpha = match c
                .named("alpha")
                .map(|a| (a, a.value.as_ident().map(|i| i.name.as_str())))
            {
                None => CcdAlpha::Rotatable,
                Some((_, Some("rotatable"))) => CcdAlpha::Rotatable,
                Some((_, Some("spherical"))) => CcdAlpha::Spherical,
                Some((_, Some("face_centred" | "face_centered"))) => CcdAlpha::FaceCentred,
                Some((_, Some("practical"))) => CcdAlpha::Practical,
                Some((_, Some("orthogonal"))) => CcdAlpha::Orthogonal,
                Some((a, _)) => {
                    self.err(
                        Diagnostic::new(Code::DesignStage, a.value.span, "unknown axial distance")
                            .label("not an alpha choice")
                            .help(
                                "alpha: rotatable, spherical, face_centred, practical, orthogonal",
                            ),
                    );
                    return None;
                }
            };
            SurfaceDesign::CentralComposite { alpha }
        };
        let centers = self.count_arg(c, "centers", 5, 0)?;
        let factors = self.factors_arg(c, params)?;
        // The factor count is known now unless a screen or climb will choose it.
        let k = match &factors {
            Some(f) => Some(f.len()),
            None if prior.contains(&"screen") || prior.contains(&"climb") => None,
            None => Some(free.len()),
        };
        let lost = factors.is_none() && self.broken.iter().any(|(k, _)| k == "parameter");
        if let Some(k) = k.filter(|_| !lost) {
            let (lo, hi) = if design == SurfaceDesign::BoxBehnken {
                (3, 7)
            } else {
                (2, 10)
            };
            if k < lo || k > hi {
                let name = if design == SurfaceDesign::BoxBehnken {
                    "Box-Behnken"
                } else {
                    "central composite"
                };
                self.err(
                    Diagnostic::new(
                        Code::BoxBehnken,
                        c.span,
                        format!("a {name} design needs {lo} to {hi} factors, this one has {k}"),
                    )
                    .label("factor count out of range")
                    .help(if k < lo {
                        "add factors, or use `central_composite` for two"
                    } else {
                        "screen first, or list fewer `factors [...]`"
                    }),
                );
                return None;
            }
        }
        Some(Stage::Surface {
            design,
            centers,
            factors: factors.unwrap_or_default(),
        })
    }

    fn optimise(
        &mut self,
        v: &ast::Value,
        measurements: &[Measurement],
        tests: &IndexMap<String, Test>,
        declared_tests: &[String],
        declared_measures: &[(String, String)],
        prior: &[&str],
    ) -> Option<Stage> {
        let c = self.stage_call(
            v,
            "optimise",
            &["target", "desirability"],
            "target(funnel.stacking_angle)",
        )?;
        let mut goals = Vec::new();
        let goal_of = |key: Option<&str>| match key {
            None | Some("target") => Some(GoalKind::Target),
            Some("minimise" | "minimize") => Some(GoalKind::Minimise),
            Some("maximise" | "maximize") => Some(GoalKind::Maximise),
            _ => None,
        };
        for a in &c.args {
            let key = a.key.as_ref().map(|k| k.name.as_str());
            if c.name.name == "target" && key.is_some() {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        a.span,
                        "`target(...)` lists responses to match",
                    )
                    .label("unexpected argument")
                    .help(
                        "for goals of several kinds use `desirability(target a.b, maximise c.d)`",
                    ),
                );
                return None;
            }
            let Some(kind) = goal_of(key) else {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        a.span,
                        "a desirability goal is `target`, `minimise` or `maximise`",
                    )
                    .label("unknown goal")
                    .help("write `desirability(target funnel.stacking_angle)`"),
                );
                return None;
            };
            let ValueKind::Path(p) = &a.value.kind else {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        a.value.span,
                        "a goal names `test.response`",
                    )
                    .label("not a response")
                    .help("write e.g. `funnel.stacking_angle`"),
                );
                return None;
            };
            let [t, r] = p.as_slice() else {
                self.err(
                    Diagnostic::new(
                        Code::DesignStage,
                        a.value.span,
                        "a goal names `test.response`",
                    )
                    .label("expected two names")
                    .help("write e.g. `funnel.stacking_angle`"),
                );
                return None;
            };
            let known = tests
                .get(&t.name)
                .is_some_and(|tt| tt.responses.contains_key(&r.name));
            let lost_test = declared_tests.contains(&t.name) || self.is_broken("test", &t.name);
            if !known && !tests.contains_key(&t.name) && lost_test {
                // The test has errors of its own, or was lost to a syntax error (reported
                // there): not an unknown test or response.
                return None;
            }
            if !known {
                if tests.contains_key(&t.name) {
                    self.err(
                        Diagnostic::new(
                            Code::MeasureResponse,
                            a.value.span,
                            format!("`{}.{}` is not a response", t.name, r.name),
                        )
                        .label("unknown response")
                        .help("name a response defined in the test"),
                    );
                } else {
                    let names: Vec<&str> = tests.keys().map(String::as_str).collect();
                    self.unknown(
                        Code::MeasureResponse,
                        "test",
                        t,
                        &names,
                        "define the test first",
                    );
                }
                return None;
            }
            let measured = measurements
                .iter()
                .any(|m| m.test == t.name && m.response == r.name);
            // A measurement with errors of its own, or lost to a syntax error, is reported
            // there.
            let lost_measure = declared_measures
                .iter()
                .any(|(mt, mr)| *mt == t.name && *mr == r.name)
                || self.is_broken("measure", &t.name);
            if kind == GoalKind::Target && !measured && lost_measure {
                return None;
            }
            if kind == GoalKind::Target && !measured {
                self.err(
                    Diagnostic::new(
                        Code::OptimiseTarget,
                        a.value.span,
                        format!("the target `{}.{}` has no measurement", t.name, r.name),
                    )
                    .label("nothing to aim at")
                    .help(format!(
                        "add `measure {}.{} = VALUE UNIT ± SD UNIT`",
                        t.name, r.name
                    )),
                );
                return None;
            }
            goals.push(Goal {
                test: t.name.clone(),
                response: r.name.clone(),
                kind,
                weight: 1.0,
                importance: 3,
            });
        }
        if goals.is_empty() {
            self.err(
                Diagnostic::new(Code::DesignStage, c.span, "the optimisation has no goal")
                    .label("empty")
                    .help("write `target(funnel.stacking_angle)`"),
            );
            return None;
        }
        if !prior
            .iter()
            .any(|s| *s == "surface" || *s == "climb" || *s == "screen")
        {
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    c.span,
                    "nothing to optimise: no stage before it builds a model",
                )
                .label("no model")
                .help("add a `surface` stage before `optimise`"),
            );
            return None;
        }
        Some(Stage::Optimise { goals })
    }

    fn calibrate(
        &mut self,
        v: &ast::Value,
        params: &IndexMap<String, Parameter>,
        measured: bool,
        prior: &[&str],
    ) -> Option<Stage> {
        let c = self.stage_call(v, "calibrate", &["bayesian"], "bayesian(budget 30)")?;
        self.args_only(c, &["budget", "initial", "batch", "factors"], "bayesian");
        let budget = self.count_arg(c, "budget", 40, 4)?;
        let initial = self.count_arg(c, "initial", 0, 2)?;
        let batch = self.count_arg(c, "batch", 2, 1)?;
        let factors = self.factors_arg(c, params)?;
        if initial >= budget {
            let span = c.named("initial").map_or(c.span, |a| a.value.span);
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    span,
                    format!("a start of {initial} runs leaves nothing of a budget of {budget}"),
                )
                .label("start design as large as the budget")
                .help("give fewer `initial` runs or a larger `budget`"),
            );
            return None;
        }
        if prior.contains(&"optimise") {
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    c.span,
                    "`calibrate` finds its own optimum: it does not follow `optimise`",
                )
                .label("two optima")
                .help("drop `optimise`, or `calibrate` (a failed `verify` hands over to a calibration by itself)"),
            );
            return None;
        }
        if !measured {
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    c.span,
                    "there is nothing to calibrate to: the spec has no `measure`",
                )
                .label("no target")
                .help(
                    "add the measured value: `measure TEST.RESPONSE = VALUE UNIT ± SD UNIT (n N)`",
                ),
            );
            return None;
        }
        Some(Stage::Calibrate {
            method: CalibrateMethod::Bayesian,
            budget,
            initial,
            batch,
            factors: factors.unwrap_or_default(),
        })
    }

    fn verify(&mut self, v: &ast::Value, prior: &[&str]) -> Option<Stage> {
        let c = self.stage_call(v, "verify", &["replicates"], "replicates(3, tolerance 5 %)")?;
        self.args_allowed(c, &["tolerance", "budget"], "replicates", 1);
        let replicates = match c.positional().next() {
            Some(a) => self.count(&a.value, 1, "replicates")?,
            None => 3,
        };
        let tolerance = match c.named("tolerance") {
            Some(a) => self.bounded(&a.value, Dim::NONE, Bounds::POSITIVE, "tolerance")?,
            None => 0.05,
        };
        let budget = self.count_arg(c, "budget", 20, 0)?;
        if !prior.contains(&"optimise") && !prior.contains(&"calibrate") {
            self.err(
                Diagnostic::new(
                    Code::DesignStage,
                    c.span,
                    "verification needs an optimum: there is no `optimise` or `calibrate` before it",
                )
                .label("nothing to verify")
                .help("add `optimise target(TEST.RESPONSE)` or `calibrate bayesian(budget 30)` before `verify`"),
            );
            return None;
        }
        Some(Stage::Verify {
            replicates,
            tolerance,
            budget,
        })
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

/// The names of the tests the file defines (with or without errors).
fn declared_tests(file: &ast::File) -> Vec<String> {
    file.items
        .iter()
        .filter_map(|i| match i {
            Item::Test(t) => Some(t.name.name.clone()),
            _ => None,
        })
        .collect()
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
    let (header, table) = super::tests::parse_table(text)?;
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
