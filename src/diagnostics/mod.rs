//! Diagnostics are plain data: a stable code, a severity, a message, labelled spans and an
//! optional hint. Every pass pushes into a [`Diagnostics`] sink and carries on; the
//! renderers (terminal through miette, JSON, the language server) all read the same value.

mod codes;
pub mod render;

pub use codes::Code;

use crate::span::Span;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    Error,
    Warning,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Label {
    pub span: Span,
    pub message: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnostic {
    pub code: Code,
    pub severity: Severity,
    /// Lowercase, no trailing period.
    pub message: String,
    /// The first label is the primary one: its span is where the diagnostic is reported.
    pub labels: Vec<Label>,
    pub help: Option<String>,
}

impl Diagnostic {
    /// A diagnostic with the code's own severity, reported at `span`.
    pub fn new(code: Code, span: Span, message: impl Into<String>) -> Self {
        Diagnostic {
            code,
            severity: code.severity(),
            message: message.into(),
            labels: vec![Label {
                span,
                message: String::new(),
            }],
            help: None,
        }
    }
    /// Text for the primary label.
    pub fn label(mut self, message: impl Into<String>) -> Self {
        self.labels[0].message = message.into();
        self
    }
    /// A secondary label elsewhere in the file.
    pub fn also(mut self, span: Span, message: impl Into<String>) -> Self {
        self.labels.push(Label {
            span,
            message: message.into(),
        });
        self
    }
    pub fn help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }
    pub fn span(&self) -> Span {
        self.labels[0].span
    }
}

/// Named constructors for the diagnostics raised in many places (in the manner of Prisma's
/// `DatamodelError::new_duplicate_*`): one wording, one set of labels, written once.
impl Diagnostic {
    /// `{subject} is defined twice` ([`Code::Duplicate`]), at the second definition, with
    /// the first pointed at. `subject` names the thing: ``condition `drop` ``.
    pub fn new_defined_twice(subject: &str, span: Span, first: Span) -> Self {
        Diagnostic::new(Code::Duplicate, span, format!("{subject} is defined twice"))
            .label("second definition")
            .also(first, "first defined here")
    }
    /// A thing given a second time ([`Code::Duplicate`]): `message` at `span`, labelled
    /// `label`, with the first one pointed at.
    pub fn new_given_twice(
        message: impl Into<String>,
        span: Span,
        label: &str,
        first: Span,
    ) -> Self {
        Diagnostic::new(Code::Duplicate, span, message)
            .label(label)
            .also(first, "first here")
    }
    /// The help of a name that is none of `candidates`: ``did you mean `X`?`` when one is
    /// close ([`did_you_mean`]), else `otherwise` (what the names are, how to declare one).
    pub fn did_you_mean<'a>(
        self,
        name: &str,
        candidates: impl IntoIterator<Item = &'a str>,
        otherwise: impl Into<String>,
    ) -> Self {
        match did_you_mean(name, candidates) {
            Some(s) => self.help(format!("did you mean `{s}`?")),
            None => self.help(otherwise),
        }
    }
}

/// The sink every pass pushes into.
#[derive(Clone, Debug, Default)]
pub struct Diagnostics {
    items: Vec<Diagnostic>,
}

impl Diagnostics {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn push(&mut self, d: Diagnostic) {
        self.items.push(d);
    }
    pub fn has_errors(&self) -> bool {
        self.items.iter().any(|d| d.severity == Severity::Error)
    }
    pub fn error_count(&self) -> usize {
        self.items
            .iter()
            .filter(|d| d.severity == Severity::Error)
            .count()
    }
    pub fn extend(&mut self, other: Diagnostics) {
        self.items.extend(other.items);
    }
    /// The diagnostics in source order (stable for equal positions).
    pub fn into_sorted(mut self) -> Vec<Diagnostic> {
        self.items.sort_by_key(|d| (d.span().start, d.span().end));
        self.items
    }
    pub fn iter(&self) -> impl Iterator<Item = &Diagnostic> {
        self.items.iter()
    }
    pub fn len(&self) -> usize {
        self.items.len()
    }
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}

/// The candidate closest to `name` by edit distance, if it is close enough to be a likely
/// typo (at most a third of the longer name's length, and at least one character shared).
pub fn did_you_mean<'a>(
    name: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<&'a str> {
    let mut best: Option<(usize, &str)> = None;
    for c in candidates {
        let d = edit_distance(&name.to_lowercase(), &c.to_lowercase());
        let limit = (name.chars().count().max(c.chars().count()) / 3).max(1);
        if d <= limit && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    best.map(|(_, c)| c)
}

/// Optimal string alignment distance (Levenshtein plus adjacent transpositions).
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let w = b.len() + 1;
    let mut d = vec![0usize; (a.len() + 1) * w];
    for i in 0..=a.len() {
        d[i * w] = i;
    }
    for (j, cell) in d.iter_mut().enumerate().take(w) {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut v = (d[(i - 1) * w + j] + 1)
                .min(d[i * w + j - 1] + 1)
                .min(d[(i - 1) * w + j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                v = v.min(d[(i - 2) * w + j - 2] + 1);
            }
            d[i * w + j] = v;
        }
    }
    d[a.len() * w + b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_catch_typos_not_strangers() {
        let names = ["tail_stem", "tail_leaf", "dust", "steel"];
        assert_eq!(did_you_mean("tail_stme", names), Some("tail_stem"));
        assert_eq!(did_you_mean("dusst", names), Some("dust"));
        assert_eq!(did_you_mean("stel", names), Some("steel"));
        assert_eq!(did_you_mean("granite", names), None);
        assert_eq!(edit_distance("abcd", "acbd"), 1);
    }
}
