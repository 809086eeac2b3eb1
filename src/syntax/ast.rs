//! The syntax tree. Every node carries the [`Span`] of the text it came from.

use crate::span::Span;

#[derive(Clone, Debug, PartialEq)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

impl Ident {
    /// A name not yet read (a placeholder while lowering a node whose name may be missing).
    pub fn empty(span: Span) -> Ident {
        Ident {
            name: String::new(),
            span,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct File {
    pub items: Vec<Item>,
    /// `(keyword, name)` of items that failed to parse, so the checker does not report
    /// their names as unknown on top of the syntax error.
    pub broken: Vec<(String, String)>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    Study {
        name: Str,
        block: Block,
        span: Span,
    },
    Fidelity(NamedBlock),
    Material(NamedBlock),
    Particle(NamedBlock),
    Contact {
        effects: Vec<Call>,
        span: Span,
    },
    /// `pair` is `None` for `interaction default { ... }`.
    Interaction {
        pair: Option<(Ident, Ident)>,
        block: Block,
        span: Span,
    },
    Parameter(Parameter),
    Test(Test),
    Measure(Measure),
    Design {
        block: Block,
        span: Span,
    },
}

impl Item {
    pub fn span(&self) -> Span {
        match self {
            Item::Study { span, .. }
            | Item::Contact { span, .. }
            | Item::Interaction { span, .. }
            | Item::Design { span, .. } => *span,
            Item::Fidelity(n) | Item::Material(n) | Item::Particle(n) => n.span,
            Item::Parameter(p) => p.span,
            Item::Test(t) => t.span,
            Item::Measure(m) => m.span,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Str {
    pub value: String,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NamedBlock {
    pub name: Ident,
    pub block: Block,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct Block {
    pub props: Vec<Property>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Property {
    pub key: Ident,
    pub value: Value,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    pub name: Ident,
    pub label: Option<Str>,
    /// Always a [`ValueKind::Range`].
    pub range: Value,
    pub fixed: Option<Value>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Test {
    pub name: Ident,
    pub items: Vec<TestItem>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum TestItem {
    Body {
        name: Ident,
        shape: Call,
        block: Option<Block>,
        span: Span,
    },
    Factory(NamedBlock),
    Run {
        block: Block,
        span: Span,
    },
    Response {
        name: Ident,
        call: Call,
        span: Span,
    },
    /// `condition x in [...]` (`values`), or `condition y = EXPR` (`derived`, no values).
    Condition {
        name: Ident,
        values: Vec<Value>,
        derived: Option<Value>,
        span: Span,
    },
    Property(Property),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Measure {
    /// `test.response`
    pub target: Vec<Ident>,
    pub target_span: Span,
    /// `at (condition value, ...)`
    pub at: Vec<Arg>,
    pub source: MeasureSource,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum MeasureSource {
    Inline {
        value: Value,
        sd: Option<Value>,
        n: Option<(u64, Span)>,
    },
    File(Str),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Value {
    pub kind: ValueKind,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ValueKind {
    Number {
        value: f64,
        unit: Option<Unit>,
    },
    Range(Box<Value>, Box<Value>),
    Call(Call),
    /// Three components (numbers or references) and an optional unit for bare numbers.
    Vector(Vec<Value>, Option<Unit>),
    List(Vec<Value>),
    /// Named values: `(grain 2.5, stem 1.5)`.
    Record(Vec<Arg>),
    Str(String),
    Path(Vec<Ident>),
    /// `a + b`, `a - b`, `a * b`, `a / b`; `op` is where the operator is written.
    Binary {
        op: BinOp,
        op_span: Span,
        lhs: Box<Value>,
        rhs: Box<Value>,
    },
    /// `-x` (a minus before a digit is the number's own sign).
    Neg(Box<Value>),
    /// `min(a, b, ...)`, `max(a, b, ...)`, `sqrt(x)`.
    Func(Ident, Vec<Value>),
    /// `(x)`, kept so the text can be shown as written.
    Paren(Box<Value>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

impl BinOp {
    pub fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Unit {
    pub text: String,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Call {
    pub name: Ident,
    pub args: Vec<Arg>,
    pub span: Span,
}

impl Call {
    /// A call without arguments (`name` alone, or a placeholder while lowering).
    pub fn bare(name: Ident, span: Span) -> Call {
        Call {
            name,
            args: Vec::new(),
            span,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Arg {
    pub key: Option<Ident>,
    pub value: Value,
    pub span: Span,
}

impl Value {
    /// A short description for messages: "a number", "a name", ...
    pub fn describe(&self) -> &'static str {
        match &self.kind {
            ValueKind::Number { unit: None, .. } => "a number",
            ValueKind::Number { .. } => "a quantity",
            ValueKind::Range(..) => "a range",
            ValueKind::Call(_) => "a call",
            ValueKind::Vector(..) => "a vector",
            ValueKind::List(_) => "a list",
            ValueKind::Record(_) => "a record",
            ValueKind::Str(_) => "a string",
            ValueKind::Path(p) if p.len() == 1 => "a name",
            ValueKind::Path(_) => "a dotted name",
            ValueKind::Binary { .. }
            | ValueKind::Neg(_)
            | ValueKind::Func(..)
            | ValueKind::Paren(_) => "an expression",
        }
    }
    /// Whether this value is arithmetic (more than a lone number or name).
    pub fn is_expression(&self) -> bool {
        matches!(
            self.kind,
            ValueKind::Binary { .. }
                | ValueKind::Neg(_)
                | ValueKind::Func(..)
                | ValueKind::Paren(_)
        )
    }
    /// The single identifier this value is, if it is one.
    pub fn as_ident(&self) -> Option<&Ident> {
        match &self.kind {
            ValueKind::Path(p) if p.len() == 1 => p.first(),
            _ => None,
        }
    }
}

impl Call {
    /// The argument with this key.
    pub fn named(&self, key: &str) -> Option<&Arg> {
        self.args
            .iter()
            .find(|a| a.key.as_ref().is_some_and(|k| k.name == key))
    }
    /// The positional (unnamed) arguments.
    pub fn positional(&self) -> impl Iterator<Item = &Arg> {
        self.args.iter().filter(|a| a.key.is_none())
    }
}

impl Block {
    pub fn get(&self, key: &str) -> Option<&Property> {
        self.props.iter().find(|p| p.key.name == key)
    }
}
