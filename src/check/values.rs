//! Values: units to SI, dimension and bound checks, references to parameters and
//! conditions.

use super::{Bounds, Checker, ParamUse, Refs};
use crate::check::spec::{round_expression, Expr, Val};
use crate::diagnostics::{did_you_mean, Code, Diagnostic};
use crate::syntax::ast::{self, BinOp, Value, ValueKind};
use crate::units::{parse_unit, Dim};

impl Checker<'_> {
    /// The SI factor and dimension of a number's unit (none: a pure number, factor 1); an
    /// unknown unit is reported.
    fn unit_factor(&mut self, unit: Option<&ast::Unit>) -> Option<(f64, Dim)> {
        let Some(u) = unit else {
            return Some((1.0, Dim::NONE));
        };
        let known = parse_unit(&u.text);
        if known.is_none() {
            self.err(
                Diagnostic::new(
                    Code::UnknownUnit,
                    u.span,
                    format!("unknown unit `{}`", u.text),
                )
                .label("not a unit calib knows")
                .help("see docs/language.md, section units"),
            );
        }
        known
    }

    /// A literal quantity in SI, checked against `dim`. `None` after reporting a problem.
    pub(crate) fn literal(&mut self, v: &Value, dim: Dim, what: &str) -> Option<f64> {
        if v.is_expression() {
            return match self.expr_val(v, dim, Bounds::ANY, what, Refs::None)? {
                Val::Fixed(x) => Some(x),
                _ => None,
            };
        }
        let ValueKind::Number { value, unit } = &v.kind else {
            let d = Diagnostic::new(
                Code::WrongValue,
                v.span,
                format!("{what} must be {}, found {}", dim.name(), v.describe()),
            )
            .label("expected a number here")
            .help(example(dim));
            self.err(d);
            return None;
        };
        let (factor, got) = self.unit_factor(unit.as_ref())?;
        if got != dim {
            let span = unit.as_ref().map_or(v.span, |u| u.span);
            let d = if unit.is_none() {
                Diagnostic::new(
                    Code::MissingUnit,
                    v.span,
                    format!("{what} needs a unit: it is {}", dim.name()),
                )
                .label("no unit")
                .help(example(dim))
            } else {
                Diagnostic::new(
                    Code::WrongDimension,
                    span,
                    format!(
                        "{what} must be {}, but `{}` is {}",
                        dim.name(),
                        unit.as_ref().map_or("", |u| u.text.as_str()),
                        got.name()
                    ),
                )
                .label(format!("{} here", got.name()))
                .help(example(dim))
            };
            self.err(d);
            return None;
        }
        // `144 mm` → 144 / 1000 (exactly 0.144), not 144 × 0.001 (0.14400000000000002).
        let inverse = (1.0 / factor).round();
        let si = if factor < 1.0 && (inverse * factor - 1.0).abs() < 1e-12 {
            value / inverse
        } else {
            value * factor
        };
        if !si.is_finite() {
            self.err(
                Diagnostic::new(
                    Code::OutOfBounds,
                    v.span,
                    format!("{what} is not a finite number"),
                )
                .label("too large"),
            );
            return None;
        }
        Some(si)
    }

    /// A literal checked against `bounds` too.
    pub(crate) fn bounded(
        &mut self,
        v: &Value,
        dim: Dim,
        bounds: Bounds,
        what: &str,
    ) -> Option<f64> {
        let x = self.literal(v, dim, what)?;
        self.check_bounds(x, v, dim, bounds, what).then_some(x)
    }

    fn check_bounds(&mut self, x: f64, v: &Value, dim: Dim, bounds: Bounds, what: &str) -> bool {
        if bounds.contains(x) {
            return true;
        }
        let (scale, unit) = display_unit(v, dim);
        let d = Diagnostic::new(
            Code::OutOfBounds,
            v.span,
            format!(
                "{what} must be {}{unit}, found {}{unit}",
                bounds.describe(scale),
                super::trim_number(x / scale)
            ),
        )
        .label("outside physical bounds")
        .help(bounds_hint(what));
        self.err(d);
        false
    }

    /// A whole number ≥ `min`.
    pub(crate) fn count(&mut self, v: &Value, min: u32, what: &str) -> Option<u32> {
        let x = self.literal(v, Dim::NONE, what)?;
        if x.fract() != 0.0 || x < f64::from(min) || x > f64::from(u32::MAX) {
            self.err(
                Diagnostic::new(
                    Code::OutOfBounds,
                    v.span,
                    format!("{what} must be a whole number ≥ {min}"),
                )
                .label("not allowed")
                .help(format!("write a whole number such as `{}`", min.max(1))),
            );
            return None;
        }
        Some(x as u32)
    }

    /// A value that may be a literal or, as `refs` allows, a parameter or condition.
    pub(crate) fn val(
        &mut self,
        v: &Value,
        dim: Dim,
        bounds: Bounds,
        what: &str,
        refs: Refs,
    ) -> Option<Val> {
        if v.is_expression() {
            return self.expr_val(v, dim, bounds, what, refs);
        }
        let Some(id) = v.as_ident() else {
            return self.bounded(v, dim, bounds, what).map(Val::Fixed);
        };
        let name = id.name.as_str();
        if refs == Refs::Conditions {
            if let Some(c) = self.conditions.get(name) {
                if c.dim != dim {
                    let d = Diagnostic::new(
                        Code::WrongDimension,
                        id.span,
                        format!(
                            "{what} must be {}, but condition `{name}` is {}",
                            dim.name(),
                            c.dim.name()
                        ),
                    )
                    .label("wrong dimension")
                    .also(self.condition_spans[name], "condition defined here");
                    self.err(d);
                    return None;
                }
                let bad = c.values.iter().copied().find(|x| !bounds.contains(*x));
                if let Some(x) = bad {
                    let d = Diagnostic::new(
                        Code::OutOfBounds,
                        self.condition_spans[name],
                        format!(
                            "condition `{name}` takes {} where {what} must be {}",
                            super::trim_number(x),
                            bounds.describe(1.0)
                        ),
                    )
                    .label("value out of bounds")
                    .also(id.span, "used here");
                    self.err(d);
                    return None;
                }
                return Some(Val::Condition(name.to_string()));
            }
        }
        if refs == Refs::Params && self.params.contains_key(name) {
            self.uses.push(ParamUse {
                param: name.to_string(),
                dim,
                bounds,
                what: what.to_string(),
                span: id.span,
            });
            return Some(Val::Param(name.to_string()));
        }
        self.unknown_ref(id, dim, what, refs);
        None
    }

    /// Report a name that is no parameter or condition that `refs` allows here.
    fn unknown_ref(&mut self, id: &crate::syntax::ast::Ident, dim: Dim, what: &str, refs: Refs) {
        let name = id.name.as_str();
        if self.is_broken("parameter", name) || self.is_broken("condition", name) {
            return;
        }
        let (code, kind, candidates): (Code, &str, Vec<String>) = match refs {
            Refs::Params => (
                Code::UndeclaredParameter,
                "parameter",
                self.params.keys().cloned().collect(),
            ),
            Refs::Conditions => (
                Code::UnknownName,
                "condition",
                self.conditions.keys().cloned().collect(),
            ),
            Refs::None => {
                let d = Diagnostic::new(
                    Code::ParameterNotAllowed,
                    id.span,
                    format!("{what} must be a literal, not a name"),
                )
                .label("a name is not allowed here")
                .help(format!(
                    "write a value such as {}",
                    example(dim).trim_start_matches("write it with a unit, e.g. ")
                ));
                self.err(d);
                return;
            }
        };
        if refs == Refs::Conditions && self.params.contains_key(name) {
            let d = Diagnostic::new(
                Code::ParameterNotAllowed,
                id.span,
                format!("parameter `{name}` cannot set {what}"),
            )
            .label("parameters are not allowed in tests")
            .help(
                "parameters calibrate materials and interactions; vary a test with a `condition`",
            );
            self.err(d);
            return;
        }
        let cands: Vec<&str> = candidates.iter().map(String::as_str).collect();
        let mut d = Diagnostic::new(code, id.span, format!("unknown {kind} `{name}`"))
            .label(format!("no {kind} of this name"));
        d = match did_you_mean(name, cands.iter().copied()) {
            Some(s) => d.help(format!("did you mean `{s}`?")),
            None if kind == "parameter" => d.help(format!(
                "declare it: `parameter {name} \"label\" in LOW .. HIGH`"
            )),
            None => d.help(format!(
                "declare it in the test: `condition {name} in [...]`"
            )),
        };
        self.err(d);
    }

    /// A vector `(x, y, z) unit` of `dim`; components may be conditions where allowed.
    pub(crate) fn vector(
        &mut self,
        v: &Value,
        dim: Dim,
        what: &str,
        refs: Refs,
    ) -> Option<[Val; 3]> {
        let ValueKind::Vector(comps, unit) = &v.kind else {
            let d = Diagnostic::new(
                Code::WrongValue,
                v.span,
                format!("{what} must be a vector, found {}", v.describe()),
            )
            .label("expected `(x, y, z) unit`")
            .help(format!("write e.g. `(0, 0, 10) {}`", dim.example_unit()));
            self.err(d);
            return None;
        };
        let mut out: Vec<Val> = Vec::with_capacity(3);
        for c in comps {
            let c2 = match (&c.kind, unit) {
                (ValueKind::Number { value, unit: None }, Some(u)) => Value {
                    kind: ValueKind::Number {
                        value: *value,
                        unit: Some(u.clone()),
                    },
                    span: c.span.join(u.span),
                },
                _ => c.clone(),
            };
            // A bare zero needs no unit.
            let zero = matches!(c2.kind, ValueKind::Number { value, unit: None } if value == 0.0);
            if zero {
                out.push(Val::Fixed(0.0));
                continue;
            }
            out.push(self.val(&c2, dim, Bounds::ANY, what, refs)?);
        }
        <[Val; 3]>::try_from(out).ok()
    }

    /// A vector of literals only.
    pub(crate) fn fixed_vector(&mut self, v: &Value, dim: Dim, what: &str) -> Option<[f64; 3]> {
        let vals = self.vector(v, dim, what, Refs::None)?;
        Some([vals[0].fixed()?, vals[1].fixed()?, vals[2].fixed()?])
    }

    /// After every parameter is lowered: check each use's dimension and bounds.
    pub(crate) fn check_param_uses(
        &mut self,
        params: &indexmap::IndexMap<String, crate::check::Parameter>,
    ) {
        let uses = std::mem::take(&mut self.uses);
        for u in &uses {
            let Some(p) = params.get(&u.param) else {
                continue;
            };
            if p.dim != u.dim {
                let d = Diagnostic::new(
                    Code::WrongDimension,
                    u.span,
                    format!(
                        "{} must be {}, but parameter `{}` is {}",
                        u.what,
                        u.dim.name(),
                        u.param,
                        p.dim.name()
                    ),
                )
                .label("wrong dimension")
                .also(p.span, "parameter declared here")
                .help(format!(
                    "give the parameter's range in {}",
                    if u.dim.example_unit().is_empty() {
                        "plain numbers"
                    } else {
                        u.dim.example_unit()
                    }
                ));
                self.err(d);
                continue;
            }
            for (x, end) in [(p.low, "low"), (p.high, "high")] {
                if !u.bounds.contains(x) {
                    let d = Diagnostic::new(
                        Code::OutOfBounds,
                        p.span,
                        format!(
                            "the {end} end of `{}` ({}) is outside the bounds of {} ({})",
                            u.param,
                            super::trim_number(x),
                            u.what,
                            u.bounds.describe(1.0)
                        ),
                    )
                    .label("range leaves physical bounds")
                    .also(u.span, format!("used as {} here", u.what))
                    .help(bounds_hint(&u.what));
                    self.err(d);
                    break;
                }
            }
        }
    }
}

