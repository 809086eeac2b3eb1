//! What the server knows about one document, from its syntax tree: the names it defines,
//! every place a name is used, and the words under the cursor. Pure: text in, answers out
//! (byte offsets; the server converts them to LSP positions).

use crate::span::Span;
use crate::syntax::ast::{self, Arg, Item, TestItem, Value, ValueKind};
use crate::units;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DefKind {
    Fidelity,
    Material,
    Particle,
    Parameter,
    Test,
    Body,
    Factory,
    Response,
    Condition,
}

impl DefKind {
    pub fn keyword(self) -> &'static str {
        match self {
            DefKind::Fidelity => "fidelity",
            DefKind::Material => "material",
            DefKind::Particle => "particle",
            DefKind::Parameter => "parameter",
            DefKind::Test => "test",
            DefKind::Body => "body",
            DefKind::Factory => "factory",
            DefKind::Response => "response",
            DefKind::Condition => "condition",
        }
    }
}

/// A defined name.
#[derive(Clone, Debug)]
pub struct Def {
    pub name: String,
    pub kind: DefKind,
    /// The name itself.
    pub name_span: Span,
    /// The whole item.
    pub span: Span,
    /// The enclosing test (index into `defs`), for bodies, factories, responses, conditions.
    pub test: Option<usize>,
}

/// A use of a defined name.
#[derive(Clone, Debug)]
pub struct Ref {
    pub def: usize,
    pub span: Span,
    /// The property, argument or item the use sits in (`static_friction`, `region`, ...).
    pub context: String,
}

#[derive(Clone, Debug, Default)]
pub struct Index {
    pub defs: Vec<Def>,
    pub refs: Vec<Ref>,
    /// Quantities with their units: (span, value, unit text).
    pub quantities: Vec<(Span, f64, String)>,
}

impl Index {
    pub fn new(file: &ast::File) -> Index {
        let mut ix = Index::default();
        // Definitions first, so that uses anywhere (before their definition too) resolve.
        for item in &file.items {
            let span = item.span();
            match item {
                Item::Fidelity(n) => ix.def(&n.name, DefKind::Fidelity, span, None),
                Item::Material(n) => ix.def(&n.name, DefKind::Material, span, None),
                Item::Particle(n) => ix.def(&n.name, DefKind::Particle, span, None),
                Item::Parameter(p) => ix.def(&p.name, DefKind::Parameter, span, None),
                Item::Test(t) => {
                    let test = ix.defs.len();
                    ix.def(&t.name, DefKind::Test, span, None);
                    for ti in &t.items {
                        match ti {
                            TestItem::Body { name, span, .. } => {
                                ix.def(name, DefKind::Body, *span, Some(test))
                            }
                            TestItem::Factory(n) => {
                                ix.def(&n.name, DefKind::Factory, n.span, Some(test))
                            }
                            TestItem::Response { name, span, .. } => {
                                ix.def(name, DefKind::Response, *span, Some(test))
                            }
                            TestItem::Condition { name, span, .. } => {
                                ix.def(name, DefKind::Condition, *span, Some(test))
                            }
                            _ => {}
                        }
                    }
                }
                _ => {}
            }
        }
        for item in &file.items {
            ix.item(item);
        }
        ix
    }

    fn def(&mut self, name: &ast::Ident, kind: DefKind, span: Span, test: Option<usize>) {
        if !name.name.is_empty() {
            self.defs.push(Def {
                name: name.name.clone(),
                kind,
                name_span: name.span,
                span,
                test,
            });
        }
    }

    /// The definition a name refers to from inside `test`: the test's own names first.
    fn resolve(&self, name: &str, test: Option<usize>) -> Option<usize> {
        let scoped = test.and_then(|t| {
            self.defs
                .iter()
                .position(|d| d.test == Some(t) && d.name == name)
        });
        scoped.or_else(|| {
            self.defs
                .iter()
                .position(|d| d.test.is_none() && d.name == name)
        })
    }

