//! Renderers: the same [`Diagnostic`] value as terminal text (miette) or JSON.

use super::{Diagnostic, Severity};
use crate::span::LineIndex;
use serde::Serialize;
use std::fmt;

/// A diagnostic flattened for `--format json` and other tools: 1-based lines and columns
/// (columns count characters; `end_*` is exclusive).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JsonDiagnostic {
    pub file: String,
    pub severity: Severity,
    pub code: String,
    pub message: String,
    pub line: usize,
    pub column: usize,
    pub end_line: usize,
    pub end_column: usize,
    pub labels: Vec<JsonLabel>,
    pub help: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JsonLabel {
    pub message: String,
    pub line: usize,
    pub column: usize,
    pub end_line: usize,
    pub end_column: usize,
}

pub fn to_json(file: &str, source: &str, diags: &[Diagnostic]) -> Vec<JsonDiagnostic> {
    let index = LineIndex::new(source);
    diags
        .iter()
        .map(|d| {
            let labels: Vec<JsonLabel> = d
                .labels
                .iter()
                .map(|l| {
                    let (a, b) = (index.position(l.span.start), index.position(l.span.end));
                    JsonLabel {
                        message: l.message.clone(),
                        line: a.line,
                        column: a.column,
                        end_line: b.line,
                        end_column: b.column,
                    }
                })
                .collect();
            let primary = &labels[0];
            JsonDiagnostic {
                file: file.to_string(),
                severity: d.severity,
                code: d.code.as_str().to_string(),
                message: d.message.clone(),
                line: primary.line,
                column: primary.column,
                end_line: primary.end_line,
                end_column: primary.end_column,
                labels,
                help: d.help.clone(),
            }
        })
        .collect()
}

/// One line per diagnostic, `file:line:column: severity[code]: message`, as the UI tests
/// and plain logs use.
pub fn to_short(file: &str, source: &str, diags: &[Diagnostic]) -> String {
    let index = LineIndex::new(source);
    let mut out = String::new();
    for d in diags {
        let p = index.position(d.span().start);
        let sev = match d.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        out.push_str(&format!(
            "{file}:{}:{}: {sev}[{}]: {}\n",
            p.line,
            p.column,
            d.code,
            // One line per diagnostic is the format's contract (editors' errorformat).
            d.message.replace(['\n', '\r'], " ")
        ));
    }
    out
}

struct Report<'a> {
    diag: &'a Diagnostic,
    source: Excerpt,
    /// The labels' spans in the excerpt.
    spans: Vec<(usize, usize)>,
}

/// The lines a diagnostic shows (its labels' lines and one line around), with a line
/// longer than [`LONG_LINE`] bytes cut to [`KEEP`] bytes around each label: a diagnostic
/// on a line a megabyte long renders in constant time and prints a readable excerpt.
struct Excerpt {
    name: String,
    text: String,
    /// The 0-based source line of the excerpt's first line.
    first_line: usize,
    /// Per excerpt line, per kept piece: (its 0-based character column in the excerpt,
    /// and in the source).
    columns: Vec<Vec<(usize, usize)>>,
}

const LONG_LINE: usize = 400;
const KEEP: usize = 160;

