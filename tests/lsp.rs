//! `calib lsp` driven over pipes with real JSON-RPC framing (`Content-Length` headers), as an
//! editor drives it. Every read is bounded by a timeout, so a hung server fails the test
//! instead of hanging CI.

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

/// Upper bound on any single wait for the server.
const TIMEOUT: Duration = Duration::from_secs(10);

struct Client {
    child: Child,
    stdin: ChildStdin,
    from_server: Receiver<Value>,
    next_id: i64,
}

impl Client {
    fn start() -> Client {
        let mut child = Command::new(env!("CARGO_BIN_EXE_calib"))
            .arg("lsp")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("calib lsp starts");
        let stdin = child.stdin.take().expect("stdin");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(stdout);
            loop {
                let mut len = None;
                loop {
                    let mut line = String::new();
                    if r.read_line(&mut line).unwrap_or(0) == 0 {
                        return;
                    }
                    let line = line.trim_end();
                    if line.is_empty() {
                        break;
                    }
                    if let Some(v) = line.strip_prefix("Content-Length: ") {
                        len = v.parse::<usize>().ok();
                    }
                }
                let Some(len) = len else { return };
                let mut body = vec![0; len];
                if r.read_exact(&mut body).is_err() {
                    return;
                }
                let Ok(v) = serde_json::from_slice::<Value>(&body) else {
                    return;
                };
                if tx.send(v).is_err() {
                    return;
                }
            }
        });
        Client {
            child,
            stdin,
            from_server: rx,
            next_id: 1,
        }
    }

    fn send_raw(&mut self, body: &str) {
        write!(self.stdin, "Content-Length: {}\r\n\r\n{body}", body.len()).expect("write");
        self.stdin.flush().expect("flush");
    }

    fn notify(&mut self, method: &str, params: Value) {
        let msg = json!({"jsonrpc": "2.0", "method": method, "params": params});
        self.send_raw(&msg.to_string());
    }

    /// The next message from the server that satisfies `pred` (others are dropped).
    fn wait_for(&self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.from_server.recv_timeout(left) {
                Ok(v) if pred(&v) => return v,
                Ok(_) => {}
                Err(_) => panic!("no {what} from the server within {TIMEOUT:?}"),
            }
        }
    }

    /// Sends a request and waits for its response.
    fn request(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({"jsonrpc": "2.0", "id": id, "method": method, "params": params});
        self.send_raw(&msg.to_string());
        self.wait_for(&format!("response to {method}"), |v| {
            v["id"] == json!(id) && v.get("method").is_none()
        })
    }

    /// The server's exit code, waiting at most [`TIMEOUT`].
    fn exit_code(&mut self) -> Option<i32> {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(st) = self.child.try_wait().expect("wait") {
                return st.code();
            }
            assert!(Instant::now() < deadline, "the server did not exit");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn diagnostics(&self, uri: &str, version: i64) -> Vec<Value> {
        let v = self.wait_for("publishDiagnostics", |v| {
            v["method"] == "textDocument/publishDiagnostics"
                && v["params"]["uri"] == uri
                && v["params"]["version"] == json!(version)
        });
        v["params"]["diagnostics"]
            .as_array()
            .cloned()
            .expect("an array")
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spec_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sugarcane_stl.calib")
}

fn file_uri(p: &Path) -> String {
    let s = p.to_string_lossy().replace('\\', "/").replace(' ', "%20");
    if s.starts_with('/') {
        format!("file://{s}")
    } else {
        format!("file:///{s}")
    }
}

/// Line (0-based) and UTF-16 column of the `nth` occurrence of `needle`.
fn pos(text: &str, needle: &str, nth: usize) -> (u64, u64) {
    let at = text
        .match_indices(needle)
        .nth(nth)
        .map(|(i, _)| i)
        .unwrap_or_else(|| panic!("`{needle}` in the text"));
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line = text[..at].matches('\n').count() as u64;
    (line, text[line_start..at].encode_utf16().count() as u64)
}

fn at(uri: &str, (line, character): (u64, u64)) -> Value {
    json!({"textDocument": {"uri": uri}, "position": {"line": line, "character": character}})
}

#[test]
fn an_editor_session_over_stdio() {
    let good = std::fs::read_to_string(spec_path()).expect("the spec");
    // A misspelt material in a particle line.
    let needle = "material tail_stem  shape";
    assert!(good.contains(needle));
    let bad = good.replacen(needle, "material tail_stme  shape", 1);
    let uri = file_uri(&spec_path());

    let mut c = Client::start();
    let init = c.request(
        "initialize",
        json!({"processId": null, "rootUri": null, "capabilities": {}}),
    );
    let caps = &init["result"]["capabilities"];
    assert_eq!(caps["hoverProvider"], json!(true), "{init}");
    assert_eq!(caps["textDocumentSync"], json!(1), "full sync");
    c.notify("initialized", json!({}));

    // Open with an error: a diagnostic on that line, at the misspelt name.
    c.notify(
        "textDocument/didOpen",
        json!({"textDocument": {"uri": uri, "languageId": "calib", "version": 1, "text": bad}}),
    );
    let diags = c.diagnostics(&uri, 1);
    assert_eq!(diags.len(), 1, "{diags:?}");
    let (line, col) = pos(&bad, "tail_stme", 0);
    assert_eq!(
        diags[0]["range"]["start"],
        json!({"line": line, "character": col})
    );
    assert_eq!(diags[0]["code"], "E0101");
    assert!(diags[0]["message"]
        .as_str()
        .unwrap_or("")
        .contains("tail_stem"));

    // Fixed: an empty set. Two quick edits are checked once, at the last version.
    let change = |c: &mut Client, version: i64, text: &str| {
        c.notify(
            "textDocument/didChange",
            json!({"textDocument": {"uri": uri, "version": version},
                   "contentChanges": [{"text": text}]}),
        );
    };
    change(&mut c, 2, &bad);
    change(&mut c, 3, &good);
    let v = c.wait_for("publishDiagnostics", |v| {
        v["method"] == "textDocument/publishDiagnostics"
    });
    assert_eq!(v["params"]["version"], json!(3), "debounced: {v}");
    assert_eq!(v["params"]["diagnostics"], json!([]));

    // The issue's bound: the diagnostic appears within a second of the edit.
    let t = Instant::now();
    change(&mut c, 4, &bad);
    let diags = c.diagnostics(&uri, 4);
    let latency = t.elapsed();
    eprintln!("didChange -> publishDiagnostics: {latency:?}");
    assert!(latency < Duration::from_secs(1), "{latency:?}");
    assert_eq!(diags[0]["range"]["start"]["line"], json!(line));
    change(&mut c, 5, &good);
    assert_eq!(c.diagnostics(&uri, 5), Vec::<Value>::new());

    // Typing without pause (an edit every 100 ms): diagnostics still come within a second.
    let t = Instant::now();
    let mut version = 6;
    let first = loop {
        change(&mut c, version, &bad);
        version += 1;
        if let Ok(v) = c.from_server.recv_timeout(Duration::from_millis(100)) {
            break v;
        }
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "no diagnostics while typing"
        );
    };
    assert_eq!(
        first["method"], "textDocument/publishDiagnostics",
        "{first}"
    );
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    change(&mut c, version, &good);
    assert_eq!(c.diagnostics(&uri, version), Vec::<Value>::new());

    // Hover: a parameter's label, range and uses; a quantity in SI; a keyword.
    let h = c.request("textDocument/hover", at(&uri, pos(&good, "x1 ", 1)));
    let text = h["result"]["contents"]["value"]
        .as_str()
        .unwrap_or("")
        .to_string();
    assert!(text.contains("tail stem-dust static friction"), "{text}");
    assert!(text.contains("range 0.3 .. 0.7"), "{text}");
    assert!(text.contains("(static_friction)"), "{text}");
    let h = c.request("textDocument/hover", at(&uri, pos(&good, "79 GPa", 0)));
    let text = h["result"]["contents"]["value"]
        .as_str()
        .unwrap_or("")
        .to_string();
    assert!(text.contains("7.9e10 kg·m^-1·s^-2"), "{text}");
    let h = c.request(
        "textDocument/hover",
        at(&uri, pos(&good, "measure funnel", 0)),
    );
    let text = h["result"]["contents"]["value"]
        .as_str()
        .unwrap_or("")
        .to_string();
    assert!(text.contains("what the real test measured"), "{text}");

    // Definition of `x12` (used in an interaction) is its parameter line.
    let d = c.request("textDocument/definition", at(&uri, pos(&good, "x12", 1)));
    assert_eq!(d["result"]["uri"], json!(uri));
    assert_eq!(
        d["result"]["range"]["start"],
        json!({"line": pos(&good, "x12", 0).0, "character": pos(&good, "x12", 0).1})
    );
    // References of the material `dust`: its definition and every use.
    let (l, ch) = pos(&good, "material dust ", 0);
    let r = c.request(
        "textDocument/references",
        json!({"textDocument": {"uri": uri},
               "position": {"line": l, "character": ch + "material d".len() as u64},
               "context": {"includeDeclaration": true}}),
    );
    let refs = r["result"].as_array().cloned().unwrap_or_default();
    // Defined once; used by `grain` and by four interactions (`dust ~ dust` twice).
    assert_eq!(refs.len(), 1 + 1 + 5, "{r}");

    // Completion: materials after `material `, units after a number, keywords at the top.
    let (l, ch) = pos(&good, "material dust       shape", 0);
    let cm = c.request(
        "textDocument/completion",
        at(&uri, (l, ch + "material ".len() as u64)),
    );
    let labels: Vec<String> = cm["result"]
        .as_array()
        .cloned()
        .unwrap_or_default()
        .iter()
        .filter_map(|i| i["label"].as_str().map(str::to_string))
        .collect();
    for want in ["tail_stem", "dust", "x1", "funnel.stacking_angle"] {
        assert!(labels.iter().any(|l| l == want), "{want} in {labels:?}");
    }
    let (l, ch) = pos(&good, "600 kg/m3", 0);
    let cm = c.request(
        "textDocument/completion",
        at(&uri, (l, ch + "600 ".len() as u64)),
    );
    assert!(cm["result"].to_string().contains("\"kg/m3\""), "{cm}");

    // Outline and formatting.
    let s = c.request(
        "textDocument/documentSymbol",
        json!({"textDocument": {"uri": uri}}),
    );
    let test = s["result"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s["name"] == "funnel").cloned())
        .expect("the test in the outline");
    assert!(
        test["children"].to_string().contains("stacking_angle"),
        "{test}"
    );
    let f = c.request(
        "textDocument/formatting",
        json!({"textDocument": {"uri": uri}, "options": {"tabSize": 2, "insertSpaces": true}}),
    );
    assert!(f["result"].is_array(), "{f}");

    // Malformed input and bad requests are answered or skipped; the server stays up.
    c.send_raw("{this is not json");
    c.send_raw(r#"{"jsonrpc": "2.0", "no": "method"}"#);
    let e = c.request("textDocument/hover", json!({"textDocument": 5}));
    assert_eq!(e["error"]["code"], json!(-32602), "{e}");
    let e = c.request("calib/nonsense", json!({}));
    assert_eq!(e["error"]["code"], json!(-32601), "{e}");
    let h = c.request("textDocument/hover", at(&uri, pos(&good, "x1 ", 1)));
    assert!(h["result"]["contents"]["value"].is_string(), "{h}");

    // Shutdown, exit, exit code 0.
    let s = c.request("shutdown", Value::Null);
    assert_eq!(s["result"], Value::Null, "{s}");
    assert!(s.get("error").is_none(), "{s}");
    c.notify("exit", Value::Null);
    assert_eq!(c.exit_code(), Some(0));
}

