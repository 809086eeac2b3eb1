//! Document symbols: the outline of a spec.

use super::diagnostics::range;
use crate::span::{LineIndex, Span};
use crate::syntax::{self, ast};
use lsp_types as lt;

#[allow(deprecated)] // `DocumentSymbol::deprecated` must be named to build one
fn symbol(
    lines: &LineIndex,
    name: String,
    detail: &str,
    kind: lt::SymbolKind,
    span: Span,
    name_span: Span,
    children: Vec<lt::DocumentSymbol>,
) -> lt::DocumentSymbol {
    lt::DocumentSymbol {
        name: if name.is_empty() {
            detail.to_string()
        } else {
            name
        },
        detail: Some(detail.to_string()),
        kind,
        tags: None,
        deprecated: None,
        range: range(lines, span),
        selection_range: range(lines, name_span),
        children: (!children.is_empty()).then_some(children),
    }
}

/// The outline: every item, and a test's bodies, factories, responses and conditions.
pub(super) fn symbols(text: &str) -> Vec<lt::DocumentSymbol> {
    use lt::SymbolKind as K;
    let (file, _) = syntax::parse(text);
    let lines = LineIndex::new(text);
    let s = |name: String, detail: &str, kind, span: Span, name_span: Span, ch| {
        symbol(&lines, name, detail, kind, span, name_span, ch)
    };
    let head = |span: Span, words: usize| {
        let t = &text[span.start..span.end];
        let end = t
            .split_whitespace()
            .take(words)
            .collect::<Vec<_>>()
            .join(" ");
        (
            end,
            Span::new(
                span.start,
                span.start + t.find('{').unwrap_or(t.len()).min(t.len()),
            ),
        )
    };
    file.items
        .iter()
        .map(|item| match item {
            ast::Item::Study { name, span, .. } => s(
                name.value.clone(),
                "study",
                K::NAMESPACE,
                *span,
                name.span,
                Vec::new(),
            ),
            ast::Item::Fidelity(n) => s(
                n.name.name.clone(),
                "fidelity",
                K::ENUM,
                n.span,
                n.name.span,
                Vec::new(),
            ),
            ast::Item::Material(n) => s(
                n.name.name.clone(),
                "material",
                K::CLASS,
                n.span,
                n.name.span,
                Vec::new(),
            ),
            ast::Item::Particle(n) => s(
                n.name.name.clone(),
                "particle",
                K::STRUCT,
                n.span,
                n.name.span,
                Vec::new(),
            ),
            ast::Item::Parameter(p) => s(
                p.name.name.clone(),
                "parameter",
                K::VARIABLE,
                p.span,
                p.name.span,
                Vec::new(),
            ),
            ast::Item::Contact { span, .. } => {
                let (h, hs) = head(*span, 8);
                s(h, "contact", K::PROPERTY, *span, hs, Vec::new())
            }
            ast::Item::Interaction { pair, span, .. } => {
                let (name, ns) = match pair {
                    Some((a, b)) => (format!("{} ~ {}", a.name, b.name), a.span.join(b.span)),
                    None => ("default".to_string(), head(*span, 2).1),
                };
                s(name, "interaction", K::INTERFACE, *span, ns, Vec::new())
            }
            ast::Item::Test(t) => {
                let children = t
                    .items
                    .iter()
                    .filter_map(|ti| match ti {
                        ast::TestItem::Body { name, span, .. } => Some(s(
                            name.name.clone(),
                            "body",
                            K::OBJECT,
                            *span,
                            name.span,
                            Vec::new(),
                        )),
                        ast::TestItem::Factory(n) => Some(s(
                            n.name.name.clone(),
                            "factory",
                            K::CONSTRUCTOR,
                            n.span,
                            n.name.span,
                            Vec::new(),
                        )),
                        ast::TestItem::Response { name, span, .. } => Some(s(
                            name.name.clone(),
                            "response",
                            K::FIELD,
                            *span,
                            name.span,
                            Vec::new(),
                        )),
                        ast::TestItem::Condition { name, span, .. } => Some(s(
                            name.name.clone(),
                            "condition",
                            K::ENUM_MEMBER,
                            *span,
                            name.span,
                            Vec::new(),
                        )),
                        ast::TestItem::Run { span, .. } => Some(s(
                            "run".into(),
                            "run",
                            K::EVENT,
                            *span,
                            head(*span, 1).1,
                            Vec::new(),
                        )),
                        ast::TestItem::Property(_) => None,
                    })
                    .collect();
                s(
                    t.name.name.clone(),
                    "test",
                    K::MODULE,
                    t.span,
                    t.name.span,
                    children,
                )
            }
            ast::Item::Measure(m) => {
                let name = m
                    .target
                    .iter()
                    .map(|i| i.name.as_str())
                    .collect::<Vec<_>>()
                    .join(".");
                s(
                    name,
                    "measure",
                    K::NUMBER,
                    m.span,
                    m.target_span,
                    Vec::new(),
                )
            }
            ast::Item::Design { span, .. } => s(
                "design".into(),
                "design",
                K::NAMESPACE,
                *span,
                head(*span, 1).1,
                Vec::new(),
            ),
        })
        .collect()
}
