//! Diagnostics: the checker's, as the protocol wants them, published to the client.

use crate::check::{self, Files};
use crate::diagnostics::Severity;
use crate::span::{LineIndex, Span};
use lsp_server::{Connection, Notification};
use lsp_types::{self as lt, notification::Notification as _};

/// The check's diagnostics as the protocol wants them.
pub fn diagnostics(text: &str, files: &dyn Files) -> Vec<lt::Diagnostic> {
    let (_, diags) = check::check(text, files);
    let lines = LineIndex::new(text);
    diags
        .into_sorted()
        .into_iter()
        .map(|d| {
            let mut message = d.message.clone();
            if !d.labels[0].message.is_empty() {
                message = format!("{message}: {}", d.labels[0].message);
            }
            if let Some(h) = &d.help {
                message = format!("{message}\nhelp: {h}");
            }
            for l in d.labels.iter().skip(1) {
                let p = lines.position(l.span.start);
                message = format!("{message}\nline {}: {}", p.line, l.message);
            }
            lt::Diagnostic {
                range: range(&lines, d.span()),
                severity: Some(match d.severity {
                    Severity::Error => lt::DiagnosticSeverity::ERROR,
                    Severity::Warning => lt::DiagnosticSeverity::WARNING,
                }),
                code: Some(lt::NumberOrString::String(d.code.as_str().into())),
                source: Some("calib".into()),
                message,
                ..Default::default()
            }
        })
        .collect()
}

pub(super) fn position(lines: &LineIndex, offset: usize) -> lt::Position {
    let p = lines.position(offset);
    lt::Position::new((p.line - 1) as u32, p.utf16_column as u32)
}

pub(super) fn range(lines: &LineIndex, span: Span) -> lt::Range {
    lt::Range::new(position(lines, span.start), position(lines, span.end))
}

pub(super) fn publish(
    conn: &Connection,
    uri: &str,
    diagnostics: Vec<lt::Diagnostic>,
    version: Option<i32>,
) {
    let Ok(uri) = uri.parse::<lt::Uri>() else {
        return;
    };
    let p = lt::PublishDiagnosticsParams {
        uri,
        diagnostics,
        version,
    };
    super::server::send(
        conn,
        Notification::new(lt::notification::PublishDiagnostics::METHOD.into(), p).into(),
    );
}