    fn use_name(&mut self, id: &ast::Ident, test: Option<usize>, context: &str) -> Option<usize> {
        let def = self.resolve(&id.name, test)?;
        self.refs.push(Ref {
            def,
            span: id.span,
            context: context.to_string(),
        });
        Some(def)
    }

    /// `a.b`: `a` a name in scope; `b` a name of the test `a` (a response or condition).
    fn use_path(&mut self, path: &[ast::Ident], test: Option<usize>, context: &str) {
        let Some(first) = path.first() else { return };
        let Some(def) = self.use_name(first, test, context) else {
            return;
        };
        if let (DefKind::Test, Some(second)) = (self.defs[def].kind, path.get(1)) {
            self.use_name(second, Some(def), context);
        }
    }

    fn item(&mut self, item: &Item) {
        match item {
            Item::Study { block, .. } | Item::Design { block, .. } => self.block(block, None),
            Item::Fidelity(n) | Item::Material(n) | Item::Particle(n) => self.block(&n.block, None),
            Item::Contact { effects, .. } => {
                for c in effects {
                    self.args(&c.args, None, &c.name.name);
                }
            }
            Item::Interaction { pair, block, .. } => {
                if let Some((a, b)) = pair {
                    self.use_name(a, None, "interaction");
                    self.use_name(b, None, "interaction");
                }
                self.block(block, None);
            }
            Item::Parameter(p) => {
                self.value(&p.range, None, &p.name.name);
                if let Some(f) = &p.fixed {
                    self.value(f, None, "fixed");
                }
            }
            Item::Test(t) => {
                let test = self.resolve(&t.name.name, None);
                for ti in &t.items {
                    match ti {
                        TestItem::Body { shape, block, .. } => {
                            self.call(shape, test, "body");
                            if let Some(b) = block {
                                self.block(b, test);
                            }
                        }
                        TestItem::Factory(n) => self.block(&n.block, test),
                        TestItem::Run { block, .. } => self.block(block, test),
                        TestItem::Response { call, .. } => self.call(call, test, "response"),
                        TestItem::Condition {
                            name,
                            values,
                            derived,
                            ..
                        } => {
                            for v in values.iter().chain(derived) {
                                self.value(v, test, &name.name);
                            }
                        }
                        TestItem::Property(p) => self.value(&p.value, test, &p.key.name),
                    }
                }
            }
            Item::Measure(m) => {
                self.use_path(&m.target, None, "measure");
                let test = m
                    .target
                    .first()
                    .and_then(|t| self.resolve(&t.name, None))
                    .filter(|&d| self.defs[d].kind == DefKind::Test);
                self.args(&m.at, test, "at");
                if let ast::MeasureSource::Inline { value, sd, .. } = &m.source {
                    self.value(value, None, "measure");
                    if let Some(sd) = sd {
                        self.value(sd, None, "measure");
                    }
                }
            }
        }
    }

    fn block(&mut self, block: &ast::Block, test: Option<usize>) {
        for p in &block.props {
            self.value(&p.value, test, &p.key.name);
        }
    }

    fn args(&mut self, args: &[Arg], test: Option<usize>, context: &str) {
        for a in args {
            match &a.key {
                Some(k) => {
                    // `at (condition value)` names a condition of the test.
                    if context == "at" {
                        self.use_name(k, test, "at");
                    }
                    self.value(&a.value, test, &k.name);
                }
                None => self.value(&a.value, test, context),
            }
        }
    }

    fn call(&mut self, c: &ast::Call, test: Option<usize>, context: &str) {
        // `feed stem(mass 1 g)`: a call may be named after a particle.
        self.use_name(&c.name, test, context);
        self.args(&c.args, test, &c.name.name);
    }

