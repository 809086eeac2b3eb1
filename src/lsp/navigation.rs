//! Go to definition and find references, from the name index ([`super::index`]).

use super::analysis::Analysis;
use super::diagnostics::range;
use crate::span::Span;
use lsp_types as lt;

/// Where the name at `pos` is defined.
pub(super) fn definition(text: &str, uri: &lt::Uri, pos: lt::Position) -> Option<lt::Location> {
    let a = Analysis::new(text);
    let def = a.index.def_at(a.offset(pos))?;
    Some(lt::Location::new(
        uri.clone(),
        range(&a.lines, a.index.defs[def].name_span),
    ))
}

/// Where the name at `pos` is used (and, with `declaration`, defined); `None` off a name.
pub(super) fn references(
    text: &str,
    uri: &lt::Uri,
    pos: lt::Position,
    declaration: bool,
) -> Option<Vec<lt::Location>> {
    let a = Analysis::new(text);
    let def = a.index.def_at(a.offset(pos))?;
    let mut spans: Vec<Span> = a.index.uses(def).map(|r| r.span).collect();
    if declaration {
        spans.insert(0, a.index.defs[def].name_span);
    }
    Some(
        spans
            .into_iter()
            .map(|s| lt::Location::new(uri.clone(), range(&a.lines, s)))
            .collect(),
    )
}