impl Excerpt {
    /// The excerpt of `d`, and the labels' spans in it.
    fn of(
        file: &str,
        source: &str,
        index: &LineIndex,
        d: &Diagnostic,
    ) -> (Excerpt, Vec<(usize, usize)>) {
        let clamp = |o: usize| o.min(source.len());
        let floor = |mut o: usize| {
            while !source.is_char_boundary(o) {
                o -= 1;
            }
            o
        };
        let ceil = |mut o: usize| {
            while !source.is_char_boundary(o) {
                o += 1;
            }
            o
        };
        // The byte windows kept around the labels, merged.
        let mut windows: Vec<(usize, usize)> = d
            .labels
            .iter()
            .map(|l| {
                (
                    clamp(l.span.start).saturating_sub(KEEP),
                    clamp(l.span.end.max(l.span.start) + KEEP),
                )
            })
            .collect();
        windows.sort();
        let mut merged: Vec<(usize, usize)> = Vec::new();
        for w in windows {
            match merged.last_mut() {
                Some(m) if w.0 <= m.1 => m.1 = m.1.max(w.1),
                _ => merged.push(w),
            }
        }
        let lo = d
            .labels
            .iter()
            .map(|l| clamp(l.span.start))
            .min()
            .unwrap_or(0);
        let hi = d
            .labels
            .iter()
            .map(|l| clamp(l.span.end))
            .max()
            .unwrap_or(0);
        let first_line = index.line_of(lo).saturating_sub(1);
        let last_line = (index.line_of(hi) + 1).min(index.line_count() - 1);
        let mut text = String::new();
        let mut columns = Vec::new();
        // (source offset, excerpt offset, length) of each kept piece.
        let mut pieces: Vec<(usize, usize, usize)> = Vec::new();
        for line in first_line..=last_line {
            let (ls, le) = index.line_range(line);
            let kept: Vec<(usize, usize)> = if le - ls <= LONG_LINE {
                vec![(ls, le)]
            } else {
                let k: Vec<(usize, usize)> = merged
                    .iter()
                    .map(|&(a, b)| (floor(a.max(ls)), ceil(b.min(le))))
                    .filter(|(a, b)| a < b)
                    .collect();
                if k.is_empty() {
                    vec![(ls, ceil(ls + KEEP))]
                } else {
                    k
                }
            };
            let line_start_in_text = text.len();
            let mut cols = Vec::new();
            let mut at = ls;
            for (ks, ke) in kept {
                if ks > at {
                    text.push('…');
                }
                let exc_col = text[line_start_in_text..].chars().count();
                cols.push((exc_col, index.position(ks).column - 1));
                pieces.push((ks, text.len(), ke - ks));
                text.push_str(&source[ks..ke]);
                at = ke;
            }
            if at < le {
                text.push('…');
            }
            columns.push(cols);
            if line < last_line {
                text.push('\n');
            }
        }
        let map = |o: usize| {
            let o = clamp(o);
            let k = pieces.partition_point(|p| p.0 <= o).max(1) - 1;
            let (from, to, len) = pieces[k];
            to + o.saturating_sub(from).min(len)
        };
        let spans = d
            .labels
            .iter()
            .map(|l| {
                let a = map(l.span.start);
                (a, map(l.span.end).max(a) - a)
            })
            .collect();
        (
            Excerpt {
                name: file.to_string(),
                text,
                first_line,
                columns,
            },
            spans,
        )
    }
}

impl miette::SourceCode for Excerpt {
    fn read_span<'a>(
        &'a self,
        span: &miette::SourceSpan,
        before: usize,
        after: usize,
    ) -> Result<Box<dyn miette::SpanContents<'a> + 'a>, miette::MietteError> {
        let c = self.text.as_str().read_span(span, before, after)?;
        // The source column of an excerpt column: from the kept piece it lies in.
        let k = c.column();
        let column = self
            .columns
            .get(c.line())
            .and_then(|cols| cols.iter().rev().find(|(e, _)| *e <= k))
            .map_or(k, |(e, src)| src + (k - e));
        Ok(Box::new(miette::MietteSpanContents::new_named(
            self.name.clone(),
            c.data(),
            *c.span(),
            c.line() + self.first_line,
            column,
            c.line_count(),
        )))
    }
}

impl fmt::Debug for Report<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.diag.message)
    }
}
impl fmt::Display for Report<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.diag.message)
    }
}
impl std::error::Error for Report<'_> {}

impl miette::Diagnostic for Report<'_> {
    fn code<'b>(&'b self) -> Option<Box<dyn fmt::Display + 'b>> {
        Some(Box::new(self.diag.code.as_str()))
    }
    fn severity(&self) -> Option<miette::Severity> {
        Some(match self.diag.severity {
            Severity::Error => miette::Severity::Error,
            Severity::Warning => miette::Severity::Warning,
        })
    }
    fn help<'b>(&'b self) -> Option<Box<dyn fmt::Display + 'b>> {
        self.diag
            .help
            .as_ref()
            .map(|h| Box::new(h) as Box<dyn fmt::Display>)
    }
    fn source_code(&self) -> Option<&dyn miette::SourceCode> {
        Some(&self.source)
    }
    fn labels(&self) -> Option<Box<dyn Iterator<Item = miette::LabeledSpan> + '_>> {
        let labels = self.diag.labels.iter().enumerate().map(|(i, l)| {
            let text = (!l.message.is_empty()).then(|| l.message.clone());
            let span = self.spans[i];
            if i == 0 {
                miette::LabeledSpan::new_primary_with_span(text, span)
            } else {
                miette::LabeledSpan::new_with_span(text, span)
            }
        });
        Some(Box::new(labels))
    }
}

/// Terminal rendering through miette; `color` only when writing to a terminal.
pub fn to_terminal(file: &str, source: &str, diags: &[Diagnostic], color: bool) -> String {
    let theme = if color {
        miette::GraphicalTheme::unicode()
    } else {
        miette::GraphicalTheme::unicode_nocolor()
    };
    let handler = miette::GraphicalReportHandler::new_themed(theme).with_width(100);
    let index = LineIndex::new(source);
    let mut out = String::new();
    for d in diags {
        let (excerpt, spans) = Excerpt::of(file, source, &index, d);
        let report = Report {
            diag: d,
            source: excerpt,
            spans,
        };
        if handler.render_report(&mut out, &report).is_err() {
            out.push_str(&to_short(file, source, std::slice::from_ref(d)));
        }
        out.push('\n');
    }
    out
}
