//! Hover: what a defined name is and where it is used, a quantity in SI, or what a keyword
//! means (from the vocabulary table, [`crate::syntax::vocabulary`]).

use super::analysis::Analysis;
use super::diagnostics::range;
use super::index;
use lsp_types as lt;

pub(super) fn hover(text: &str, pos: lt::Position) -> Option<lt::Hover> {
    let a = Analysis::new(text);
    let offset = a.offset(pos);
    let (span, text) = if let Some(d) = a.index.def_at(offset) {
        let at = a
            .index
            .refs
            .iter()
            .find(|r| r.span.start <= offset && offset <= r.span.end);
        let span = at.map_or(a.index.defs[d].name_span, |r| r.span);
        (span, a.describe(d))
    } else if let Some(q) = a.index.quantity_at(offset) {
        q
    } else {
        let (span, word) = index::word_at(text, offset)?;
        (span, index::keyword_doc(word)?.to_string())
    };
    Some(lt::Hover {
        contents: lt::HoverContents::Markup(lt::MarkupContent {
            kind: lt::MarkupKind::Markdown,
            value: text,
        }),
        range: Some(range(&a.lines, span)),
    })
}
