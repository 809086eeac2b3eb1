//! The loop and the dispatch: open documents, requests answered by typed handlers (the
//! `lsp_types` request and notification traits name each method and its parameters), a
//! document checked once its edits have settled ([`super::DEBOUNCE`], [`super::MAX_DELAY`]).

use super::diagnostics::{diagnostics, publish};
use super::{capabilities, completion, formatting, hover, navigation, symbols};
use super::{DEBOUNCE, MAX_DELAY};
use crate::check::NoFiles;
use crate::disk::DiskFiles;
use lsp_server::{Connection, ErrorCode, Message, Notification, Request, Response};
use lsp_types as lt;
use lsp_types::notification::{self as note, Notification as _};
use lsp_types::request::{self as req, Request as _};
use serde_json::Value as Json;
use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::time::{Duration, Instant};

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

/// Why a request has no answer: the protocol's error code and a message.
type Failure = (ErrorCode, String);
type Answer = Result<Json, Failure>;

pub(super) fn serve(conn: &Connection) -> Result<bool, String> {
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
            Message::Request(r) => {
                let id = r.id.clone();
                let resp = if r.method == req::Shutdown::METHOD {
                    server.shutdown = true;
                    Response::new_ok(id, Json::Null)
                } else if server.shutdown {
                    Response::new_err(
                        id,
                        ErrorCode::InvalidRequest as i32,
                        "the server is shutting down".into(),
                    )
                } else {
                    match guarded(|| server.request(r)) {
                        Ok(Ok(v)) => Response::new_ok(id, v),
                        Ok(Err((code, m))) => Response::new_err(id, code as i32, m),
                        Err(m) => Response::new_err(id, ErrorCode::InternalError as i32, m),
                    }
                };
                send(conn, resp.into());
            }
            Message::Notification(n) if n.method == note::Exit::METHOD => {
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
pub(super) fn guarded<R>(f: impl FnOnce() -> R) -> Result<R, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let what = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        format!("internal error (a handler panicked: {what})")
    })
}

pub(super) fn send(conn: &Connection, msg: Message) {
    if conn.sender.send(msg).is_err() {
        eprintln!("calib lsp: the writer has stopped");
    }
}

fn params<P: serde::de::DeserializeOwned>(v: Json) -> Result<P, Failure> {
    serde_json::from_value(v).map_err(|e| (ErrorCode::InvalidParams, e.to_string()))
}

/// One request, answered by the handler of its method ([`Dispatch::on`]).
struct Dispatch<'s> {
    server: &'s Server,
    req: Option<Request>,
    answer: Option<Answer>,
}

impl Dispatch<'_> {
    /// Answer with `handler` when the request is `R`: its parameters decoded as `R`'s,
    /// its result encoded as `R`'s.
    fn on<R: req::Request>(
        mut self,
        handler: impl FnOnce(&Server, R::Params) -> Result<R::Result, Failure>,
    ) -> Self {
        match self.req.take() {
            Some(r) if r.method == R::METHOD => {
                let server = self.server;
                self.answer = Some(params(r.params).and_then(|p| handler(server, p)).and_then(
                    |v| {
                        serde_json::to_value(v)
                            .map_err(|e| (ErrorCode::InternalError, e.to_string()))
                    },
                ));
            }
            other => self.req = other,
        }
        self
    }

    fn finish(self) -> Answer {
        match (self.answer, self.req) {
            (Some(a), _) => a,
            (None, Some(r)) => Err((
                ErrorCode::MethodNotFound,
                format!("unknown method `{}`", r.method),
            )),
            (None, None) => Err((ErrorCode::InternalError, "no request".into())),
        }
    }
}

/// Decode a notification's parameters as `N`'s, when it is `N`.
fn cast<N: note::Notification>(n: &Notification) -> Option<Result<N::Params, String>> {
    (n.method == N::METHOD)
        .then(|| serde_json::from_value(n.params.clone()).map_err(|_| "bad parameters".to_string()))
}

/// The local path of a `file:` URI (percent-decoded).
pub(super) fn uri_path(uri: &str) -> Option<PathBuf> {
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

impl Server {
    fn doc(&self, uri: &lt::Uri) -> Result<&Doc, Failure> {
        self.docs.get(uri.as_str()).ok_or((
            ErrorCode::InvalidParams,
            format!("{} is not open", uri.as_str()),
        ))
    }

    fn text(&self, uri: &lt::Uri) -> Result<&str, Failure> {
        self.doc(uri).map(|d| d.text.as_str())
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
        if let Some(p) = cast::<note::DidOpenTextDocument>(&n) {
            let Ok(p) = p else {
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
        } else if let Some(p) = cast::<note::DidChangeTextDocument>(&n) {
            let Ok(p) = p else {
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
        } else if let Some(Ok(p)) = cast::<note::DidCloseTextDocument>(&n) {
            let uri = p.text_document.uri.as_str().to_string();
            self.docs.remove(&uri);
            publish(conn, &uri, Vec::new(), None);
        }
    }

    fn request(&self, r: Request) -> Answer {
        Dispatch {
            server: self,
            req: Some(r),
            answer: None,
        }
        .on::<req::HoverRequest>(|s, p| {
            let tp = p.text_document_position_params;
            Ok(hover::hover(s.text(&tp.text_document.uri)?, tp.position))
        })
        .on::<req::GotoDefinition>(|s, p| {
            let tp = p.text_document_position_params;
            let uri = &tp.text_document.uri;
            Ok(navigation::definition(s.text(uri)?, uri, tp.position)
                .map(lt::GotoDefinitionResponse::Scalar))
        })
        .on::<req::References>(|s, p| {
            let tp = p.text_document_position;
            let uri = &tp.text_document.uri;
            let declaration = p.context.include_declaration;
            Ok(navigation::references(
                s.text(uri)?,
                uri,
                tp.position,
                declaration,
            ))
        })
        .on::<req::Completion>(|s, p| {
            let tp = p.text_document_position;
            Ok(Some(lt::CompletionResponse::Array(completion::completion(
                s.text(&tp.text_document.uri)?,
                tp.position,
            ))))
        })
        .on::<req::DocumentSymbolRequest>(|s, p| {
            Ok(Some(lt::DocumentSymbolResponse::Nested(symbols::symbols(
                s.text(&p.text_document.uri)?,
            ))))
        })
        .on::<req::Formatting>(|s, p| {
            formatting::formatting(s.text(&p.text_document.uri)?)
                .map_err(|e| (ErrorCode::InternalError, e))
        })
        .finish()
    }
}
