//! Text → syntax tree. Never panics: a syntax error becomes a diagnostic, and parsing
//! resumes at the next item that starts a line, so one typo does not hide the rest.

pub mod ast;
pub mod format;
pub mod vocabulary;

use crate::diagnostics::{did_you_mean, Code, Diagnostic, Diagnostics};
use crate::span::Span;
use ast::*;
use pest::iterators::Pair;
use pest::Parser;

#[derive(pest_derive::Parser)]
#[grammar = "grammar/calib.pest"]
struct CalibParser;

/// Keywords that start a top-level item.
pub const ITEM_KEYWORDS: &[&str] = &[
    "study",
    "fidelity",
    "material",
    "particle",
    "contact",
    "interaction",
    "parameter",
    "test",
    "measure",
    "design",
];

/// Every unit the grammar accepts as an atom (see `unit_atom` in the grammar).
pub const UNIT_ATOMS: &[&str] = &[
    "kg", "kPa", "mg", "mm", "ms", "min", "mN", "mJ", "m", "GPa", "MPa", "Pa", "N", "J", "cm",
    "um", "us", "s", "g", "deg", "rad", "rpm", "%",
];

/// Parse a whole file. The tree holds every item that parsed; the diagnostics every syntax
/// error.
pub fn parse(source: &str) -> (File, Diagnostics) {
    let mut file = File::default();
    let mut diags = Diagnostics::new();
    // A byte-order mark is no content: editors on some systems write one.
    let mut pos = skip_trivia(
        source,
        if source.starts_with(BOM) {
            BOM.len()
        } else {
            0
        },
    );
    // The parser recurses once per bracket: a file nested deeper than any spec needs is
    // cut where it goes too deep, before the parser can run out of stack.
    let deep = nesting_cut(source, 0, false).is_some();
    while pos < source.len() {
        let cut = if deep {
            nesting_cut(source, pos, true)
        } else {
            None
        };
        let text = &source[pos..cut.unwrap_or(source.len())];
        match CalibParser::parse(Rule::top, text) {
            Ok(mut pairs) => {
                let Some(top) = pairs.next() else { break };
                let end = pos + top.as_span().end();
                if let Some(item) = top.into_inner().next() {
                    file.items.push(lower_item(item, pos));
                }
                pos = skip_trivia(source, end);
            }
            Err(e) => {
                let at_cut = match e.location {
                    pest::error::InputLocation::Pos(p) => p,
                    pest::error::InputLocation::Span((p, _)) => p,
                } >= text.len();
                match cut {
                    Some(q) if at_cut => {
                        diags.push(too_deep(q));
                        pos = q;
                    }
                    _ => diags.push(syntax_error(source, pos, &e)),
                }
                if let Some(b) = broken_item(&source[pos..]) {
                    file.broken.push(b);
                }
                pos = resync(source, pos);
            }
        }
    }
    (file, diags)
}

/// The UTF-8 byte-order mark.
pub const BOM: &str = "\u{feff}";

/// The deepest nesting of brackets (`(`, `[`, `{` together) a file may have. Specs need
/// about 5; the parser's stack holds some thousands.
pub const MAX_NESTING: usize = 256;