#[test]
fn exit_without_shutdown_exits_with_1() {
    let mut c = Client::start();
    c.request("initialize", json!({"processId": null, "capabilities": {}}));
    c.notify("initialized", json!({}));
    c.notify("exit", Value::Null);
    assert_eq!(c.exit_code(), Some(1));
}

/// Files a spec names resolve beside the document, and the diagnostics are the CLI's: a UI
/// case that reads a CSV (`tests/ui/files/bad_column.csv`) is reported exactly as
/// `calib check` reports it, on the same lines.
#[test]
fn diagnostics_are_the_checks_with_files_beside_the_document() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ui/measure_csv_bad_column.calib");
    let text = std::fs::read_to_string(&path).expect("the UI case");
    let (_, expected) = calib::check::check(&text, &calib::cli::check::DiskFiles::beside(&path));
    let expected = expected.into_sorted();
    assert!(
        expected.iter().any(|d| d.message.contains("fill_mas")),
        "the check read the CSV"
    );
    let uri = file_uri(&path);
    let mut c = Client::start();
    c.request("initialize", json!({"processId": null, "capabilities": {}}));
    c.notify("initialized", json!({}));
    c.notify(
        "textDocument/didOpen",
        json!({"textDocument": {"uri": uri, "languageId": "calib", "version": 1, "text": text}}),
    );
    let got = c.diagnostics(&uri, 1);
    assert_eq!(got.len(), expected.len(), "{got:?}");
    let lines = calib::span::LineIndex::new(&text);
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g["code"], e.code.as_str());
        assert!(
            g["message"].as_str().unwrap_or("").starts_with(&e.message),
            "{g}"
        );
        let p = lines.position(e.span().start);
        assert_eq!(
            g["range"]["start"],
            json!({"line": p.line - 1, "character": p.utf16_column})
        );
    }
    c.request("shutdown", Value::Null);
    c.notify("exit", Value::Null);
    assert_eq!(c.exit_code(), Some(0));
}
