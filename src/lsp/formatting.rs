//! Formatting: the `calib fmt` formatter, as one edit of the whole document.

use super::diagnostics::range;
use crate::span::{LineIndex, Span};
use crate::syntax::format::{format, FormatError};
use lsp_types as lt;

/// The edits that format `text`: none when it is formatted already, `None` when it has
/// syntax errors (it is left as it is; the diagnostics say why).
pub(super) fn formatting(text: &str) -> Result<Option<Vec<lt::TextEdit>>, String> {
    match format(text) {
        Ok(f) if f == text => Ok(Some(Vec::new())),
        Ok(f) => {
            let lines = LineIndex::new(text);
            let all = range(&lines, Span::new(0, text.len()));
            Ok(Some(vec![lt::TextEdit::new(all, f)]))
        }
        Err(FormatError::Syntax(_)) => Ok(None),
        Err(e) => Err(e.to_string()),
    }
}