/// The scale and unit text to show a bound in the user's own unit.
fn display_unit(v: &Value, dim: Dim) -> (f64, String) {
    if let ValueKind::Number { unit: Some(u), .. } = &v.kind {
        if let Some((f, d)) = parse_unit(&u.text) {
            if d == dim {
                return (f, format!(" {}", u.text));
            }
        }
    }
    (1.0, String::new())
}

/// ` m`, ` kg·m^-3`: the SI unit of a dimension after a number (empty when dimensionless).
fn si_unit(dim: Dim) -> String {
    if dim == Dim::NONE {
        String::new()
    } else {
        format!(" {dim}")
    }
}

fn example(dim: Dim) -> String {
    match dim.example_unit() {
        "" => "write a plain number, e.g. `0.5`".to_string(),
        u => format!("write it with a unit, e.g. `1 {u}`"),
    }
}

fn bounds_hint(what: &str) -> String {
    match what {
        w if w.starts_with("measured repose angle") => {
            "a repose angle lies between a flat layer (0 deg) and a vertical wall (90 deg): check the value and its unit".into()
        }
        w if w.starts_with("measured bulk density") => {
            "a bulk density is positive: check the value and its unit".into()
        }
        w if w.starts_with("measured ") => {
            "this measurement cannot be negative (0 is a real outcome: an empty container, a blocked outlet): check the value and its unit".into()
        }
        w if w.contains("restitution") => {
            "a coefficient of restitution lies in (0, 1]: 1 is perfectly elastic".into()
        }
        w if w.contains("poisson") => {
            "Poisson's ratio of a stable isotropic material lies in (-1, 0.5)".into()
        }
        w if w.contains("friction") => "friction coefficients cannot be negative".into(),
        w if w.contains("surface energy") => {
            "surface energy cannot be negative: 0 J/m2 means no cohesion".into()
        }
        _ => "check the value and its unit".into(),
    }
}

