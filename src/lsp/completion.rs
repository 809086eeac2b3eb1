//! Completion: the item keywords, a test's items and a body's properties from the
//! vocabulary table ([`crate::syntax::vocabulary`]), units, and the names the spec defines.

use super::analysis::Analysis;
use super::index::{self, Context, DefKind};
use crate::syntax::vocabulary::{doc, words, Place};
use lsp_types as lt;

pub(super) fn completion(text: &str, pos: lt::Position) -> Vec<lt::CompletionItem> {
    let a = Analysis::new(text);
    let offset = a.offset(pos);
    let item = |label: &str, kind, detail: &str| lt::CompletionItem {
        label: label.to_string(),
        kind: Some(kind),
        detail: Some(detail.to_string()),
        ..Default::default()
    };
    let keyword = |k: &&str| {
        let doc = index::keyword_doc(k).unwrap_or("");
        item(k, lt::CompletionItemKind::KEYWORD, doc)
    };
    match index::completion_context(text, offset) {
        Context::Item => words(Place::Item)
            .collect::<Vec<_>>()
            .iter()
            .map(keyword)
            .collect(),
        Context::TestItem => words(Place::TestItem)
            .collect::<Vec<_>>()
            .iter()
            .map(keyword)
            .collect(),
        Context::BodyProperty => words(Place::BodyProperty)
            .collect::<Vec<_>>()
            .iter()
            .map(|k| item(k, lt::CompletionItemKind::PROPERTY, doc(k).unwrap_or("")))
            .collect(),
        Context::Unit => index::unit_completions()
            .into_iter()
            .map(|u| {
                let detail = crate::units::parse_unit(u).map_or(String::new(), |(f, d)| {
                    format!("{}: 1 {u} = {} {d}", d.name(), index::si(f))
                });
                item(u, lt::CompletionItemKind::UNIT, &detail)
            })
            .collect(),
        Context::Name => {
            let mut items = Vec::new();
            for d in &a.index.defs {
                let kind = match d.kind {
                    DefKind::Parameter => lt::CompletionItemKind::VARIABLE,
                    DefKind::Material | DefKind::Particle => lt::CompletionItemKind::CLASS,
                    DefKind::Test => lt::CompletionItemKind::MODULE,
                    DefKind::Response | DefKind::Condition => lt::CompletionItemKind::FIELD,
                    DefKind::Body | DefKind::Factory | DefKind::Fidelity => {
                        lt::CompletionItemKind::CONSTANT
                    }
                };
                items.push(item(&d.name, kind, d.kind.keyword()));
                // Responses and conditions are named from outside their test as `test.name`.
                if let (DefKind::Response | DefKind::Condition, Some(t)) = (d.kind, d.test) {
                    let full = format!("{}.{}", a.index.defs[t].name, d.name);
                    items.push(item(&full, kind, d.kind.keyword()));
                }
            }
            items
        }
    }
}