    fn value(&mut self, v: &Value, test: Option<usize>, context: &str) {
        match &v.kind {
            ValueKind::Number { value, unit } => {
                if let Some(u) = unit {
                    self.quantities.push((v.span, *value, u.text.clone()));
                }
            }
            ValueKind::Range(a, b) => {
                self.value(a, test, context);
                self.value(b, test, context);
            }
            ValueKind::Call(c) => self.call(c, test, context),
            ValueKind::Vector(vs, _) | ValueKind::List(vs) => {
                for x in vs {
                    self.value(x, test, context);
                }
            }
            ValueKind::Record(args) => self.args(args, test, context),
            ValueKind::Str(_) => {}
            ValueKind::Path(p) => self.use_path(p, test, context),
            ValueKind::Binary { lhs, rhs, .. } => {
                self.value(lhs, test, context);
                self.value(rhs, test, context);
            }
            ValueKind::Neg(x) | ValueKind::Paren(x) => self.value(x, test, context),
            ValueKind::Func(_, xs) => {
                for x in xs {
                    self.value(x, test, context);
                }
            }
        }
    }

    /// The definition whose name, or a use of it, covers `offset`.
    pub fn def_at(&self, offset: usize) -> Option<usize> {
        let covers = |s: Span| s.start <= offset && offset <= s.end;
        self.defs
            .iter()
            .position(|d| covers(d.name_span))
            .or_else(|| self.refs.iter().find(|r| covers(r.span)).map(|r| r.def))
    }

    /// The uses of a definition.
    pub fn uses(&self, def: usize) -> impl Iterator<Item = &Ref> {
        self.refs.iter().filter(move |r| r.def == def)
    }

    /// The quantity covering `offset`: its span, and a description with its SI value.
    pub fn quantity_at(&self, offset: usize) -> Option<(Span, String)> {
        let (span, value, unit) = self
            .quantities
            .iter()
            .find(|(s, ..)| s.start <= offset && offset <= s.end)?;
        let (factor, dim) = units::parse_unit(unit)?;
        Some((
            *span,
            format!(
                "{} {unit} = {} {dim} (SI): {}",
                value,
                si(value * factor),
                dim.name()
            ),
        ))
    }
}

/// A number in SI for people: plain when moderate, scientific otherwise.
pub fn si(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
        format!("{x:e}")
    } else {
        let s = format!("{x:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// What a keyword means, for hover.
pub fn keyword_doc(word: &str) -> Option<&'static str> {
    crate::syntax::vocabulary::doc(word)
}

/// The word (name characters) around `offset`, and its span.
pub fn word_at(text: &str, offset: usize) -> Option<(Span, &str)> {
    let is_word = |c: char| c.is_ascii_alphanumeric() || c == '_';
    let offset = offset.min(text.len());
    if !text.is_char_boundary(offset) {
        return None;
    }
    let start = text[..offset]
        .char_indices()
        .rev()
        .take_while(|(_, c)| is_word(*c))
        .last()
        .map_or(offset, |(i, _)| i);
    let end = offset
        + text[offset..]
            .char_indices()
            .take_while(|(_, c)| is_word(*c))
            .last()
            .map_or(0, |(i, c)| i + c.len_utf8());
    (end > start).then(|| (Span::new(start, end), &text[start..end]))
}

/// What may be completed at `offset`, judged from the text before it.
#[derive(Debug, PartialEq, Eq)]
pub enum Context {
    /// A new top-level item.
    Item,
    /// A new item of a test (`body`, `factory`, ...).
    TestItem,
    /// A property in a body's block (`material`, `rough`, ...).
    BodyProperty,
    /// A unit after a number.
    Unit,
    /// A name of something defined.
    Name,
}

pub fn completion_context(text: &str, offset: usize) -> Context {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or("");
    let word_start =
        before.trim_end_matches(|c: char| c.is_ascii_alphanumeric() || c == '_' || c == '/');
    // A unit follows a number, with or without a space (`2 mm`, `2mm`).
    let prev = word_start.trim_end_matches([' ', '\t']);
    let number = &prev[prev
        .trim_end_matches(|c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '+' | '_'))
        .len()..];
    let glued = before[word_start.len()..].starts_with(|c: char| c.is_ascii_digit());
    if glued
        || number.starts_with(|c: char| c.is_ascii_digit() || c == '-')
            && number.parse::<f64>().is_ok()
    {
        return Context::Unit;
    }
    let line_start = word_start.rfind('\n').map_or(0, |i| i + 1);
    let first_on_line = word_start[line_start..].trim().is_empty();
    if !first_on_line {
        return Context::Name;
    }
    // The enclosing blocks: `{` not closed before the cursor, outside comments and strings.
    let mut stack: Vec<String> = Vec::new();
    for line in before.split_inclusive('\n') {
        let mut in_str = false;
        for c in line.chars() {
            match c {
                '"' => in_str = !in_str,
                '#' if !in_str => break,
                '{' if !in_str => stack.push(first_word(line)),
                '}' if !in_str => {
                    stack.pop();
                }
                _ => {}
            }
        }
    }
    match stack.as_slice() {
        [] => Context::Item,
        [only] if only == "test" => Context::TestItem,
        [test, body] if test == "test" && body == "body" => Context::BodyProperty,
        _ => Context::Name,
    }
}

