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

pub mod framing;
pub mod index;

use crate::check::{self, Files, NoFiles};
use crate::cli::files::DiskFiles;
use crate::diagnostics::Severity;
use crate::span::{LineIndex, Span};
use crate::syntax::vocabulary::{doc, words, Place};
use crate::syntax::{self, ast};
use index::{Context, DefKind, Index};
use lsp_server::{Connection, ErrorCode, Message, Notification, Request, Response};
use lsp_types as lt;
use serde_json::Value as Json;
use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Quiet time after an edit before the document is checked again.
pub const DEBOUNCE: Duration = Duration::from_millis(200);
/// While edits keep coming, the longest a document waits for a check after its first
/// unchecked edit.
pub const MAX_DELAY: Duration = Duration::from_millis(600);

/// Serve on stdin/stdout until `exit`: `Ok(true)` after `shutdown` then `exit`, `Ok(false)`
/// when `exit` came without `shutdown` (the protocol then asks for exit code 1).
pub fn serve_stdio() -> Result<bool, String> {
    let (connection, writer) = stdio();
    let result = serve(&connection);
    drop(connection);
    // Let the writer flush what was queued (the reader blocks on stdin; it ends with us).
    let _ = writer.join();
    result
}

/// Like `lsp_server::Connection::stdio`, but a malformed message is skipped, not fatal.
fn stdio() -> (Connection, std::thread::JoinHandle<()>) {
    let (to_writer, from_server) = crossbeam_channel::unbounded::<Message>();
    let (to_server, from_reader) = crossbeam_channel::unbounded::<Message>();
    let writer = std::thread::spawn(move || {
        let mut out = std::io::stdout().lock();
        for msg in from_server {
            if msg.write(&mut out).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        let mut input = framing::Reader::new(std::io::stdin().lock());
        loop {
            match input.read_frame() {
                Ok(framing::Frame::Message(body)) => match serde_json::from_slice::<Message>(&body)
                {
                    Ok(msg) => {
                        if to_server.send(msg).is_err() {
                            break;
                        }
                    }
                    Err(e) => eprintln!("calib lsp: skipped a message that is no JSON-RPC: {e}"),
                },
                Ok(framing::Frame::Skipped(why)) => {
                    eprintln!("calib lsp: skipped a badly framed message: {why}");
                }
                Ok(framing::Frame::End) => break,
                Err(e) => {
                    eprintln!("calib lsp: cannot read stdin: {e}");
                    break;
                }
            }
        }
    });
    (
        Connection {
            sender: to_writer,
            receiver: from_reader,
        },
        writer,
    )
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

struct Doc {
    text: String,
    version: Option<i32>,
    /// The document's file, when it is one: the spec's files are resolved beside it.
    path: Option<PathBuf>,
    /// When to check it next.
    due: Option<Instant>,
    /// The first edit not yet checked.
    dirty_since: Option<Instant>,
}

#[derive(Default)]
struct Server {
    docs: HashMap<String, Doc>,
    shutdown: bool,
}

fn serve(conn: &Connection) -> Result<bool, String> {
    let caps = serde_json::to_value(capabilities()).map_err(|e| e.to_string())?;
    let init = serde_json::json!({
        "capabilities": caps,
        "serverInfo": { "name": "calib", "version": env!("CARGO_PKG_VERSION") },
    });
    let (id, _) = conn.initialize_start().map_err(|e| e.to_string())?;
    conn.initialize_finish(id, init)
        .map_err(|e| e.to_string())?;
    let mut server = Server::default();
    loop {
        let now = Instant::now();
        let next = server.docs.values().filter_map(|d| d.due).min();
        let wait = next.map_or(Duration::from_secs(3600), |t| {
            t.saturating_duration_since(now)
        });
        let msg = match conn.receiver.recv_timeout(wait) {
            Ok(m) => m,
            Err(e) if e.is_timeout() => {
                server.check_due(conn);
                continue;
            }
            Err(_) => return Err("the client closed the connection without `exit`".into()),
        };
        match msg {
            Message::Request(req) => {
                let id = req.id.clone();
                let resp = if req.method == "shutdown" {
                    server.shutdown = true;
                    Response::new_ok(id, Json::Null)
                } else if server.shutdown {
                    Response::new_err(
                        id,
                        ErrorCode::InvalidRequest as i32,
                        "the server is shutting down".into(),
                    )
                } else {
                    match guarded(|| server.request(req)) {
                        Ok(Ok(v)) => Response::new_ok(id, v),
                        Ok(Err((code, m))) => Response::new_err(id, code as i32, m),
                        Err(m) => Response::new_err(id, ErrorCode::InternalError as i32, m),
                    }
                };
                send(conn, resp.into());
            }
            Message::Notification(n) if n.method == "exit" => {
                return Ok(server.shutdown);
            }
            Message::Notification(n) => {
                let method = n.method.clone();
                if let Err(m) = guarded(|| server.notification(conn, n)) {
                    eprintln!("calib lsp: {method}: {m}");
                }
            }
            Message::Response(_) => {}
        }
    }
}

/// Runs a handler; a panic becomes an error message and the server goes on.
fn guarded<R>(f: impl FnOnce() -> R) -> Result<R, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let what = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        format!("internal error (a handler panicked: {what})")
    })
}

