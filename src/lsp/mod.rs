//! `calib lsp`: a language server on stdin/stdout, on the synchronous `lsp-server` crate.
//!
//! - Documents are synchronised in full (didOpen, didChange, didClose).
//! - Diagnostics come from the very same [`check::check`] that `calib check` runs, with the
//!   spec's files (meshes, CSVs) resolved beside the document's path; columns are UTF-16
//!   code units, as the protocol asks. A document is checked when opened, and after an
//!   edit once [`DEBOUNCE`] has passed without another edit to it, or [`MAX_DELAY`] after
//!   its first unchecked edit while edits keep coming. Nothing is simulated.
//! - Hover, completion, go to definition, references, document symbols (see [`index`]) and
//!   formatting (the `calib fmt` formatter).
//! - A message that is not JSON-RPC, or badly framed (see [`framing`]), is logged to stderr
//!   and skipped; the server reads on from the next header. A handler that panics
//!   is answered with an error; neither stops the server.
//!
//! One file a concern, as in ruff's server: [`transport`] (stdin/stdout), `server` (the
//! loop, the documents, the typed dispatch), and a file per handler: `diagnostics`,
//! `hover`, `completion`, `navigation` (definition, references), `symbols`,
//! `formatting`; [`index`] and `analysis` are what the handlers read.

mod analysis;
mod completion;
mod diagnostics;
mod formatting;
pub mod framing;
mod hover;
pub mod index;
mod navigation;
mod server;
mod symbols;
pub mod transport;

pub use diagnostics::diagnostics;

use lsp_types as lt;
use std::time::Duration;

/// Quiet time after an edit before the document is checked again.
pub const DEBOUNCE: Duration = Duration::from_millis(200);
/// While edits keep coming, the longest a document waits for a check after its first
/// unchecked edit.
pub const MAX_DELAY: Duration = Duration::from_millis(600);

/// Serve on stdin/stdout until `exit`: `Ok(true)` after `shutdown` then `exit`, `Ok(false)`
/// when `exit` came without `shutdown` (the protocol then asks for exit code 1).
pub fn serve_stdio() -> Result<bool, String> {
    let (connection, writer) = transport::stdio();
    let result = server::serve(&connection);
    drop(connection);
    // Let the writer flush what was queued (the reader blocks on stdin; it ends with us).
    let _ = writer.join();
    result
}

fn capabilities() -> lt::ServerCapabilities {
    lt::ServerCapabilities {
        text_document_sync: Some(lt::TextDocumentSyncCapability::Kind(
            lt::TextDocumentSyncKind::FULL,
        )),
        hover_provider: Some(lt::HoverProviderCapability::Simple(true)),
        completion_provider: Some(lt::CompletionOptions {
            trigger_characters: Some(vec![".".into()]),
            ..Default::default()
        }),
        definition_provider: Some(lt::OneOf::Left(true)),
        references_provider: Some(lt::OneOf::Left(true)),
        document_symbol_provider: Some(lt::OneOf::Left(true)),
        document_formatting_provider: Some(lt::OneOf::Left(true)),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::completion::completion;
    use super::server::{guarded, uri_path};
    use super::*;
    use crate::check::NoFiles;
    use std::path::PathBuf;

    fn labels(text: &str, line: u32, character: u32) -> Vec<(String, String)> {
        completion(text, lt::Position { line, character })
            .into_iter()
            .map(|i| (i.label, i.detail.unwrap_or_default()))
            .collect()
    }

    #[test]
    fn completion_and_hover_know_the_vocabulary() {
        let test = "test t {\n  co";
        let items = labels(test, 1, 4);
        assert!(
            items
                .iter()
                .any(|(l, d)| l == "conditions" && d.contains("zip")),
            "{items:?}"
        );
        let body = "test t {\n  body b cylinder(diameter 1 mm, height 1 mm) {\n    ro";
        let items = labels(body, 2, 6);
        assert!(
            items
                .iter()
                .any(|(l, d)| l == "rough" && d.contains("fixed")),
            "{items:?}"
        );
        assert!(!items.iter().any(|(l, _)| l == "factory"), "{items:?}");
        for w in [
            "rough",
            "spheres",
            "discrete",
            "sieve",
            "sqrt",
            "repose_angle",
        ] {
            assert!(index::keyword_doc(w).is_some(), "no hover for `{w}`");
        }
    }

    #[test]
    fn a_panicking_handler_becomes_an_error() {
        let r: Result<(), String> = guarded(|| panic!("boom"));
        assert_eq!(
            r,
            Err("internal error (a handler panicked: boom)".to_string())
        );
        assert_eq!(guarded(|| 2), Ok(2));
    }

    #[test]
    fn diagnostics_use_utf16_columns() {
        // `é` is 2 bytes and 1 UTF-16 unit, `𝜇` 4 bytes and 2 units: before `mx` the
        // byte, character and UTF-16 counts all differ.
        let text =
            "study \"é𝜇 x\" { seed 1 }  particle p { material mx  shape sphere(diameter 1 mm) }\n";
        let d = diagnostics(text, &NoFiles);
        let unknown = d
            .iter()
            .find(|d| d.message.contains("`mx`"))
            .expect("the unknown material");
        let byte = text.find("mx").expect("mx");
        assert_eq!(unknown.range.start.line, 0);
        assert_eq!(
            unknown.range.start.character as usize,
            text[..byte].encode_utf16().count()
        );
        assert_ne!(text[..byte].encode_utf16().count(), byte);
        assert_ne!(
            text[..byte].encode_utf16().count(),
            text[..byte].chars().count()
        );
    }

    #[test]
    fn file_uris_become_paths() {
        assert_eq!(
            uri_path("file:///home/a%20b/spec%C3%A9.calib"),
            Some(PathBuf::from("/home/a b/specé.calib"))
        );
        assert_eq!(uri_path("untitled:Untitled-1"), None);
    }
}
