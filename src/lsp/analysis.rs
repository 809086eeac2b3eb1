//! A document as the handlers read it: its syntax tree, name index and line index.

use super::index::{self, DefKind, Index};
use crate::span::LineIndex;
use crate::syntax::{self, ast};
use lsp_types as lt;

/// A document's syntax tree, name index and line index.
pub(super) struct Analysis<'a> {
    pub(super) text: &'a str,
    pub(super) file: ast::File,
    pub(super) index: Index,
    pub(super) lines: LineIndex<'a>,
}

impl<'a> Analysis<'a> {
    pub(super) fn new(text: &'a str) -> Self {
        let (file, _) = syntax::parse(text);
        let index = Index::new(&file);
        Analysis {
            text,
            file,
            index,
            lines: LineIndex::new(text),
        }
    }

    pub(super) fn offset(&self, p: lt::Position) -> usize {
        self.lines
            .offset_utf16(p.line as usize, p.character as usize)
    }

    fn line(&self, offset: usize) -> usize {
        self.lines.position(offset).line
    }

    /// Markdown for a defined name: what it is, its first line, and where it is used.
    pub(super) fn describe(&self, d: usize) -> String {
        let def = &self.index.defs[d];
        let head = self.text[def.span.start..def.span.end]
            .lines()
            .next()
            .unwrap_or("");
        let mut s = format!("```calib\n{head}\n```\n");
        if def.kind == DefKind::Parameter {
            s.push_str(&self.parameter(&def.name));
        }
        let uses: Vec<String> = self
            .index
            .uses(d)
            .map(|r| format!("line {} ({})", self.line(r.span.start), r.context))
            .collect();
        if uses.is_empty() {
            s.push_str(&format!(
                "\n{} `{}`, not used",
                def.kind.keyword(),
                def.name
            ));
        } else {
            s.push_str(&format!(
                "\n{} `{}`, used on {}",
                def.kind.keyword(),
                def.name,
                uses.join(", ")
            ));
        }
        s
    }

    fn parameter(&self, name: &str) -> String {
        let Some(p) = self.file.items.iter().find_map(|i| match i {
            ast::Item::Parameter(p) if p.name.name == name => Some(p),
            _ => None,
        }) else {
            return String::new();
        };
        let mut s = String::new();
        if let Some(l) = &p.label {
            s.push_str(&format!("\n{}\n", l.value));
        }
        if let ast::ValueKind::Range(lo, hi) = &p.range.kind {
            let si = |v: &ast::Value| match &v.kind {
                ast::ValueKind::Number { value, unit } => {
                    let factor = unit
                        .as_ref()
                        .and_then(|u| crate::units::parse_unit(&u.text))
                        .map_or(1.0, |(f, _)| f);
                    index::si(value * factor)
                }
                _ => "?".into(),
            };
            s.push_str(&format!(
                "\nrange {} (SI: {} .. {})\n",
                &self.text[p.range.span.start..p.range.span.end],
                si(lo),
                si(hi)
            ));
        }
        if let Some(f) = &p.fixed {
            s.push_str(&format!(
                "\nfixed at {}\n",
                &self.text[f.span.start..f.span.end]
            ));
        }
        s
    }
}