fn send(conn: &Connection, msg: Message) {
    if conn.sender.send(msg).is_err() {
        eprintln!("calib lsp: the writer has stopped");
    }
}

type Answer = Result<Json, (ErrorCode, String)>;

fn params<P: serde::de::DeserializeOwned>(v: Json) -> Result<P, (ErrorCode, String)> {
    serde_json::from_value(v).map_err(|e| (ErrorCode::InvalidParams, e.to_string()))
}

fn to_json(v: impl serde::Serialize) -> Answer {
    serde_json::to_value(v).map_err(|e| (ErrorCode::InternalError, e.to_string()))
}

/// The local path of a `file:` URI (percent-decoded).
fn uri_path(uri: &str) -> Option<PathBuf> {
    let rest = uri.strip_prefix("file://")?;
    let path = rest.find('/').map(|i| &rest[i..])?;
    let bytes = path.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = |b: u8| (b as char).to_digit(16);
        match (
            bytes[i],
            bytes.get(i + 1).and_then(|&b| hex(b)),
            bytes.get(i + 2).and_then(|&b| hex(b)),
        ) {
            (b'%', Some(h), Some(l)) => {
                out.push((h * 16 + l) as u8);
                i += 3;
            }
            (b, ..) => {
                out.push(b);
                i += 1;
            }
        }
    }
    let path = String::from_utf8(out).ok()?;
    // `file:///C:/x` on Windows.
    let path = match path.as_bytes() {
        [b'/', d, b':', ..] if d.is_ascii_alphabetic() && cfg!(windows) => path[1..].to_string(),
        _ => path,
    };
    Some(PathBuf::from(path))
}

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

fn position(lines: &LineIndex, offset: usize) -> lt::Position {
    let p = lines.position(offset);
    lt::Position::new((p.line - 1) as u32, p.utf16_column as u32)
}

fn range(lines: &LineIndex, span: Span) -> lt::Range {
    lt::Range::new(position(lines, span.start), position(lines, span.end))
}

impl Server {
    fn doc(&self, uri: &lt::Uri) -> Result<&Doc, (ErrorCode, String)> {
        self.docs.get(uri.as_str()).ok_or((
            ErrorCode::InvalidParams,
            format!("{} is not open", uri.as_str()),
        ))
    }

    fn check_due(&mut self, conn: &Connection) {
        let now = Instant::now();
        let due: Vec<String> = self
            .docs
            .iter()
            .filter(|(_, d)| d.due.is_some_and(|t| t <= now))
            .map(|(u, _)| u.clone())
            .collect();
        for uri in due {
            let published = guarded(|| self.publish(conn, &uri));
            if let Some(d) = self.docs.get_mut(&uri) {
                d.due = None;
                d.dirty_since = None;
            }
            if let Err(m) = published {
                eprintln!("calib lsp: checking {uri}: {m}");
            }
        }
    }

    fn publish(&self, conn: &Connection, uri: &str) {
        let Some(doc) = self.docs.get(uri) else {
            return;
        };
        let diagnostics = match &doc.path {
            Some(p) => diagnostics(&doc.text, &DiskFiles::beside(p)),
            None => diagnostics(&doc.text, &NoFiles),
        };
        publish(conn, uri, diagnostics, doc.version);
    }

    fn notification(&mut self, conn: &Connection, n: Notification) {
        match n.method.as_str() {
            "textDocument/didOpen" => {
                let Ok(p) = params::<lt::DidOpenTextDocumentParams>(n.params) else {
                    return eprintln!("calib lsp: didOpen: bad parameters");
                };
                let uri = p.text_document.uri.as_str().to_string();
                self.docs.insert(
                    uri.clone(),
                    Doc {
                        text: p.text_document.text,
                        version: Some(p.text_document.version),
                        path: uri_path(&uri),
                        due: None,
                        dirty_since: None,
                    },
                );
                self.publish(conn, &uri);
            }
            "textDocument/didChange" => {
                let Ok(p) = params::<lt::DidChangeTextDocumentParams>(n.params) else {
                    return eprintln!("calib lsp: didChange: bad parameters");
                };
                let Some(doc) = self.docs.get_mut(p.text_document.uri.as_str()) else {
                    return;
                };
                // Full sync: the last change holds the whole text.
                if let Some(change) = p.content_changes.into_iter().last() {
                    doc.text = change.text;
                }
                doc.version = Some(p.text_document.version);
                let now = Instant::now();
                let first = *doc.dirty_since.get_or_insert(now);
                doc.due = Some((now + DEBOUNCE).min(first + MAX_DELAY));
            }
            "textDocument/didClose" => {
                let Ok(p) = params::<lt::DidCloseTextDocumentParams>(n.params) else {
                    return;
                };
                let uri = p.text_document.uri.as_str().to_string();
                self.docs.remove(&uri);
                publish(conn, &uri, Vec::new(), None);
            }
            _ => {}
        }
    }

