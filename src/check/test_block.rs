//! `test` blocks: bodies, factories, run control, responses, conditions, and the geometric
//! checks a spec can fail before any simulation (factory outside every body, container not
//! below the outlet).

use super::spec::*;
use super::{Bounds, Checker, Refs};
use crate::diagnostics::{did_you_mean, Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, Item, TestItem, ValueKind};
use crate::syntax::vocabulary::{words, Place};
use crate::units::Dim;
use indexmap::IndexMap;

impl Checker<'_> {
    pub(super) fn tests(&mut self, file: &ast::File) -> IndexMap<String, Test> {
        let mut out = IndexMap::new();
        for item in &file.items {
            let Item::Test(t) = item else { continue };
            if out.contains_key(&t.name.name) {
                continue;
            }
            if let Some(test) = self.test(t) {
                out.insert(t.name.name.clone(), test);
            }
        }
        out
    }

    /// The value of `call`'s argument `key` (`what` names the call; `example` is written
    /// in the hint when it is missing): of dimension `dim` within `bounds`, a literal or a
    /// condition of the test; `name` says what it is in a diagnostic.
    fn required_arg(
        &mut self,
        call: &ast::Call,
        key: &str,
        what: &str,
        example: &str,
        (dim, bounds, name): (Dim, Bounds, &str),
    ) -> Option<Val> {
        let a = self.arg(call, key, what, example)?;
        self.val(&a.value, dim, bounds, name, Refs::Conditions)
    }

    /// A condition of the test, checked by `check` unless its name is taken already (then
    /// reported, with `help` saying what to do); one that fails its check is broken.
    fn declare_condition(
        &mut self,
        name: &ast::Ident,
        help: &str,
        check: impl FnOnce(&mut Self) -> Option<Condition>,
    ) {
        if let Some(first) = self.condition_spans.get(&name.name) {
            self.err(
                Diagnostic::new_defined_twice(
                    &format!("condition `{}`", name.name),
                    name.span,
                    *first,
                )
                .help(help),
            );
            return;
        }
        match check(self) {
            Some(c) => {
                self.conditions.insert(name.name.clone(), c);
                self.condition_spans.insert(name.name.clone(), name.span);
            }
            None => self.broken.push(("condition".into(), name.name.clone())),
        }
    }

    fn test(&mut self, t: &ast::Test) -> Option<Test> {
        let errors_before = self.diags.error_count();
        let tname = &t.name.name;
        // Conditions first: every other value of the test may refer to them.
        self.conditions.clear();
        self.condition_spans.clear();
        self.zips.clear();
        for it in &t.items {
            let TestItem::Condition {
                name,
                values,
                derived: None,
                span,
            } = it
            else {
                continue;
            };
            self.declare_condition(name, "merge the value lists", |c| {
                c.condition(name, values, *span)
            });
        }
        for it in &t.items {
            if let TestItem::Property(p) = it {
                if p.key.name == "conditions" {
                    self.condition_zip(&p.value);
                }
            }
        }
        for it in &t.items {
            let TestItem::Condition {
                name,
                derived: Some(e),
                ..
            } = it
            else {
                continue;
            };
            self.declare_condition(name, "keep one definition", |c| {
                c.derived_condition(name, e)
            });
        }
        let mut bodies: IndexMap<String, Body> = IndexMap::new();
        let mut body_spans: IndexMap<String, Span> = IndexMap::new();
        for it in &t.items {
            let TestItem::Body {
                name, shape, block, ..
            } = it
            else {
                continue;
            };
            if let Some(first) = body_spans.get(&name.name) {
                self.err(
                    Diagnostic::new_given_twice(
                        format!("body `{}` is defined twice in test `{tname}`", name.name),
                        name.span,
                        "second definition",
                        *first,
                    )
                    .help("rename one of them"),
                );
                continue;
            }
            body_spans.insert(name.name.clone(), name.span);
            if let Some(b) = self.body(name, shape, block.as_ref()) {
                bodies.insert(name.name.clone(), b);
            }
        }
        let mut factories = IndexMap::new();
        let mut factory_spans: IndexMap<String, Span> = IndexMap::new();
        let mut run = None;
        let mut run_span: Option<Span> = None;
        let mut run_block: Option<&ast::Block> = None;
        let mut responses = IndexMap::new();
        let mut backend = Some(Backend::Builtin);
        let mut backend_span: Option<Span> = None;
        let mut response_spans: IndexMap<String, Span> = IndexMap::new();
        for it in &t.items {
            match it {
                TestItem::Factory(n) => {
                    if let Some(first) = factory_spans.get(&n.name.name) {
                        self.err(
                            Diagnostic::new_defined_twice(
                                &format!("factory `{}`", n.name.name),
                                n.name.span,
                                *first,
                            )
                            .help("rename one of them"),
                        );
                        continue;
                    }
                    factory_spans.insert(n.name.name.clone(), n.name.span);
                    if let Some(f) = self.factory(n, &bodies, &body_spans) {
                        factories.insert(n.name.name.clone(), f);
                    }
                }
                TestItem::Run { block, span } => {
                    if let Some(first) = run_span {
                        self.err(
                            Diagnostic::new_given_twice(
                                format!("test `{tname}` has two `run` blocks"),
                                *span,
                                "second run block",
                                first,
                            )
                            .help("merge them"),
                        );
                        continue;
                    }
                    run_span = Some(*span);
                    run = self.run_control(block, &bodies, &body_spans);
                    run_block = Some(block);
                }
                TestItem::Response { name, call, .. } => {
                    if let Some(first) = response_spans.get(&name.name) {
                        self.err(
                            Diagnostic::new_defined_twice(
                                &format!("response `{}`", name.name),
                                name.span,
                                *first,
                            )
                            .help("rename one of them"),
                        );
                        continue;
                    }
                    response_spans.insert(name.name.clone(), name.span);
                    if let Some(r) = self.response(call, &bodies, &body_spans) {
                        responses.insert(name.name.clone(), r);
                    }
                }
                TestItem::Property(p) if p.key.name == "conditions" => {}
                TestItem::Property(p) if p.key.name == "backend" => {
                    if let Some(first) = backend_span {
                        self.err(
                            Diagnostic::new_given_twice(
                                format!("test `{tname}` has two backends"),
                                p.key.span,
                                "second backend",
                                first,
                            )
                            .help("keep one"),
                        );
                        continue;
                    }
                    backend_span = Some(p.key.span);
                    backend = self.backend(&p.value);
                }
                TestItem::Property(p) => {
                    self.err(
                        Diagnostic::new(
                            Code::UnknownProperty,
                            p.key.span,
                            format!("unknown item `{}` in test `{tname}`", p.key.name),
                        )
                        .label("not a test item")
                        .help(
                            match did_you_mean(
                                &p.key.name,
                                [
                                    "body",
                                    "factory",
                                    "run",
                                    "response",
                                    "condition",
                                    "conditions",
                                    "backend",
                                ],
                            ) {
                                Some(s) => format!("did you mean `{s}`?"),
                                None => {
                                    "a test holds body, factory, run, response, condition and backend items"
                                        .to_string()
                                }
                            },
                        ),
                    );
                }
                TestItem::Body { .. } | TestItem::Condition { .. } => {}
            }
        }
        let mut bad_end = false;
        if let (Some(run), Some(block)) = (run.as_mut(), run_block) {
            if let Some(p) = block.get("end") {
                if let ValueKind::Call(c) = &p.value.kind {
                    if c.name.name == "converged" {
                        run.converge = self.converge(c, &responses, &response_spans);
                        bad_end = run.converge.is_none();
                    }
                }
            }
        }
        if let (Some(o), Some(Backend::Builtin)) = (&self.backend_override, &backend) {
            backend = Some(o.clone());
        }
        let head = Span::new(t.name.span.start, t.name.span.end);
        if factory_spans.is_empty() {
            self.err(
                Diagnostic::new(
                    Code::MissingItem,
                    head,
                    format!("test `{tname}` has no factory"),
                )
                .label("no particles are ever inserted")
                .help("add `factory feed { region ...  feed PARTICLE(mass 10 g, rate 10 g/s) }`"),
            );
        }
        if run_span.is_none() {
            self.err(
                Diagnostic::new(
                    Code::MissingItem,
                    head,
                    format!("test `{tname}` has no `run` block"),
                )
                .label("no run control")
                .help("add `run { timestep 20 %  end settled(max 4 s) }`"),
            );
        }
        if response_spans.is_empty() {
            self.err(
                Diagnostic::new(
                    Code::MissingItem,
                    head,
                    format!("test `{tname}` has no response"),
                )
                .label("nothing is measured")
                .help("add `response angle = repose_angle(on BODY)`"),
            );
        }
        // A body that failed (its own error, or a material lost to a syntax error) is
        // missing here: a region or container check against the rest would be an echo.
        if bodies.len() == body_spans.len() {
            self.geometry_checks(
                tname,
                &bodies,
                &body_spans,
                &factories,
                &factory_spans,
                &responses,
                &response_spans,
            );
        }
        let conditions = std::mem::take(&mut self.conditions);
        let zip = std::mem::take(&mut self.zips);
        self.condition_spans.clear();
        // A body missing without an error of its own lost its material to a syntax error:
        // the test is incomplete, and what refers to it would only echo that.
        let incomplete = bodies.len() < body_spans.len();
        if self.diags.error_count() > errors_before || bad_end || incomplete {
            return None;
        }
        Some(Test {
            bodies,
            factories,
            run: run?,
            responses,
            conditions,
            backend: backend?,
            zip,
            span: t.span,
        })
    }

    /// `backend builtin`, `backend recorded(screen "a.csv", ..., column "y")` or
    /// `backend external(command "...")`.
    fn backend(&mut self, v: &ast::Value) -> Option<Backend> {
        if v.as_ident().is_some_and(|i| i.name == "builtin") {
            return Some(Backend::Builtin);
        }
        if v.as_ident().is_some_and(|i| i.name == "liggghts") {
            return Some(Backend::Liggghts(Liggghts {
                processes: 1,
                executable: None,
                cohesion: None,
            }));
        }
        let ValueKind::Call(c) = &v.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    "a backend is `builtin`, `liggghts`, `recorded(...)` or `external(...)`",
                )
                .label("not a backend")
                .help("write `backend recorded(screen \"screen.csv\", surface \"surface.csv\")`"),
            );
            return None;
        };
        let string_arg = |c2: &mut Self, a: &ast::Arg, what: &str| match &a.value.kind {
            ValueKind::Str(s) => Some((s.clone(), a.value.span)),
            _ => {
                c2.err(
                    Diagnostic::new(
                        Code::WrongValue,
                        a.value.span,
                        format!("{what} is a string"),
                    )
                    .label("not a string")
                    .help("write it in double quotes"),
                );
                None
            }
        };
        match c.name.name.as_str() {
            "recorded" => {
                self.args_only(
                    c,
                    &["screen", "climb", "surface", "verify", "column"],
                    "recorded",
                );
                let mut tables = IndexMap::new();
                let mut column = None;
                for a in &c.args {
                    let Some(k) = &a.key else { continue };
                    let (text, span) = string_arg(self, a, &k.name)?;
                    if k.name == "column" {
                        column = Some(text);
                        continue;
                    }
                    let Some(content) = self.files.read(&text) else {
                        self.err(
                            Diagnostic::new(
                                Code::FileNotFound,
                                span,
                                format!("recorded table `{text}` does not exist"),
                            )
                            .label("no such file")
                            .help("paths are relative to the folder of the spec"),
                        );
                        return None;
                    };
                    match crate::csv::numeric(&content) {
                        Ok((columns, rows)) => {
                            let rows = rows.into_iter().map(|(_, r)| r).collect();
                            tables.insert(
                                k.name.clone(),
                                RecordedTable {
                                    path: text,
                                    columns,
                                    rows,
                                },
                            );
                        }
                        Err(e) => {
                            self.err(Diagnostic::new(Code::MeasureFile, span, format!("`{text}`: {e}")).label("malformed table").help("a header line of column names, then one row of numbers per run"));
                            return None;
                        }
                    }
                }
                if tables.is_empty() {
                    self.err(
                        Diagnostic::new(
                            Code::MissingProperty,
                            c.span,
                            "a recorded backend names its tables",
                        )
                        .label("no tables")
                        .help("write `recorded(screen \"screen.csv\", ...)`"),
                    );
                    return None;
                }
                Some(Backend::Recorded { tables, column })
            }
            "liggghts" => self.liggghts(c).map(Backend::Liggghts),
            "external" => {
                self.args_only(c, &["command"], "external");
                let a = self.arg(c, "command", "external", "\"my_dem --mu {mu}\"")?;
                let (command, _) = string_arg(self, a, "command")?;
                Some(Backend::External { command })
            }
            other => {
                self.err(
                    Diagnostic::new(
                        Code::UnknownName,
                        c.name.span,
                        format!("unknown backend `{other}`"),
                    )
                    .label("not a backend")
                    .help("backends: builtin, liggghts, recorded(...), external(...)"),
                );
                None
            }
        }
    }

    /// `liggghts(processes 2, executable "/opt/liggghts/lmp", cohesion sjkr(energy_density
    /// 1e5 J/m3))`, every argument optional.
    fn liggghts(&mut self, c: &ast::Call) -> Option<Liggghts> {
        self.args_only(c, &["processes", "executable", "cohesion"], "liggghts");
        let mut out = Liggghts {
            processes: 1,
            executable: None,
            cohesion: None,
        };
        let mut ok = true;
        if let Some(a) = c.named("processes") {
            match self.count(&a.value, 1, "processes") {
                Some(n) => out.processes = n,
                None => ok = false,
            }
        }
        if let Some(a) = c.named("executable") {
            match &a.value.kind {
                ValueKind::Str(s) if !s.trim().is_empty() => out.executable = Some(s.clone()),
                _ => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            a.value.span,
                            "the LIGGGHTS executable is a non-empty string",
                        )
                        .label("not a path")
                        .help("write `executable \"/usr/bin/liggghts\"`"),
                    );
                    ok = false;
                }
            }
        }
        if let Some(a) = c.named("cohesion") {
            let model = match &a.value.kind {
                ValueKind::Call(m) if m.name.name == "sjkr" => Some((SjkrModel::Sjkr, m)),
                ValueKind::Call(m) if m.name.name == "sjkr2" => Some((SjkrModel::Sjkr2, m)),
                _ => None,
            };
            match model {
                None => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            a.value.span,
                            "LIGGGHTS cohesion is `sjkr(energy_density ...)` or `sjkr2(energy_density ...)`",
                        )
                        .label("not a LIGGGHTS cohesion model")
                        .help("write `cohesion sjkr(energy_density 1e5 J/m3)`"),
                    );
                    ok = false;
                }
                Some((model, m)) => {
                    self.args_only(m, &["energy_density"], m.name.name.as_str());
                    let e = self
                        .arg(m, "energy_density", m.name.name.as_str(), "1e5 J/m3")
                        .and_then(|e| {
                            self.val(
                                &e.value,
                                Dim::PRESSURE,
                                Bounds::NON_NEGATIVE,
                                "cohesion energy density",
                                Refs::Params,
                            )
                        });
                    match e {
                        Some(energy_density) => {
                            out.cohesion = Some(Sjkr {
                                model,
                                energy_density,
                            })
                        }
                        None => ok = false,
                    }
                }
            }
        }
        ok.then_some(out)
    }

    fn condition(
        &mut self,
        name: &ast::Ident,
        values: &[ast::Value],
        span: Span,
    ) -> Option<Condition> {
        if values.is_empty() {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    span,
                    format!("condition `{}` has no values", name.name),
                )
                .label("empty list")
                .help("list the values: `condition drop_height in [100 mm, 150 mm]`"),
            );
            return None;
        }
        let (dim, unit) = match &values[0].kind {
            ValueKind::Number { unit: Some(u), .. } => (
                crate::units::parse_unit(&u.text).map_or(Dim::NONE, |(_, d)| d),
                u.text.clone(),
            ),
            _ => (Dim::NONE, String::new()),
        };
        let mut out = Vec::new();
        // The values so far by their total order: a value within the tolerance of some
        // earlier one is within it of its nearest neighbour below or above (O(n log n):
        // a list of 340 000 values checks in well under a second).
        let mut sorted: std::collections::BTreeMap<i64, f64> = std::collections::BTreeMap::new();
        let key = |x: f64| {
            let b = x.to_bits() as i64;
            b ^ ((((b >> 63) as u64) >> 1) as i64)
        };
        for v in values {
            let x = self.literal(v, dim, &format!("condition `{}`", name.name))?;
            let k = key(x);
            let near = |y: &f64| (y - x).abs() <= 1e-12 * x.abs().max(1e-300);
            if sorted.range(..k).next_back().is_some_and(|(_, y)| near(y))
                || sorted.range(k..).next().is_some_and(|(_, y)| near(y))
            {
                self.err(
                    Diagnostic::new(
                        Code::Duplicate,
                        v.span,
                        format!("condition `{}` lists a value twice", name.name),
                    )
                    .label("repeated value")
                    .help("list each value once"),
                );
                return None;
            }
            sorted.insert(k, x);
            out.push(x);
        }
        Some(Condition {
            dim,
            values: out,
            derived: None,
            unit,
        })
    }

    /// `condition y = EXPR`: typed against the conditions before it; its values are those
    /// it takes at every combination of theirs.
    fn derived_condition(&mut self, name: &ast::Ident, e: &ast::Value) -> Option<Condition> {
        let what = format!("condition `{}`", name.name);
        let (expr, dim) = self.typed_expr(e, Refs::Conditions, &what)?;
        let mut values: Vec<f64> = Vec::new();
        for env in self.condition_envs(4096) {
            let Some(x) = expr.eval(&|_| None, &|c| env.get(c).copied()) else {
                continue;
            };
            let x = crate::check::round_expression(x);
            if !x.is_finite() {
                let at: Vec<String> = env
                    .iter()
                    .map(|(n, x)| format!("{n} = {}", super::trim_number(*x)))
                    .collect();
                self.err(
                    Diagnostic::new(
                        Code::OutOfBounds,
                        e.span,
                        format!("{what} has no finite value at {}", at.join(", ")),
                    )
                    .label("not finite")
                    .help("check for a division by zero or the square root of a negative number"),
                );
                return None;
            }
            if !values.contains(&x) {
                values.push(x);
            }
        }
        Some(Condition {
            dim,
            values,
            derived: Some(expr),
            unit: String::new(),
        })
    }

    /// `conditions zip(a, b, ...)`: the listed conditions vary together, value by value
    /// (lists of one length); `conditions cross` (the default) says that all are crossed.
    fn condition_zip(&mut self, v: &ast::Value) {
        if v.as_ident().is_some_and(|i| i.name == "cross") {
            return;
        }
        let ValueKind::Call(c) = &v.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!(
                        "`conditions` takes `zip(a, b, ...)` or `cross`, found {}",
                        v.describe()
                    ),
                )
                .label("not a combination rule")
                .help(
                    "write `conditions zip(size, fill)` for lists that go together value by value",
                ),
            );
            return;
        };
        if c.name.name != "zip" {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    c.name.span,
                    format!("unknown combination `{}`", c.name.name),
                )
                .label("not `zip`")
                .help("write `conditions zip(size, fill)`; conditions not zipped are crossed"),
            );
            return;
        }
        let mut group: Vec<String> = Vec::new();
        let mut first: Option<(String, usize, Span)> = None;
        for a in &c.args {
            let Some(id) = a.value.as_ident().filter(|_| a.key.is_none()) else {
                self.err(
                    Diagnostic::new(Code::WrongValue, a.span, "`zip` lists condition names")
                        .label("not a condition name")
                        .help("write `conditions zip(size, fill)`"),
                );
                return;
            };
            let Some(cond) = self.conditions.get(&id.name) else {
                let names: Vec<String> = self.conditions.keys().cloned().collect();
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                self.unknown(
                    Code::UnknownName,
                    "condition",
                    id,
                    &names,
                    "declare it in the test: `condition NAME in [...]`",
                );
                return;
            };
            let n = cond.values.len();
            if self
                .zips
                .iter()
                .flatten()
                .chain(&group)
                .any(|g| *g == id.name)
            {
                self.err(
                    Diagnostic::new(
                        Code::Duplicate,
                        id.span,
                        format!("condition `{}` is zipped twice", id.name),
                    )
                    .label("already zipped")
                    .help("name each condition in one `zip` only"),
                );
                return;
            }
            match &first {
                Some((fname, m, fspan)) if *m != n => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            id.span,
                            format!(
                                "zipped conditions need lists of one length: `{}` has {n} values, `{fname}` {m}",
                                id.name
                            ),
                        )
                        .label(format!("{n} values"))
                        .also(*fspan, format!("{m} values"))
                        .help("give every zipped condition as many values, in matching order"),
                    );
                    return;
                }
                Some(_) => {}
                None => first = Some((id.name.clone(), n, id.span)),
            }
            group.push(id.name.clone());
        }
        if group.len() < 2 {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    "`zip` needs two conditions or more",
                )
                .label("nothing to zip")
                .help("write `conditions zip(size, fill)`"),
            );
            return;
        }
        self.zips.push(group);
    }

    fn factory(
        &mut self,
        n: &ast::NamedBlock,
        bodies: &IndexMap<String, Body>,
        spans: &IndexMap<String, Span>,
    ) -> Option<Factory> {
        let what = format!("factory `{}`", n.name.name);
        let props = self.props(&n.block, &["region", "feed*", "velocity"], &what);
        let region = self
            .required(&props, "region", &what, "funnel.top")
            .and_then(|p| self.region(&p.value, bodies, spans));
        let mut feeds = Vec::new();
        for p in props.all("feed") {
            let ValueKind::Call(call) = &p.value.kind else {
                self.err(
                    Diagnostic::new(
                        Code::WrongValue,
                        p.value.span,
                        "a feed is `PARTICLE(mass M, rate R)`",
                    )
                    .label("not a feed")
                    .help("write `feed grain(mass 4.15 g, rate 36.5 g/s)`"),
                );
                continue;
            };
            let pname = &call.name;
            if !self.particles.contains_key(&pname.name) {
                let names: Vec<String> = self.particles.keys().cloned().collect();
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                self.unknown(
                    Code::UnknownName,
                    "particle",
                    pname,
                    &names,
                    "define it with `particle NAME { material M  shape sphere(diameter 1 mm) }`",
                );
                continue;
            }
            self.args_only(call, &["mass", "rate", "scale"], "feed");
            let mass = self.required_arg(
                call,
                "mass",
                "feed",
                "10 g",
                (Dim::MASS, Bounds::POSITIVE, "feed mass"),
            );
            let rate = self.required_arg(
                call,
                "rate",
                "feed",
                "10 g/s",
                (Dim::MASS_RATE, Bounds::POSITIVE, "feed rate"),
            );
            let scale = match call.named("scale") {
                Some(a) => self.val(
                    &a.value,
                    Dim::NONE,
                    Bounds::POSITIVE,
                    "size scale",
                    Refs::Conditions,
                ),
                None => Some(Val::Fixed(1.0)),
            };
            if let (Some(mass), Some(rate), Some(scale)) = (mass, rate, scale) {
                feeds.push(Feed {
                    particle: pname.name.clone(),
                    mass,
                    rate,
                    scale,
                });
            }
        }
        if props.all("feed").is_empty() {
            self.err(
                Diagnostic::new(
                    Code::MissingProperty,
                    props.span(),
                    format!("{what} feeds no particles"),
                )
                .label("no `feed`")
                .help("add `feed PARTICLE(mass 10 g, rate 10 g/s)`"),
            );
        }
        let velocity = match props.get("velocity") {
            // A scalar is the vertical component: `velocity -1 m/s`.
            Some(p) if matches!(p.value.kind, ValueKind::Number { .. }) => self
                .literal(&p.value, Dim::VELOCITY, "factory velocity")
                .map(|vz| [0.0, 0.0, vz]),
            Some(p) => self.fixed_vector(&p.value, Dim::VELOCITY, "factory velocity"),
            None => Some([0.0; 3]),
        };
        Some(Factory {
            region: region?,
            feeds,
            velocity: velocity?,
        })
    }

    fn region(
        &mut self,
        v: &ast::Value,
        bodies: &IndexMap<String, Body>,
        spans: &IndexMap<String, Span>,
    ) -> Option<Region> {
        match &v.kind {
            ValueKind::Path(p) if p.len() == 2 && p[1].name == "top" => {
                let b = self.body_ref(
                    &ast::Value {
                        kind: ValueKind::Path(vec![p[0].clone()]),
                        span: p[0].span,
                    },
                    bodies,
                    spans,
                )?;
                match bodies[&b].shape {
                    BodyShape::Cone { .. } | BodyShape::Cylinder { .. } | BodyShape::Box { .. } => {
                        Some(Region::TopOf { body: b })
                    }
                    _ => {
                        self.err(
                            Diagnostic::new(
                                Code::WrongValue,
                                v.span,
                                format!("body `{b}` has no top opening"),
                            )
                            .label("not a cone, cylinder or box")
                            .help("use an explicit region: `box(min (...) mm, max (...) mm)`"),
                        );
                        None
                    }
                }
            }
            ValueKind::Call(c) if c.name.name == "box" => {
                self.args_only(c, &["min", "max"], "box region");
                let min = self
                    .arg(c, "min", "box region", "(-10, -10, 100) mm")
                    .and_then(|a| {
                        self.vector(&a.value, Dim::LENGTH, "region corner", Refs::Conditions)
                    });
                let max = self
                    .arg(c, "max", "box region", "(10, 10, 120) mm")
                    .and_then(|a| {
                        self.vector(&a.value, Dim::LENGTH, "region corner", Refs::Conditions)
                    });
                let (min, max) = (min?, max?);
                if let (Some(a), Some(b)) = (fixed3(&min), fixed3(&max)) {
                    if (0..3).any(|i| a[i] >= b[i]) {
                        self.err(
                            Diagnostic::new(
                                Code::EmptyRange,
                                c.span,
                                "the region's min corner is not below its max corner",
                            )
                            .label("empty region")
                            .help("every coordinate of `min` must be smaller than that of `max`"),
                        );
                        return None;
                    }
                }
                Some(Region::Box { min, max })
            }
            ValueKind::Call(c) if c.name.name == "cylinder" => {
                self.args_only(c, &["at", "diameter", "height"], "cylinder region");
                let at = self
                    .arg(c, "at", "cylinder region", "(0, 0, 200) mm")
                    .and_then(|a| {
                        self.vector(&a.value, Dim::LENGTH, "region position", Refs::Conditions)
                    });
                let d = self
                    .arg(c, "diameter", "cylinder region", "100 mm")
                    .and_then(|a| {
                        self.val(
                            &a.value,
                            Dim::LENGTH,
                            Bounds::POSITIVE,
                            "region diameter",
                            Refs::Conditions,
                        )
                    });
                let h = self
                    .arg(c, "height", "cylinder region", "20 mm")
                    .and_then(|a| {
                        self.val(
                            &a.value,
                            Dim::LENGTH,
                            Bounds::POSITIVE,
                            "region height",
                            Refs::Conditions,
                        )
                    });
                Some(Region::Cylinder {
                    at: at?,
                    diameter: d?,
                    height: h?,
                })
            }
            _ => {
                self.err(Diagnostic::new(Code::WrongValue, v.span, "a region is `BODY.top`, `box(min ..., max ...)` or `cylinder(at ..., diameter ..., height ...)`").label("not a region").help("write e.g. `region funnel.top`"));
                None
            }
        }
    }

    fn run_control(
        &mut self,
        block: &ast::Block,
        bodies: &IndexMap<String, Body>,
        body_spans: &IndexMap<String, Span>,
    ) -> Option<RunControl> {
        let props = self.props(
            block,
            &["timestep", "end", "grid", "gravity", "sink"],
            "run",
        );
        let timestep = match props.get("timestep") {
            None => Some(Timestep::Rayleigh(0.2)),
            Some(p) => match &p.value.kind {
                ValueKind::Number { unit: Some(u), .. } if u.text == "%" => self
                    .bounded(&p.value, Dim::NONE, Bounds::FRACTION, "time step")
                    .map(Timestep::Rayleigh),
                ValueKind::Call(c) if c.name.name == "stable" => {
                    self.args_only(c, &["max"], "stable");
                    match self.arg(c, "max", "stable", "20 %") {
                        Some(max) => self
                            .bounded(&max.value, Dim::NONE, Bounds::FRACTION, "time step")
                            .map(Timestep::Stable),
                        None => None,
                    }
                }
                _ => self
                    .bounded(&p.value, Dim::TIME, Bounds::POSITIVE, "time step")
                    .map(Timestep::Absolute),
            },
        };
        let (max_time, settle) = match self.required(&props, "end", "run", "settled(max 4 s)") {
            None => (None, None),
            Some(p) => match &p.value.kind {
                ValueKind::Call(c) if c.name.name == "converged" => {
                    // The response and its tolerance are checked with the responses.
                    let max = self.required_arg(
                        c,
                        "max",
                        "converged",
                        "10 s",
                        (Dim::TIME, Bounds::POSITIVE, "end time"),
                    );
                    (max, None)
                }
                ValueKind::Call(c) if c.name.name == "settled" => {
                    self.args_only(c, &["max", "speed", "window", "on"], "settled");
                    let on = match c.named("on") {
                        None => Some(None),
                        Some(a)
                            if a.value.as_ident().is_some_and(|i| {
                                i.name == "all" && !body_spans.contains_key("all")
                            }) =>
                        {
                            Some(Some(SettleOn::All))
                        }
                        Some(a) => self
                            .body_ref(&a.value, bodies, body_spans)
                            .map(|b| Some(SettleOn::Body(b))),
                    };
                    let max = self.required_arg(
                        c,
                        "max",
                        "settled",
                        "4 s",
                        (Dim::TIME, Bounds::POSITIVE, "end time"),
                    );
                    let speed = match c.named("speed") {
                        Some(a) => self.bounded(
                            &a.value,
                            Dim::VELOCITY,
                            Bounds::POSITIVE,
                            "settling speed",
                        ),
                        None => Some(0.005),
                    };
                    let window = match c.named("window") {
                        Some(a) => {
                            self.bounded(&a.value, Dim::TIME, Bounds::POSITIVE, "settling window")
                        }
                        None => Some(0.1),
                    };
                    (
                        max,
                        speed
                            .zip(window)
                            .zip(on)
                            .map(|((speed, window), on)| Settle { speed, window, on }),
                    )
                }
                _ => (
                    self.val(
                        &p.value,
                        Dim::TIME,
                        Bounds::POSITIVE,
                        "end time",
                        Refs::Conditions,
                    ),
                    None,
                ),
            },
        };
        let grid = match props.get("grid") {
            Some(p) => self.bounded(
                &p.value,
                Dim::NONE,
                Bounds::AT_LEAST_ONE,
                "grid cell size (in radii)",
            ),
            None => Some(2.5),
        };
        let gravity = match props.get("gravity") {
            Some(p) => self.fixed_vector(&p.value, Dim::ACCELERATION, "gravity"),
            None => Some([0.0, 0.0, -9.81]),
        };
        let ended_by_settling = props.get("end").is_some_and(
            |p| matches!(&p.value.kind, ValueKind::Call(c) if c.name.name == "settled"),
        );
        if ended_by_settling && settle.is_none() {
            return None;
        }
        let sink = match props.get("sink") {
            None => None,
            Some(p) => Some(match &p.value.kind {
                ValueKind::Call(_) | ValueKind::Path(_) => Sink::Region {
                    region: self.sink_region(&p.value, bodies, body_spans)?,
                },
                _ => Sink::Below {
                    z: self.val(
                        &p.value,
                        Dim::LENGTH,
                        Bounds::ANY,
                        "sink height",
                        Refs::Conditions,
                    )?,
                },
            }),
        };
        Some(RunControl {
            timestep: timestep?,
            max_time: max_time?,
            settle,
            converge: None,
            sink,
            grid: grid?,
            gravity: gravity?,
        })
    }

    /// `sink box(...)` or `sink cylinder(...)`: a region bodies are removed in.
    fn sink_region(
        &mut self,
        v: &ast::Value,
        bodies: &IndexMap<String, Body>,
        spans: &IndexMap<String, Span>,
    ) -> Option<Region> {
        match self.region(v, bodies, spans)? {
            Region::TopOf { .. } => {
                self.err(
                    Diagnostic::new(Code::WrongValue, v.span, "a sink is a height or a region")
                        .label("the top of a body is where particles come in")
                        .help(
                            "write `sink -10 mm` (below a height) or `sink box(min ..., max ...)`",
                        ),
                );
                None
            }
            r => Some(r),
        }
    }

    /// `end converged(RESPONSE, within TOL, over T, max T)`, its response among the
    /// test's.
    fn converge(
        &mut self,
        c: &ast::Call,
        responses: &IndexMap<String, Response>,
        spans: &IndexMap<String, Span>,
    ) -> Option<Converge> {
        self.args_allowed(c, &["within", "over", "max"], "converged", 1);
        let Some(first) = c.positional().next() else {
            self.err(
                Diagnostic::new(Code::MissingProperty, c.span, "converged names no response")
                    .label("which response?")
                    .help("write `converged(angle, within 0.2 deg, over 0.5 s, max 10 s)`"),
            );
            return None;
        };
        let Some(id) = first.value.as_ident() else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    first.value.span,
                    format!("expected a response name, found {}", first.value.describe()),
                )
                .label("not a name")
                .help("name a response of this test"),
            );
            return None;
        };
        if !spans.contains_key(&id.name) {
            let names: Vec<&str> = spans.keys().map(String::as_str).collect();
            self.unknown(
                Code::UnknownName,
                "response",
                id,
                &names,
                "define it in the test: `response angle = repose_angle(on plate)`",
            );
            return None;
        }
        let resp = responses.get(&id.name)?;
        if matches!(resp, Response::DischargeRate { .. }) {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    id.span,
                    format!("`{}` is a discharge rate, measured over a window", id.name),
                )
                .label("not a measure of one instant")
                .help("converge on a response of the state: a repose angle, a pile height, a mass"),
            );
            return None;
        }
        let within = self.arg(c, "within", "converged", "0.2 deg").and_then(|a| {
            self.bounded(
                &a.value,
                resp.dim(),
                Bounds::POSITIVE,
                "convergence tolerance",
            )
        });
        let over = self.arg(c, "over", "converged", "0.5 s").and_then(|a| {
            self.bounded(&a.value, Dim::TIME, Bounds::POSITIVE, "convergence window")
        });
        Some(Converge {
            response: id.name.clone(),
            within: within?,
            over: over?,
        })
    }

    fn response(
        &mut self,
        call: &ast::Call,
        bodies: &IndexMap<String, Body>,
        spans: &IndexMap<String, Span>,
    ) -> Option<Response> {
        let body_arg = |c: &mut Self, key: &str| {
            c.arg(call, key, &call.name.name, "container")
                .and_then(|a| c.body_ref(&a.value, bodies, spans))
        };
        match call.name.name.as_str() {
            "repose_angle" => {
                self.args_only(call, &["on"], "repose_angle");
                body_arg(self, "on").map(|on| Response::ReposeAngle { on })
            }
            "pile_height" => {
                self.args_only(call, &["on"], "pile_height");
                body_arg(self, "on").map(|on| Response::PileHeight { on })
            }
            "mass_in" => {
                self.args_only(call, &["body"], "mass_in");
                body_arg(self, "body").map(|body| Response::MassIn { body })
            }
            "bulk_density" => {
                self.args_only(call, &["body"], "bulk_density");
                body_arg(self, "body").map(|body| Response::BulkDensity { body })
            }
            "discharge_rate" => {
                self.args_only(call, &["from", "window"], "discharge_rate");
                let body = body_arg(self, "from");
                let window = self
                    .arg(call, "window", "discharge_rate", "1 s .. 2 s")
                    .and_then(|a| match &a.value.kind {
                        ValueKind::Range(lo, hi) => {
                            let (lo, hi) = (
                                self.bounded(lo, Dim::TIME, Bounds::NON_NEGATIVE, "window start")?,
                                self.bounded(hi, Dim::TIME, Bounds::POSITIVE, "window end")?,
                            );
                            if lo >= hi {
                                self.err(
                                    Diagnostic::new(
                                        Code::EmptyRange,
                                        a.value.span,
                                        "the discharge window is empty",
                                    )
                                    .label("start ≥ end")
                                    .help("write `window 1 s .. 2 s`"),
                                );
                                return None;
                            }
                            Some((lo, hi))
                        }
                        _ => {
                            self.err(
                                Diagnostic::new(
                                    Code::WrongValue,
                                    a.value.span,
                                    "the window is a time range",
                                )
                                .label("not a range")
                                .help("write `window 1 s .. 2 s`"),
                            );
                            None
                        }
                    });
                let (start, end) = window?;
                Some(Response::DischargeRate {
                    body: body?,
                    start,
                    end,
                })
            }
            "kinetic_energy" => {
                self.args_only(call, &[], "kinetic_energy");
                Some(Response::KineticEnergy)
            }
            other => {
                let names: Vec<&str> = words(Place::Response).collect();
                let mut d = Diagnostic::new(
                    Code::UnknownName,
                    call.name.span,
                    format!("unknown response function `{other}`"),
                )
                .label("not a response");
                d = d.did_you_mean(
                    other,
                    names.iter().copied(),
                    format!("responses: {}", names.join(", ")),
                );
                self.err(d);
                None
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn geometry_checks(
        &mut self,
        tname: &str,
        bodies: &IndexMap<String, Body>,
        body_spans: &IndexMap<String, Span>,
        factories: &IndexMap<String, Factory>,
        factory_spans: &IndexMap<String, Span>,
        responses: &IndexMap<String, Response>,
        response_spans: &IndexMap<String, Span>,
    ) {
        // Evaluate at every combination of condition values (bounded).
        let combos = self.condition_envs(64);
        for env in &combos {
            let at = |v: &Val| eval(v, env);
            for (fname, f) in factories {
                let Some(centre) = region_centre(&f.region, bodies, &at) else {
                    continue;
                };
                let inside = bodies.values().any(|b| body_contains(b, centre, &at));
                if !inside {
                    self.err(
                        Diagnostic::new(Code::FactoryOutside, factory_spans[fname], format!("the region of factory `{fname}` lies outside every body of test `{tname}`"))
                            .label(format!("region centred at ({:.1}, {:.1}, {:.1}) mm", centre[0] * 1e3, centre[1] * 1e3, centre[2] * 1e3))
                            .help("move the region inside a funnel, cylinder or box (or use `region BODY.top`)"),
                    );
                    return;
                }
            }
            // A repose or pile response on a container below a funnel: the container's top
            // must be below the funnel's outlet.
            for (rname, r) in responses {
                let (Response::ReposeAngle { on } | Response::PileHeight { on }) = r else {
                    continue;
                };
                let Some(container) = bodies.get(on) else {
                    continue;
                };
                let Some(top) = body_top(container, &at) else {
                    continue;
                };
                for (fname, funnel) in bodies {
                    let BodyShape::Cone { .. } = funnel.shape else {
                        continue;
                    };
                    let Some(outlet) = at(&funnel.position[2]) else {
                        continue;
                    };
                    if top >= outlet {
                        self.err(
                            Diagnostic::new(Code::ContainerNotBelow, body_spans[on], format!("container `{on}` is not below the outlet of `{fname}`"))
                                .label(format!("top at {:.1} mm", top * 1e3))
                                .also(body_spans[fname], format!("outlet at {:.1} mm", outlet * 1e3))
                                .also(response_spans[rname], "the pile is measured here")
                                .help("place the funnel above the container: its `at` z must exceed the container's z plus height"),
                        );
                        return;
                    }
                }
            }
        }
    }
}

use super::values::Env;

fn eval(v: &Val, env: &Env) -> Option<f64> {
    v.eval(&|_| None, &|c| env.get(c).copied())
}

fn fixed3(v: &[Val; 3]) -> Option<[f64; 3]> {
    Some([v[0].fixed()?, v[1].fixed()?, v[2].fixed()?])
}

fn eval3(v: &[Val; 3], at: &dyn Fn(&Val) -> Option<f64>) -> Option<[f64; 3]> {
    Some([at(&v[0])?, at(&v[1])?, at(&v[2])?])
}

fn region_centre(
    r: &Region,
    bodies: &IndexMap<String, Body>,
    at: &dyn Fn(&Val) -> Option<f64>,
) -> Option<[f64; 3]> {
    match r {
        Region::TopOf { body } => {
            let b = bodies.get(body)?;
            let p = eval3(&b.position, at)?;
            // Just below the top opening.
            Some([p[0], p[1], body_top(b, at)? - 1e-6])
        }
        Region::Box { min, max } => {
            let (a, b) = (eval3(min, at)?, eval3(max, at)?);
            Some([
                (a[0] + b[0]) / 2.0,
                (a[1] + b[1]) / 2.0,
                (a[2] + b[2]) / 2.0,
            ])
        }
        Region::Cylinder { at: p, height, .. } => {
            let p = eval3(p, at)?;
            Some([p[0], p[1], p[2] + at(height)? / 2.0])
        }
    }
}

fn body_top(b: &Body, at: &dyn Fn(&Val) -> Option<f64>) -> Option<f64> {
    let z = at(&b.position[2])?;
    match &b.shape {
        BodyShape::Cylinder { height, .. } | BodyShape::Cone { height, .. } => {
            Some(z + at(height)?)
        }
        BodyShape::Box { size, .. } => Some(z + at(&size[2])?),
        BodyShape::Plane | BodyShape::Mesh { .. } => None,
    }
}

/// Whether a point lies inside the volume a body encloses (or, for planes and meshes,
/// could: meshes are not loaded by the checker, so they contain everything).
fn body_contains(b: &Body, p: [f64; 3], at: &dyn Fn(&Val) -> Option<f64>) -> bool {
    let Some(o) = eval3(&b.position, at) else {
        return true;
    };
    let (dx, dy, dz) = (p[0] - o[0], p[1] - o[1], p[2] - o[2]);
    let r = (dx * dx + dy * dy).sqrt();
    match &b.shape {
        BodyShape::Plane => dz >= 0.0,
        BodyShape::Mesh { .. } => true,
        BodyShape::Box { size, .. } => match eval3(size, at) {
            Some(s) => {
                dx.abs() <= s[0] / 2.0 && dy.abs() <= s[1] / 2.0 && (0.0..=s[2]).contains(&dz)
            }
            None => true,
        },
        BodyShape::Cylinder {
            diameter, height, ..
        } => match (at(diameter), at(height)) {
            (Some(d), Some(h)) => r <= d / 2.0 && (0.0..=h).contains(&dz),
            _ => true,
        },
        BodyShape::Cone {
            top,
            bottom,
            height,
        } => match (at(top), at(bottom), at(height)) {
            (Some(t), Some(bt), Some(h)) if (0.0..=h).contains(&dz) => {
                r <= (bt + (t - bt) * dz / h) / 2.0
            }
            (Some(_), Some(_), Some(_)) => false,
            _ => true,
        },
    }
}