/// A value with parameters in its arithmetic, checked against its bounds once the
/// parameters' ranges are known.
pub(crate) struct ExprUse {
    pub expr: Expr,
    pub bounds: Bounds,
    pub what: String,
    pub span: crate::span::Span,
}

/// Condition values by name.
pub(crate) type Env = indexmap::IndexMap<String, f64>;

/// The most parameters whose range corners an expression is checked at (2^N corners).
const MAX_CORNER_PARAMS: usize = 10;

impl Checker<'_> {
    /// An arithmetic value: typed, dimension-checked, folded to a literal when it refers
    /// to no name, else kept as an expression whose bounds are checked at every
    /// combination of condition values (or at the corners of its parameters' ranges).
    pub(crate) fn expr_val(
        &mut self,
        v: &Value,
        dim: Dim,
        bounds: Bounds,
        what: &str,
        refs: Refs,
    ) -> Option<Val> {
        let (e, got) = self.typed_expr(v, refs, what)?;
        if got != dim {
            self.err(
                Diagnostic::new(
                    Code::WrongDimension,
                    v.span,
                    format!(
                        "{what} must be {}, but this expression is {}",
                        dim.name(),
                        got.name()
                    ),
                )
                .label(format!("{} here", got.name()))
                .help(example(dim)),
            );
            return None;
        }
        let mut names = Vec::new();
        e.names(&mut names);
        if names.is_empty() {
            let x = e.eval(&|_| None, &|_| None).map(round_expression)?;
            if !x.is_finite() {
                self.err(
                    Diagnostic::new(
                        Code::OutOfBounds,
                        v.span,
                        format!("{what} is not a finite number"),
                    )
                    .label("this expression has no finite value")
                    .help("check for a division by zero or the square root of a negative number"),
                );
                return None;
            }
            return self
                .check_bounds(x, v, dim, bounds, what)
                .then_some(Val::Fixed(x));
        }
        if names.iter().any(|(is_param, _)| *is_param) {
            self.expr_uses.push(ExprUse {
                expr: e.clone(),
                bounds,
                what: what.to_string(),
                span: v.span,
            });
            return Some(Val::Expr(Box::new(e)));
        }
        for env in self.condition_envs(64) {
            let x = e
                .eval(&|_| None, &|c| env.get(c).copied())
                .map(round_expression);
            let Some(x) = x else { continue };
            if !bounds.contains(x) {
                let at: Vec<String> = env
                    .iter()
                    .filter(|(n, _)| names.iter().any(|(_, m)| m == *n))
                    .map(|(n, x)| format!("{n} = {}", super::trim_number(*x)))
                    .collect();
                self.err(
                    Diagnostic::new(
                        Code::OutOfBounds,
                        v.span,
                        format!(
                            "{what} must be {}, but this expression is {}{} at {}",
                            bounds.describe(1.0),
                            super::trim_number(x),
                            si_unit(dim),
                            at.join(", ")
                        ),
                    )
                    .label("outside physical bounds (SI)")
                    .help(bounds_hint(what)),
                );
                return None;
            }
        }
        Some(Val::Expr(Box::new(e)))
    }

    /// The SI expression of an arithmetic value and its dimension.
    pub(crate) fn typed_expr(&mut self, v: &Value, refs: Refs, what: &str) -> Option<(Expr, Dim)> {
        match &v.kind {
            ValueKind::Number { value, unit } => {
                let (factor, dim) = self.unit_factor(unit.as_ref())?;
                let _ = (value, factor);
                Some((Expr::Num(self.literal(v, dim, what)?), dim))
            }
            ValueKind::Path(p) if p.len() == 1 => {
                let id = &p[0];
                let name = id.name.as_str();
                if refs == Refs::Conditions {
                    if let Some(c) = self.conditions.get(name) {
                        return Some((Expr::Condition(name.to_string()), c.dim));
                    }
                }
                if refs == Refs::Params && self.params.contains_key(name) {
                    let dim = self.param_dim(name);
                    self.uses.push(super::ParamUse {
                        param: name.to_string(),
                        dim,
                        bounds: Bounds::ANY,
                        what: what.to_string(),
                        span: id.span,
                    });
                    return Some((Expr::Param(name.to_string()), dim));
                }
                self.unknown_ref(id, Dim::NONE, what, refs);
                None
            }
            ValueKind::Paren(x) => self.typed_expr(x, refs, what),
            ValueKind::Neg(x) => {
                let (e, d) = self.typed_expr(x, refs, what)?;
                Some((Expr::Neg(Box::new(e)), d))
            }
            ValueKind::Binary {
                op,
                op_span,
                lhs,
                rhs,
            } => {
                let l = self.typed_expr(lhs, refs, what);
                let r = self.typed_expr(rhs, refs, what);
                let ((a, da), (b, db)) = (l?, r?);
                let (a, b) = (Box::new(a), Box::new(b));
                let dim = match op {
                    BinOp::Add | BinOp::Sub if da != db => {
                        self.err(
                            Diagnostic::new(
                                Code::WrongDimension,
                                *op_span,
                                format!(
                                    "`{}` needs two quantities of one dimension, but these are {} and {}",
                                    op.symbol(),
                                    da.name(),
                                    db.name()
                                ),
                            )
                            .label("different dimensions")
                            .also(lhs.span, da.name())
                            .also(rhs.span, db.name())
                            .help("only quantities of the same dimension can be added or subtracted: check the units"),
                        );
                        return None;
                    }
                    BinOp::Add | BinOp::Sub => Some(da),
                    BinOp::Mul => da.times(db),
                    BinOp::Div => da.over(db),
                };
                let Some(dim) = dim else {
                    self.err(
                        Diagnostic::new(
                            Code::WrongDimension,
                            *op_span,
                            "this expression's dimension has an exponent beyond ±100",
                        )
                        .label("dimension out of range")
                        .help("no physical quantity has such a dimension: check the expression"),
                    );
                    return None;
                };
                let e = match op {
                    BinOp::Add => Expr::Add(a, b),
                    BinOp::Sub => Expr::Sub(a, b),
                    BinOp::Mul => Expr::Mul(a, b),
                    BinOp::Div => Expr::Div(a, b),
                };
                Some((e, dim))
            }
            ValueKind::Func(name, args) => {
                let mut typed = Vec::new();
                for a in args {
                    typed.push(self.typed_expr(a, refs, what));
                }
                let typed: Option<Vec<(Expr, Dim)>> = typed.into_iter().collect();
                let typed = typed?;
                let fname = name.name.as_str();
                let arity_ok = match fname {
                    "sqrt" => typed.len() == 1,
                    _ => typed.len() >= 2,
                };
                if !arity_ok {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            v.span,
                            format!(
                                "`{fname}` takes {}, found {}",
                                if fname == "sqrt" {
                                    "one value"
                                } else {
                                    "two values or more"
                                },
                                typed.len()
                            ),
                        )
                        .label("wrong number of values")
                        .help(if fname == "sqrt" {
                            "write `sqrt(x)`"
                        } else {
                            "write e.g. `min(a, b)`"
                        }),
                    );
                    return None;
                }
                let d0 = typed[0].1;
                if fname == "sqrt" {
                    let Some(d) = d0.sqrt() else {
                        self.err(
                            Diagnostic::new(
                                Code::WrongDimension,
                                args[0].span,
                                format!("the square root of {} has no dimension calib knows", d0.name()),
                            )
                            .label(format!("{} ({d0})", d0.name()))
                            .help("a square root needs every exponent of its argument's dimension even, e.g. `sqrt(4 mm * 1 mm)`"),
                        );
                        return None;
                    };
                    let e = typed.into_iter().next().map(|(e, _)| e)?;
                    return Some((Expr::Sqrt(Box::new(e)), d));
                }
                if let Some(k) = typed.iter().position(|(_, d)| *d != d0) {
                    self.err(
                        Diagnostic::new(
                            Code::WrongDimension,
                            args[k].span,
                            format!(
                                "`{fname}` compares quantities of one dimension, but this is {} and the first is {}",
                                typed[k].1.name(),
                                d0.name()
                            ),
                        )
                        .label(typed[k].1.name())
                        .also(args[0].span, d0.name())
                        .help("give every value the same dimension"),
                    );
                    return None;
                }
                let es = typed.into_iter().map(|(e, _)| e).collect();
                Some((
                    if fname == "min" {
                        Expr::Min(es)
                    } else {
                        Expr::Max(es)
                    },
                    d0,
                ))
            }
            _ => {
                self.err(
                    Diagnostic::new(
                        Code::WrongValue,
                        v.span,
                        format!("{} cannot be part of an expression", v.describe()),
                    )
                    .label("not a number or a name")
                    .help("an expression combines numbers, quantities and names with + - * / and min, max, sqrt"),
                );
                None
            }
        }
    }

    /// The dimension of a declared parameter's range (as its units say).
    fn param_dim(&self, name: &str) -> Dim {
        let Some(p) = self.params.get(name) else {
            return Dim::NONE;
        };
        let ValueKind::Range(lo, hi) = &p.range.kind else {
            return Dim::NONE;
        };
        let unit = |v: &Value| match &v.kind {
            ValueKind::Number { unit: Some(u), .. } => parse_unit(&u.text).map(|(_, d)| d),
            _ => None,
        };
        unit(hi).or_else(|| unit(lo)).unwrap_or(Dim::NONE)
    }

    /// Every combination of the current test's condition values (at most `limit`): listed
    /// conditions crossed, zipped groups value by value, derived ones computed.
    pub(crate) fn condition_envs(&self, limit: usize) -> Vec<Env> {
        let mut out = vec![Env::new()];
        let mut done: Vec<&str> = Vec::new();
        for (name, c) in &self.conditions {
            if c.derived.is_some() || done.contains(&name.as_str()) {
                continue;
            }
            let group: Vec<&str> = self
                .zips
                .iter()
                .find(|g| g.iter().any(|n| n == name))
                .map(|g| g.iter().map(String::as_str).collect())
                .unwrap_or_else(|| vec![name.as_str()]);
            done.extend(&group);
            let mut next = Vec::new();
            'outer: for env in &out {
                for k in 0..c.values.len() {
                    if next.len() >= limit {
                        break 'outer;
                    }
                    let mut e = env.clone();
                    for n in &group {
                        if let Some(x) = self.conditions.get(*n).and_then(|c| c.values.get(k)) {
                            e.insert(n.to_string(), *x);
                        }
                    }
                    next.push(e);
                }
            }
            out = next;
        }
        for env in &mut out {
            for (name, c) in &self.conditions {
                if let Some(d) = &c.derived {
                    if let Some(x) = d.eval(&|_| None, &|n| env.get(n).copied()) {
                        env.insert(name.clone(), round_expression(x));
                    }
                }
            }
        }
        out
    }

    /// After every parameter is lowered: check each arithmetic value that refers to
    /// parameters at the corners of their ranges (and at their fixed values).
    pub(crate) fn check_expr_uses(
        &mut self,
        params: &indexmap::IndexMap<String, crate::check::Parameter>,
    ) {
        let uses = std::mem::take(&mut self.expr_uses);
        for u in &uses {
            let mut names = Vec::new();
            u.expr.names(&mut names);
            let mut ps: Vec<&str> = Vec::new();
            for (_, n) in &names {
                if !ps.contains(&n.as_str()) {
                    ps.push(n);
                }
            }
            if ps.len() > MAX_CORNER_PARAMS || ps.iter().any(|p| !params.contains_key(*p)) {
                continue;
            }
            for corner in 0..(1usize << ps.len()) {
                let at = |name: &str| {
                    let k = ps.iter().position(|p| *p == name)?;
                    let p = params.get(name)?;
                    Some(
                        p.fixed
                            .unwrap_or(if corner >> k & 1 == 1 { p.high } else { p.low }),
                    )
                };
                let Some(x) = u.expr.eval(&at, &|_| None).map(round_expression) else {
                    continue;
                };
                if !u.bounds.contains(x) {
                    let where_: Vec<String> = ps
                        .iter()
                        .filter_map(|p| Some(format!("{p} = {}", super::trim_number(at(p)?))))
                        .collect();
                    self.err(
                        Diagnostic::new(
                            Code::OutOfBounds,
                            u.span,
                            format!(
                                "{} must be {}, but this expression is {} at {}",
                                u.what,
                                u.bounds.describe(1.0),
                                super::trim_number(x),
                                where_.join(", ")
                            ),
                        )
                        .label("leaves physical bounds within the parameters' ranges")
                        .help(bounds_hint(&u.what)),
                    );
                    break;
                }
            }
        }
    }
}
