//! The design sequence: screen, climb, surface, optimise, calibrate and verify stages.

use super::spec::*;
use super::{Bounds, Checker};
use crate::diagnostics::{Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, Item, ValueKind};
use crate::units::Dim;
use indexmap::IndexMap;

impl Checker<'_> {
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
                d = d.did_you_mean(
                    key,
                    ORDER,
                    "stages, in order: screen, climb, surface, optimise, calibrate, verify",
                );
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
                d = d.did_you_mean(
                    &c.name.name,
                    names.iter().copied(),
                    format!("{stage} methods: {}", names.join(", ")),
                );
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

/// The names of the tests the file defines (with or without errors).
pub(super) fn declared_tests(file: &ast::File) -> Vec<String> {
    file.items
        .iter()
        .filter_map(|i| match i {
            Item::Test(t) => Some(t.name.name.clone()),
            _ => None,
        })
        .collect()
}