    fn request(&self, req: Request) -> Answer {
        match req.method.as_str() {
            "textDocument/hover" => {
                let p: lt::HoverParams = params(req.params)?;
                let tp = p.text_document_position_params;
                to_json(self.hover(self.doc(&tp.text_document.uri)?, tp.position))
            }
            "textDocument/definition" => {
                let p: lt::GotoDefinitionParams = params(req.params)?;
                let tp = p.text_document_position_params;
                let doc = self.doc(&tp.text_document.uri)?;
                let a = Analysis::new(&doc.text);
                let def = a.index.def_at(a.offset(tp.position));
                to_json(def.map(|d| {
                    lt::Location::new(
                        tp.text_document.uri.clone(),
                        range(&a.lines, a.index.defs[d].name_span),
                    )
                }))
            }
            "textDocument/references" => {
                let p: lt::ReferenceParams = params(req.params)?;
                let tp = p.text_document_position;
                let doc = self.doc(&tp.text_document.uri)?;
                let a = Analysis::new(&doc.text);
                let Some(def) = a.index.def_at(a.offset(tp.position)) else {
                    return Ok(Json::Null);
                };
                let mut spans: Vec<Span> = a.index.uses(def).map(|r| r.span).collect();
                if p.context.include_declaration {
                    spans.insert(0, a.index.defs[def].name_span);
                }
                let uri = &tp.text_document.uri;
                to_json(
                    spans
                        .into_iter()
                        .map(|s| lt::Location::new(uri.clone(), range(&a.lines, s)))
                        .collect::<Vec<_>>(),
                )
            }
            "textDocument/completion" => {
                let p: lt::CompletionParams = params(req.params)?;
                let tp = p.text_document_position;
                to_json(completion(
                    &self.doc(&tp.text_document.uri)?.text,
                    tp.position,
                ))
            }
            "textDocument/documentSymbol" => {
                let p: lt::DocumentSymbolParams = params(req.params)?;
                to_json(symbols(&self.doc(&p.text_document.uri)?.text))
            }
            "textDocument/formatting" => {
                let p: lt::DocumentFormattingParams = params(req.params)?;
                let doc = self.doc(&p.text_document.uri)?;
                match syntax::format::format(&doc.text) {
                    Ok(f) if f == doc.text => to_json(Vec::<lt::TextEdit>::new()),
                    Ok(f) => {
                        let lines = LineIndex::new(&doc.text);
                        let all = range(&lines, Span::new(0, doc.text.len()));
                        to_json(vec![lt::TextEdit::new(all, f)])
                    }
                    // A spec with syntax errors is left as it is; the diagnostics say why.
                    Err(syntax::format::FormatError::Syntax(_)) => Ok(Json::Null),
                    Err(e) => Err((ErrorCode::InternalError, e.to_string())),
                }
            }
            m => Err((ErrorCode::MethodNotFound, format!("unknown method `{m}`"))),
        }
    }

    fn hover(&self, doc: &Doc, pos: lt::Position) -> Option<lt::Hover> {
        let a = Analysis::new(&doc.text);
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
            let (span, word) = index::word_at(&doc.text, offset)?;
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
}

fn publish(conn: &Connection, uri: &str, diagnostics: Vec<lt::Diagnostic>, version: Option<i32>) {
    let Ok(uri) = uri.parse::<lt::Uri>() else {
        return;
    };
    let p = lt::PublishDiagnosticsParams {
        uri,
        diagnostics,
        version,
    };
    send(
        conn,
        Notification::new("textDocument/publishDiagnostics".into(), p).into(),
    );
}

/// A document's syntax tree, name index and line index.
struct Analysis<'a> {
    text: &'a str,
    file: ast::File,
    index: Index,
    lines: LineIndex<'a>,
}

impl<'a> Analysis<'a> {
    fn new(text: &'a str) -> Self {
        let (file, _) = syntax::parse(text);
        let index = Index::new(&file);
        Analysis {
            text,
            file,
            index,
            lines: LineIndex::new(text),
        }
    }

    fn offset(&self, p: lt::Position) -> usize {
        self.lines
            .offset_utf16(p.line as usize, p.character as usize)
    }

    fn line(&self, offset: usize) -> usize {
        self.lines.position(offset).line
    }

    /// Markdown for a defined name: what it is, its first line, and where it is used.
    fn describe(&self, d: usize) -> String {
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

fn completion(text: &str, pos: lt::Position) -> Vec<lt::CompletionItem> {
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
        Context::Item => syntax::ITEM_KEYWORDS.iter().map(keyword).collect(),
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
fn symbols(text: &str) -> Vec<lt::DocumentSymbol> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