/// The offset of the first bracket after `from` that opens level [`MAX_NESTING`] + 1,
/// counting from zero at `from` (strings and comments skipped, a stray closer ignored).
/// With `one_item`, the scan stops when a `}` closes back to level 0: an item ends there.
fn nesting_cut(s: &str, from: usize, one_item: bool) -> Option<usize> {
    let b = s.as_bytes();
    let (mut depth, mut i) = (0usize, from);
    while i < b.len() {
        match b[i] {
            b'"' => {
                i += 1;
                while i < b.len() && !matches!(b[i], b'"' | b'\n') {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
            }
            b'#' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                if depth > MAX_NESTING {
                    return Some(i);
                }
            }
            c @ (b')' | b']' | b'}') => {
                depth = depth.saturating_sub(1);
                if one_item && depth == 0 && c == b'}' {
                    return None;
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

fn too_deep(at: usize) -> Diagnostic {
    Diagnostic::new(
        Code::TooDeep,
        Span::new(at, at + 1),
        format!("brackets nested more than {MAX_NESTING} deep"),
    )
    .label("one level too deep")
    .help("a spec needs a few levels of `(`, `[` and `{`: is a closing bracket missing, or was the file generated wrongly?")
}

/// Skip whitespace and `#` comments.
fn skip_trivia(s: &str, mut pos: usize) -> usize {
    let b = s.as_bytes();
    while pos < b.len() {
        match b[pos] {
            b' ' | b'\t' | b'\r' | b'\n' => pos += 1,
            b'#' => {
                while pos < b.len() && b[pos] != b'\n' {
                    pos += 1;
                }
            }
            _ => break,
        }
    }
    pos
}

/// The start of the next line after `pos` that begins (at column 0) with an item keyword.
fn resync(s: &str, pos: usize) -> usize {
    let mut line_start = match s[pos..].find('\n') {
        Some(i) => pos + i + 1,
        None => return s.len(),
    };
    while line_start < s.len() {
        let rest = &s[line_start..];
        let word: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if ITEM_KEYWORDS.contains(&word.as_str()) {
            return line_start;
        }
        line_start = match rest.find('\n') {
            Some(i) => line_start + i + 1,
            None => s.len(),
        };
    }
    s.len()
}

/// `(keyword, name)` at the start of an item that failed to parse.
fn broken_item(s: &str) -> Option<(String, String)> {
    let mut words = s
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|w| !w.is_empty());
    let kw = words.next()?;
    let name = words.next()?;
    // `particel bead { ... }` is the particle `bead`, misspelt: its uses are echoes too.
    let kw = if ITEM_KEYWORDS.contains(&kw) {
        kw
    } else {
        did_you_mean(kw, ITEM_KEYWORDS.iter().copied())?
    };
    Some((kw.to_string(), name.to_string()))
}

fn rule_name(rule: Rule) -> Option<&'static str> {
    Some(match rule {
        Rule::EOI => "end of file",
        Rule::top | Rule::study => "an item (`study`, `material`, `particle`, `test`, ...)",
        Rule::fidelity => "`fidelity`",
        Rule::material => "`material`",
        Rule::particle => "`particle`",
        Rule::contact => "`contact`",
        Rule::interaction => "`interaction`",
        Rule::parameter => "`parameter`",
        Rule::test => "`test`",
        Rule::measure => "`measure`",
        Rule::design => "`design`",
        Rule::body => "`body`",
        Rule::factory => "`factory`",
        Rule::run => "`run`",
        Rule::response => "`response`",
        Rule::condition => "`condition`",
        Rule::property | Rule::key | Rule::arg_key => "a property name",
        Rule::named_arg => "an argument",
        Rule::value
        | Rule::arg
        | Rule::component
        | Rule::expr
        | Rule::term
        | Rule::factor
        | Rule::paren
        | Rule::func => "a value",
        Rule::reference => "a name",
        Rule::range => "a range (`low .. high`)",
        Rule::call | Rule::call_head | Rule::effect => "a call (`name(...)`)",
        Rule::call_args => "an argument or `)`",
        Rule::args => "`(`",
        Rule::vector => "a vector (`(x, y, z)`)",
        Rule::list => "a list (`[...]`)",
        Rule::record => "named values (`(name value, ...)`)",
        Rule::quantity | Rule::number => "a number",
        Rule::integer => "a whole number",
        Rule::string => "a string",
        Rule::unit | Rule::unit_atom => "a unit",
        Rule::path | Rule::ident | Rule::pair => "a name",
        Rule::pm => "`±`",
        Rule::measured => "`=`",
        Rule::measure_file => "`from`",
        Rule::measure_at => "`at`",
        Rule::repeats => "`(n ...)`",
        Rule::block => "`{`",
        Rule::kw_default => "`default`",
        Rule::kw_in => "`in`",
        Rule::kw_fixed => "`fixed`",
        Rule::kw_n => "`n`",
        Rule::kw_from => "`from`",
        Rule::kw_at => "`at`",
        _ => return None,
    })
}

fn syntax_error(source: &str, base: usize, e: &pest::error::Error<Rule>) -> Diagnostic {
    use pest::error::{ErrorVariant, InputLocation};
    let at = base
        + match e.location {
            InputLocation::Pos(p) => p,
            InputLocation::Span((s, _)) => s,
        };
    let at = at.min(source.len());
    let token = token_at(source, at);
    let span = Span::new(at, at + token.len());
    let found = if token.is_empty() {
        "end of file".to_string()
    } else if token == "\n" || token == "\r" {
        "end of line".to_string()
    } else if token.chars().any(char::is_control) {
        // A tab or another control character: named by its escape, never printed raw (a
        // diagnostic stays one line in the short format).
        format!("`{}`", token.escape_default())
    } else {
        format!("`{token}`")
    };
    let mut expected: Vec<&str> = match &e.variant {
        ErrorVariant::ParsingError { positives, .. } => {
            positives.iter().filter_map(|r| rule_name(*r)).collect()
        }
        ErrorVariant::CustomError { .. } => Vec::new(),
    };
    expected.sort();
    expected.dedup();
    // A word right after a number that is no unit: report it as an unknown unit.
    // `kg/m^3`: the grammar took `kg/m` and stopped at `^`; report the whole word.
    let glued = source[..at].len()
        - source[..at]
            .trim_end_matches(|c: char| c.is_ascii_alphanumeric() || c == '/' || c == '%')
            .len();
    let (at, token, span) = if glued > 0 && token.starts_with('^') {
        let start = (at - glued).max(base);
        let word = &source[start..at + token.len()];
        (start, word, Span::new(start, at + token.len()))
    } else {
        (at, token, span)
    };
    let after_number = source[..at]
        .trim_end()
        .chars()
        .last()
        .is_some_and(|c| c.is_ascii_digit());
    // A unit starts with a letter or `%`: `0.8` after a number is a number, not a unit.
    let unitlike = token
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '%')
        && token.len() <= 6
        && token
            .chars()
            .any(|c| c == '/' || c == '^' || c.is_ascii_digit());
    // `24.5°`: the degree sign is no unit atom; calib spells it `deg`.
    if after_number && token.starts_with('°') {
        let sign = Span::new(at, at + '°'.len_utf8());
        let number = source[..at].trim_end();
        let digits = number.len()
            - number
                .trim_end_matches(|c: char| c.is_ascii_digit() || c == '.' || c == '-')
                .len();
        return Diagnostic::new(Code::UnknownUnit, sign, "unknown unit `°`")
            .label("not a unit calib knows")
            .help(format!(
                "write degrees as `deg`: `{} deg`",
                &number[number.len() - digits..]
            ));
    }
    if after_number && unitlike {
        let head: String = token
            .chars()
            .take_while(|c| c.is_ascii_alphabetic() || *c == '%')
            .collect();
        let mut d = Diagnostic::new(Code::UnknownUnit, span, format!("unknown unit `{token}`"))
            .label("not a unit calib knows");
        d = match did_you_mean(&head, UNIT_ATOMS.iter().copied()) {
            Some(_) if token.contains('^') => d.help(format!(
                "write exponents as a digit, e.g. `{}`",
                token.replace('^', "")
            )),
            _ => d.help(format!(
                "units: {}; combine with `/` and an exponent digit, e.g. `kg/m3`",
                UNIT_ATOMS.join(", ")
            )),
        };
        return d;
    }
    // `density 2500 furlong poisson 0.3`: the grammar took `furlong` as the next property's
    // key and `poisson` as its value, and stopped at `0.3`. Report the unknown unit.
    if token.starts_with(|c: char| c.is_ascii_digit() || c == '-') {
        if let Some((start, word)) = word_after_number(source, at) {
            let help = match did_you_mean(word, UNIT_ATOMS.iter().copied()) {
                Some(u) => format!("did you mean `{u}`?"),
                None => format!(
                    "units: {}; combine with `/` and an exponent digit, e.g. `kg/m3`",
                    UNIT_ATOMS.join(", ")
                ),
            };
            return Diagnostic::new(
                Code::UnknownUnit,
                Span::new(start, start + word.len()),
                format!("unknown unit `{word}`"),
            )
            .label("not a unit calib knows")
            .help(help);
        }
    }
    // An opening quote with no closing one on its line.
    if token == "\""
        || source[..at]
            .rsplit('\n')
            .next()
            .is_some_and(|l| l.matches('"').count() % 2 == 1)
    {
        let line_end = source[at..].find('\n').map_or(source.len(), |i| at + i);
        if !source[at + token.len().min(1)..line_end].contains('"') {
            let start = if token == "\"" {
                at
            } else {
                source[..at].rfind('"').unwrap_or(at)
            };
            return Diagnostic::new(
                Code::Syntax,
                Span::new(start, line_end),
                "unterminated string",
            )
            .label("this string has no closing `\"`")
            .help("close the string on the same line");
        }
    }
    // Only an optional unit was possible here: the literal that was really expected (`..`,
    // `,`, `)`) is no rule, so pest does not name it. Do not claim a unit was expected.
    let after_quantity = expected == ["a unit"];
    let message = if expected.is_empty() || after_quantity {
        format!("unexpected {found}")
    } else {
        format!("expected {}, found {found}", join_or(&expected))
    };
    let mut d = Diagnostic::new(Code::Syntax, span, message).label("unexpected here");
    // The error is on a later line that starts a new item: the item before is not closed.
    let line_start = source[..at].rfind('\n').map_or(0, |i| i + 1);
    let first_word: String = source[line_start..]
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    let item_text = source.get(base..at).unwrap_or("");
    let unclosed = item_text.matches('{').count() > item_text.matches('}').count();
    if line_start > base && unclosed && ITEM_KEYWORDS.contains(&first_word.as_str()) {
        let item_line = source[..base].matches('\n').count() + 1;
        return d.help(format!(
            "`{first_word}` starts a new item here, but the item on line {item_line} is not closed: is a `}}` missing?"
        ));
    }
    if first_word == "interaction" && expected.contains(&"`default`") {
        d = d.help("an interaction names a pair of materials, `interaction a ~ b { ... }`, or is `interaction default { ... }`");
    } else if token == "}"
        && expected.contains(&"an item (`study`, `material`, `particle`, `test`, ...)")
    {
        d = d.help("this `}` closes nothing: delete it");
    } else if token == "±" || token == "+" {
        d = d.help("`±` (or `+-`) takes a standard deviation: `= 41.27 deg ± 1.0 deg`");
    } else if after_quantity {
        d = d.help("after a number comes its unit, `..` in a range (`0.2 .. 0.8`), or `,` or `)` in arguments; a vector has exactly three components, `(x, y, z) mm`");
    } else if token.is_empty() {
        d = d.help("the file ends early: is a `}` or a value missing?");
    } else if let Some(kw) =
        did_you_mean(token, ITEM_KEYWORDS.iter().copied()).filter(|k| *k != token)
    {
        d = d.help(format!("did you mean `{kw}`?"));
    }
    d
}

/// Before `at`: `NUMBER WORD KEY` on one line, where WORD is no unit. Returns WORD and
/// its start.
fn word_after_number(s: &str, at: usize) -> Option<(usize, &str)> {
    let is_word = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '/' || c == '%';
    let before = &s[..at];
    let end2 = before.trim_end_matches([' ', '\t']).len();
    let start2 = before[..end2].trim_end_matches(is_word).len();
    let end1 = before[..start2].trim_end_matches([' ', '\t']).len();
    let start1 = before[..end1].trim_end_matches(is_word).len();
    let (word, key) = (&before[start1..end1], &before[start2..end2]);
    let number_before = before[..start1]
        .trim_end_matches([' ', '\t'])
        .ends_with(|c: char| c.is_ascii_digit());
    let plain = |w: &str| w.starts_with(|c: char| c.is_ascii_alphabetic()) && w.len() <= 10;
    (start2 > end1
        && start1 < end1
        && number_before
        && plain(word)
        && plain(key)
        && !ITEM_KEYWORDS.contains(&key))
    .then_some((start1, word))
}

fn join_or(items: &[&str]) -> String {
    match items {
        [] => String::new(),
        [one] => one.to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// The word (or single character) at `at`.
fn token_at(s: &str, at: usize) -> &str {
    let rest = &s[at..];
    let word_len: usize = rest
        .char_indices()
        .take_while(|(_, c)| c.is_alphanumeric() || matches!(c, '_' | '.' | '/' | '^' | '%'))
        .map(|(i, c)| i + c.len_utf8())
        .last()
        .unwrap_or(0);
    if word_len > 0 {
        &rest[..word_len]
    } else {
        rest.chars().next().map_or("", |c| &rest[..c.len_utf8()])
    }
}

// ---- lowering: pest pairs → syntax tree. The grammar guarantees the shapes matched here;
// anything unexpected lowers to an empty node rather than panicking.

struct L {
    base: usize,
}

impl L {
    fn span(&self, p: &Pair<Rule>) -> Span {
        let s = p.as_span();
        Span::new(self.base + s.start(), self.base + s.end())
    }
    fn ident(&self, p: Pair<Rule>) -> Ident {
        Ident {
            name: p.as_str().to_string(),
            span: self.span(&p),
        }
    }
    fn string(&self, p: Pair<Rule>) -> Str {
        let raw = p.as_str();
        let inner = raw
            .strip_prefix('"')
            .and_then(|r| r.strip_suffix('"'))
            .unwrap_or(raw);
        // The grammar allows `\"` and `\\` only.
        let value = inner
            .replace("\\\\", "\u{0}")
            .replace("\\\"", "\"")
            .replace('\u{0}', "\\");
        Str {
            value,
            span: self.span(&p),
        }
    }
    fn block(&self, p: Pair<Rule>) -> Block {
        let span = self.span(&p);
        let props = p.into_inner().map(|q| self.property(q)).collect();
        Block { props, span }
    }
    fn property(&self, p: Pair<Rule>) -> Property {
        let span = self.span(&p);
        let mut inner = p.into_inner();
        let key = inner
            .next()
            .map(|k| self.ident(k))
            .unwrap_or_else(|| Ident::empty(span));
        let value = inner
            .next()
            .map(|v| self.value(v))
            .unwrap_or_else(|| empty_value(span));
        Property { key, value, span }
    }
    fn named_block(&self, p: Pair<Rule>) -> NamedBlock {
        let span = self.span(&p);
        let mut name = Ident::empty(span);
        let mut block = Block {
            props: Vec::new(),
            span,
        };
        for q in p.into_inner() {
            match q.as_rule() {
                Rule::ident => name = self.ident(q),
                Rule::block => block = self.block(q),
                _ => {}
            }
        }
        NamedBlock { name, block, span }
    }
    fn value(&self, p: Pair<Rule>) -> Value {
        // `value` wraps exactly one alternative.
        let p = match p.as_rule() {
            Rule::value | Rule::component => match p.into_inner().next() {
                Some(q) => q,
                None => return empty_value(Span::default()),
            },
            _ => p,
        };
        let span = self.span(&p);
        let kind = match p.as_rule() {
            Rule::quantity => return self.quantity(p),
            Rule::expr => return self.expr(p),
            Rule::range => {
                let mut it = p.into_inner().map(|q| self.quantity(q));
                let lo = it.next().unwrap_or_else(|| empty_value(span));
                let hi = it.next().unwrap_or_else(|| empty_value(span));
                ValueKind::Range(Box::new(lo), Box::new(hi))
            }
            Rule::call => ValueKind::Call(self.call(p)),
            Rule::vector => {
                let mut comps = Vec::new();
                let mut unit = None;
                for q in p.into_inner() {
                    match q.as_rule() {
                        Rule::unit => {
                            unit = Some(Unit {
                                text: q.as_str().to_string(),
                                span: self.span(&q),
                            })
                        }
                        _ => comps.push(self.value(q)),
                    }
                }
                ValueKind::Vector(comps, unit)
            }
            Rule::list => ValueKind::List(p.into_inner().map(|q| self.value(q)).collect()),
            Rule::record => ValueKind::Record(
                p.into_inner()
                    .map(|a| {
                        let span = self.span(&a);
                        self.named_arg(a, span)
                    })
                    .collect(),
            ),
            Rule::string => ValueKind::Str(self.string(p).value),
            Rule::path => ValueKind::Path(p.into_inner().map(|q| self.ident(q)).collect()),
            _ => ValueKind::List(Vec::new()),
        };
        Value { kind, span }
    }
    /// An expression; a lone number or name lowers to the plain value it always was.
    fn expr(&self, p: Pair<Rule>) -> Value {
        let span = self.span(&p);
        match p.as_rule() {
            Rule::expr | Rule::term => {
                let mut it = p.into_inner();
                let Some(first) = it.next() else {
                    return empty_value(span);
                };
                let mut acc = self.expr(first);
                while let (Some(op), Some(rhs)) = (it.next(), it.next()) {
                    let rhs = self.expr(rhs);
                    let op_kind = match op.as_str() {
                        "+" => BinOp::Add,
                        "-" => BinOp::Sub,
                        "*" => BinOp::Mul,
                        _ => BinOp::Div,
                    };
                    let s = acc.span.join(rhs.span);
                    acc = Value {
                        kind: ValueKind::Binary {
                            op: op_kind,
                            op_span: self.span(&op),
                            lhs: Box::new(acc),
                            rhs: Box::new(rhs),
                        },
                        span: s,
                    };
                }
                acc
            }
            Rule::factor => {
                let mut neg = false;
                let mut inner = empty_value(span);
                for q in p.into_inner() {
                    match q.as_rule() {
                        Rule::neg_op => neg = true,
                        _ => inner = self.expr(q),
                    }
                }
                if neg {
                    Value {
                        kind: ValueKind::Neg(Box::new(inner)),
                        span,
                    }
                } else {
                    inner
                }
            }
            Rule::paren => {
                let inner = p
                    .into_inner()
                    .next()
                    .map(|q| self.expr(q))
                    .unwrap_or_else(|| empty_value(span));
                Value {
                    kind: ValueKind::Paren(Box::new(inner)),
                    span,
                }
            }
            Rule::func => {
                let mut name = Ident::empty(span);
                let mut args = Vec::new();
                for q in p.into_inner() {
                    match q.as_rule() {
                        Rule::func_head => {
                            if let Some(n) = q.into_inner().next() {
                                name = self.ident(n);
                            }
                        }
                        _ => args.push(self.expr(q)),
                    }
                }
                Value {
                    kind: ValueKind::Func(name, args),
                    span,
                }
            }
            Rule::quantity => self.quantity(p),
            Rule::reference => Value {
                kind: ValueKind::Path(p.into_inner().map(|q| self.ident(q)).collect()),
                span,
            },
            _ => empty_value(span),
        }
    }
    fn quantity(&self, p: Pair<Rule>) -> Value {
        let span = self.span(&p);
        let mut value = 0.0;
        let mut unit = None;
        for q in p.into_inner() {
            match q.as_rule() {
                Rule::number => value = q.as_str().parse().unwrap_or(f64::NAN),
                Rule::unit => {
                    unit = Some(Unit {
                        text: q.as_str().to_string(),
                        span: self.span(&q),
                    })
                }
                _ => {}
            }
        }
        Value {
            kind: ValueKind::Number { value, unit },
            span,
        }
    }
    fn call(&self, p: Pair<Rule>) -> Call {
        let span = self.span(&p);
        let mut name = Ident::empty(span);
        let mut args = Vec::new();
        for q in p.into_inner() {
            match q.as_rule() {
                Rule::call_head => {
                    if let Some(i) = q.into_inner().next() {
                        name = self.ident(i);
                    }
                }
                Rule::call_args => args = self.args(q),
                _ => {}
            }
        }
        Call { name, args, span }
    }
    fn args(&self, p: Pair<Rule>) -> Vec<Arg> {
        p.into_inner().map(|a| self.arg(a)).collect()
    }
    /// `name value` (a `named_arg` pair), as an argument spanning `span`.
    fn named_arg(&self, p: Pair<Rule>, span: Span) -> Arg {
        let mut it = p.into_inner();
        let key = it
            .next()
            .and_then(|k| k.into_inner().next())
            .map(|k| self.ident(k));
        let value = it
            .next()
            .map(|v| self.value(v))
            .unwrap_or_else(|| empty_value(span));
        Arg { key, value, span }
    }
    fn arg(&self, a: Pair<Rule>) -> Arg {
        let span = self.span(&a);
        let Some(inner) = a.into_inner().next() else {
            return Arg {
                key: None,
                value: empty_value(span),
                span,
            };
        };
        if inner.as_rule() == Rule::named_arg {
            self.named_arg(inner, span)
        } else {
            Arg {
                key: None,
                value: self.value(inner),
                span,
            }
        }
    }
}

impl L {
    /// One item of a test's block (`body`, `factory`, `run`, `response`, `condition`, a
    /// property); `None` for anything else.
    fn test_item(&self, q: Pair<Rule>) -> Option<TestItem> {
        let l = self;
        let qspan = l.span(&q);
        Some(match q.as_rule() {
            Rule::body => {
                let mut bname = Ident::empty(qspan);
                let mut shape = Call::bare(bname.clone(), qspan);
                let mut block = None;
                for r in q.into_inner() {
                    match r.as_rule() {
                        Rule::ident => bname = l.ident(r),
                        Rule::call => shape = l.call(r),
                        Rule::block => block = Some(l.block(r)),
                        _ => {}
                    }
                }
                TestItem::Body {
                    name: bname,
                    shape,
                    block,
                    span: qspan,
                }
            }
            Rule::factory => TestItem::Factory(l.named_block(q)),
            Rule::run => {
                let block = q
                    .into_inner()
                    .find(|r| r.as_rule() == Rule::block)
                    .map(|r| l.block(r))
                    .unwrap_or_default();
                TestItem::Run { block, span: qspan }
            }
            Rule::response => {
                let mut rname = Ident::empty(qspan);
                let mut call = Call::bare(rname.clone(), qspan);
                for r in q.into_inner() {
                    match r.as_rule() {
                        Rule::ident => rname = l.ident(r),
                        Rule::call => call = l.call(r),
                        _ => {}
                    }
                }
                TestItem::Response {
                    name: rname,
                    call,
                    span: qspan,
                }
            }
            Rule::condition => {
                let mut cname = Ident::empty(qspan);
                let mut values = Vec::new();
                let mut derived = None;
                for r in q.into_inner() {
                    match r.as_rule() {
                        Rule::ident => cname = l.ident(r),
                        Rule::list => values = r.into_inner().map(|v| l.value(v)).collect(),
                        Rule::expr => derived = Some(l.expr(r)),
                        _ => {}
                    }
                }
                TestItem::Condition {
                    name: cname,
                    values,
                    derived,
                    span: qspan,
                }
            }
            Rule::property => TestItem::Property(l.property(q)),
            _ => return None,
        })
    }
}

fn empty_value(span: Span) -> Value {
    Value {
        kind: ValueKind::List(Vec::new()),
        span,
    }
}

fn lower_item(p: Pair<Rule>, base: usize) -> Item {
    let l = L { base };
    let span = l.span(&p);
    match p.as_rule() {
        Rule::study => {
            let mut name = Str {
                value: String::new(),
                span,
            };
            let mut block = Block::default();
            for q in p.into_inner() {
                match q.as_rule() {
                    Rule::string => name = l.string(q),
                    Rule::block => block = l.block(q),
                    _ => {}
                }
            }
            Item::Study { name, block, span }
        }
        Rule::fidelity => Item::Fidelity(l.named_block(p)),
        Rule::material => Item::Material(l.named_block(p)),
        Rule::particle => Item::Particle(l.named_block(p)),
        Rule::contact => {
            let effects = p
                .into_inner()
                .filter(|q| q.as_rule() == Rule::effect)
                .filter_map(|q| {
                    let espan = l.span(&q);
                    let inner = q.into_inner().next()?;
                    Some(match inner.as_rule() {
                        Rule::call => l.call(inner),
                        _ => Call::bare(l.ident(inner), espan),
                    })
                })
                .collect();
            Item::Contact { effects, span }
        }
        Rule::interaction => {
            let mut pair = None;
            let mut block = Block::default();
            for q in p.into_inner() {
                match q.as_rule() {
                    Rule::pair => {
                        let mut it = q.into_inner().map(|i| l.ident(i));
                        if let (Some(a), Some(b)) = (it.next(), it.next()) {
                            pair = Some((a, b));
                        }
                    }
                    Rule::block => block = l.block(q),
                    _ => {}
                }
            }
            Item::Interaction { pair, block, span }
        }
        Rule::parameter => {
            let mut name = Ident::empty(span);
            let mut label = None;
            let mut range = empty_value(span);
            let mut fixed = None;
            for q in p.into_inner() {
                match q.as_rule() {
                    Rule::ident => name = l.ident(q),
                    Rule::string => label = Some(l.string(q)),
                    Rule::range => range = l.value(q),
                    Rule::quantity => fixed = Some(l.quantity(q)),
                    _ => {}
                }
            }
            Item::Parameter(Parameter {
                name,
                label,
                range,
                fixed,
                span,
            })
        }
        Rule::test => {
            let mut name = Ident::empty(span);
            let mut items = Vec::new();
            for q in p.into_inner() {
                match q.as_rule() {
                    Rule::ident => name = l.ident(q),
                    _ => items.extend(l.test_item(q)),
                }
            }
            Item::Test(Test { name, items, span })
        }
        Rule::measure => {
            let mut target = Vec::new();
            let mut target_span = span;
            let mut at = Vec::new();
            let mut source = MeasureSource::File(Str {
                value: String::new(),
                span,
            });
            for q in p.into_inner() {
                match q.as_rule() {
                    Rule::path => {
                        target_span = l.span(&q);
                        target = q.into_inner().map(|i| l.ident(i)).collect();
                    }
                    Rule::measure_at => {
                        if let Some(a) = q.into_inner().find(|r| r.as_rule() == Rule::args) {
                            at = l.args(a);
                        }
                    }
                    Rule::measured => {
                        let mut value = empty_value(span);
                        let mut sd = None;
                        let mut n = None;
                        let mut seen_value = false;
                        for r in q.into_inner() {
                            match r.as_rule() {
                                Rule::quantity if !seen_value => {
                                    value = l.quantity(r);
                                    seen_value = true;
                                }
                                Rule::quantity => sd = Some(l.quantity(r)),
                                Rule::repeats => {
                                    if let Some(i) =
                                        r.into_inner().find(|x| x.as_rule() == Rule::integer)
                                    {
                                        n = Some((
                                            i.as_str().parse().unwrap_or(u64::MAX),
                                            l.span(&i),
                                        ));
                                    }
                                }
                                _ => {}
                            }
                        }
                        source = MeasureSource::Inline { value, sd, n };
                    }
                    Rule::measure_file => {
                        if let Some(s) = q.into_inner().find(|r| r.as_rule() == Rule::string) {
                            source = MeasureSource::File(l.string(s));
                        }
                    }
                    _ => {}
                }
            }
            Item::Measure(Measure {
                target,
                target_span,
                at,
                source,
                span,
            })
        }
        _ => {
            // Rule::design (the only other item).
            let block = p
                .into_inner()
                .find(|q| q.as_rule() == Rule::block)
                .map(|q| l.block(q))
                .unwrap_or_default();
            Item::Design { block, span }
        }
    }
}