fn first_word(line: &str) -> String {
    line.trim_start()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect()
}

/// Units to offer after a number: the atoms and the compound units the language uses.
pub fn unit_completions() -> Vec<&'static str> {
    let mut u: Vec<&str> = crate::syntax::UNIT_ATOMS.to_vec();
    u.extend(["kg/m3", "J/m2", "g/s", "kg/s", "m/s", "mm/s", "m/s2"]);
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = "material steel { density 7850 kg/m3  poisson 0.3  shear_modulus 79 GPa }\n\
parameter mu \"friction\" in 0.2 .. 0.8\n\
interaction steel ~ steel { restitution 0.5  static_friction mu  rolling_friction 0.1 }\n\
test funnel {\n  body funnel plane() { material steel }\n  response angle = repose_angle(on funnel)\n}\n\
measure funnel.angle = 30 deg\n";

    fn index() -> Index {
        Index::new(&crate::syntax::parse(SPEC).0)
    }

    #[test]
    fn names_resolve_to_their_definitions_with_test_scopes() {
        let ix = index();
        let at = |needle: &str, nth: usize| {
            SPEC.match_indices(needle)
                .nth(nth)
                .map(|(i, _)| i + 1)
                .expect("in the spec")
        };
        let mu = ix.def_at(at("mu", 0)).expect("mu");
        assert_eq!(ix.defs[mu].kind, DefKind::Parameter);
        assert_eq!(ix.uses(mu).count(), 1);
        assert_eq!(
            ix.uses(mu).next().map(|r| r.context.as_str()),
            Some("static_friction")
        );
        // `on funnel` inside the test is the body; `measure funnel.angle` is the test.
        let body = ix.def_at(at("funnel", 2)).expect("the body's use");
        assert_eq!(ix.defs[body].kind, DefKind::Body);
        let test = ix.def_at(at("funnel", 3)).expect("the measure's test");
        assert_eq!(ix.defs[test].kind, DefKind::Test);
        let measured = SPEC.find("funnel.angle").expect("the measure") + "funnel.".len();
        let resp = ix.def_at(measured).expect("the measured response");
        assert_eq!(ix.defs[resp].kind, DefKind::Response);
        let steel = ix.def_at(at("steel", 0)).expect("steel");
        assert_eq!(ix.uses(steel).count(), 3);
    }

    #[test]
    fn quantities_hover_in_si() {
        let ix = index();
        let (_, text) = ix
            .quantity_at(SPEC.find("79").expect("79"))
            .expect("a quantity");
        assert_eq!(
            text,
            "79 GPa = 7.9e10 kg·m^-1·s^-2 (SI): a pressure or modulus"
        );
        assert_eq!(si(79e9), "7.9e10");
        assert_eq!(si(0.25), "0.25");
        assert_eq!(si(2.5e-4), "2.5e-4");
    }

    #[test]
    fn completion_contexts() {
        assert_eq!(completion_context("mat", 3), Context::Item);
        assert_eq!(completion_context("test t {\n  bo", 14), Context::TestItem);
        assert_eq!(
            completion_context("material m { density 2 k", 24),
            Context::Unit
        );
        assert_eq!(
            completion_context(
                "material m { density 2 kg  poisson 0.3 }\nparticle p { material ",
                62
            ),
            Context::Name
        );
        assert_eq!(completion_context("# {\nma", 6), Context::Item);
    }
}
