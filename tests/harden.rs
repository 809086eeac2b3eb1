//! Issue 16: inputs that crashed or hung calib, a store that trusted tampered records, fit
//! inputs accepted silently. Each case drives the built binary (or the library) as a user
//! would.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_calib")
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("calib-harden-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp");
    d
}

/// `calib ARGS` in the crate root: exit code, stdout, stderr.
fn calib(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin())
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("calib runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

// ---- 1. deep nesting

#[test]
fn a_hundred_thousand_nested_brackets_give_a_diagnostic_in_check_and_fmt() {
    let dir = tmpdir("deep");
    let path = dir.join("deep.calib");
    let text = format!("study \"x\" {{ seed {} }}\n", "[".repeat(100_000));
    std::fs::write(&path, &text).expect("write");
    let p = path.to_str().expect("path");
    let (rc, out, _) = calib(&["check", "--format", "short", p]);
    assert_eq!(rc, 1, "an error, not a crash: {out}");
    assert!(
        out.contains("error[E0003]: brackets nested more than 256 deep"),
        "{out}"
    );
    let (rc, _, err) = calib(&["fmt", "--check", p]);
    assert_eq!(rc, 1, "fmt refuses, does not crash: {err}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 2. LSP framing

struct Lsp {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    from: std::sync::mpsc::Receiver<serde_json::Value>,
}

impl Lsp {
    fn start() -> Lsp {
        let mut child = Command::new(bin())
            .arg("lsp")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("calib lsp");
        let stdin = child.stdin.take().expect("stdin");
        let mut stdout = child.stdout.take().expect("stdout");
        let (tx, from) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            // The server's own framing is well-formed: a plain reader will do.
            let mut buf = Vec::new();
            let mut chunk = [0u8; 4096];
            loop {
                while let Some(h) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                    let head = String::from_utf8_lossy(&buf[..h]).to_string();
                    let len: usize = head
                        .trim()
                        .strip_prefix("Content-Length: ")
                        .and_then(|v| v.parse().ok())
                        .expect("length");
                    if buf.len() < h + 4 + len {
                        break;
                    }
                    let v = serde_json::from_slice(&buf[h + 4..h + 4 + len]).expect("json");
                    buf.drain(..h + 4 + len);
                    if tx.send(v).is_err() {
                        return;
                    }
                }
                match stdout.read(&mut chunk) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => buf.extend_from_slice(&chunk[..n]),
                }
            }
        });
        Lsp { child, stdin, from }
    }
    fn raw(&mut self, bytes: &[u8]) {
        self.stdin.write_all(bytes).expect("write");
        self.stdin.flush().expect("flush");
    }
    fn framed(body: &str) -> Vec<u8> {
        format!("Content-Length: {}\r\n\r\n{body}", body.len()).into_bytes()
    }
    /// Sends request `id` and waits (10 s at most) for its answer.
    fn answers(&mut self, id: i64, method: &str, params: serde_json::Value) -> bool {
        let msg =
            serde_json::json!({"jsonrpc": "2.0", "id": id, "method": method, "params": params});
        self.raw(&Lsp::framed(&msg.to_string()));
        let deadline = Instant::now() + Duration::from_secs(10);
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.from.recv_timeout(left) {
                Ok(v) if v["id"] == serde_json::json!(id) => return true,
                Ok(_) => {}
                Err(_) => return false,
            }
        }
        false
    }
}

impl Drop for Lsp {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// After each kind of bad framing the server still answers the next request.
#[test]
fn the_language_server_resynchronises_after_bad_framing() {
    let mut c = Lsp::start();
    assert!(c.answers(1, "initialize", serde_json::json!({"capabilities": {}})));
    c.raw(&Lsp::framed(
        r#"{"jsonrpc":"2.0","method":"initialized","params":{}}"#,
    ));
    let body = r#"{"jsonrpc":"2.0","id":99,"method":"shutdown"}"#;
    let bad: Vec<(&str, Vec<u8>)> = vec![
        (
            "a bad length",
            format!("Content-Length: x1\r\n\r\n{body}").into_bytes(),
        ),
        (
            "no length",
            format!("Content-Type: a\r\n\r\n{body}").into_bytes(),
        ),
        (
            "a short length",
            format!("Content-Length: 9\r\n\r\n{body}").into_bytes(),
        ),
        (
            "a long length",
            format!("Content-Length: {}\r\n\r\n{body}", body.len() + 30).into_bytes(),
        ),
        ("4 KB of noise", vec![b'#'; 4096]),
        (
            "an absurd length",
            b"Content-Length: 99999999999999\r\n\r\n".to_vec(),
        ),
    ];
    let uri = "file:///tmp/x.calib";
    for (k, (what, bytes)) in bad.into_iter().enumerate() {
        c.raw(&bytes);
        let asked = serde_json::json!({"textDocument": {"uri": uri}});
        assert!(
            c.answers(10 + k as i64, "textDocument/documentSymbol", asked),
            "no answer after {what}"
        );
    }
    // A deeply nested document is a diagnostic, not a dead server.
    let deep = format!("study \"x\" {{ seed {} }}", "[".repeat(100_000));
    let open = serde_json::json!({"jsonrpc": "2.0", "method": "textDocument/didOpen", "params": {
        "textDocument": {"uri": uri, "languageId": "calib", "version": 1, "text": deep}}});
    c.raw(&Lsp::framed(&open.to_string()));
    let asked = serde_json::json!({"textDocument": {"uri": uri}});
    assert!(c.answers(50, "textDocument/documentSymbol", asked));
    assert!(c.answers(51, "shutdown", serde_json::Value::Null));
}

// ---- 3. long lines: a megabyte on one line checks (the timing is in the report)

#[test]
fn a_megabyte_on_one_line_checks() {
    let quick = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/quickstart.calib"),
    )
    .expect("spec");
    let one: String = quick
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join(" ");
    let mut text = one.clone();
    let mut i = 0;
    while text.len() < 1 << 20 {
        text.push_str(&format!(" parameter p{i} \"p\" in 0.1 .. 0.5"));
        i += 1;
    }
    assert!(!text.contains('\n'));
    let (_, diags) = calib::check::check(&text, &calib::check::NoFiles);
    let diags = diags.into_sorted();
    // Every unused parameter is reported, at its column on line 1.
    let short = calib::diagnostics::render::to_short("", &text, &diags);
    assert!(short.lines().count() >= i, "{}", short.lines().count());
    let last = diags.last().expect("diagnostics");
    let col: usize = short
        .lines()
        .last()
        .and_then(|l| l.split(':').nth(2))
        .and_then(|c| c.parse().ok())
        .expect("a column");
    assert_eq!(col, text[..last.span().start].chars().count() + 1);
    let term = calib::diagnostics::render::to_terminal("x", &text, &diags[..20], false);
    assert!(
        term.lines().all(|l| l.chars().count() < 1000),
        "long lines cut in the excerpts"
    );
}

// ---- 4, 5, 9. the store and `calib run`

fn external_spec(dir: &Path, sleep: &str) -> PathBuf {
    let log = dir.join("calls.log");
    let spec = format!(
        r#"study "external" {{ seed 5 }}
material m {{ density 1000 kg/m3  poisson 0.3  shear_modulus 1 MPa }}
particle p {{ material m  shape sphere(diameter 1 mm) }}
contact hertz_mindlin
parameter a "a" in 0.2 .. 0.8
parameter b "b" in 0.2 .. 0.8
parameter c "c" in 0.2 .. 0.8
interaction m ~ m {{ restitution 0.5  static_friction a  rolling_friction 0 }}
interaction default {{ restitution 0.5  static_friction b }}
test t {{
  body floor plane() {{ material m }}
  factory f {{ region box(min (-1, -1, 1) mm, max (1, 1, 2) mm)  feed p(mass 1 g, rate 1 g/s) }}
  run {{ end 1 s }}
  response y = kinetic_energy()
  backend external(command "sleep {sleep}; echo {{a}} {{b}} {{c}} {{seed}} >> {log}; awk 'BEGIN {{ print \"{{\\\"y\\\": \" 1 + {{a}} + 2*{{b}}*{{b}} - {{c}} + 0.3*{{a}}*{{c}} \"}}\" }}'")
}}
measure t.y = 2.1 J
design {{
  surface box_behnken(centers 3)
  optimise target(t.y)
}}
"#,
        log = log.display()
    );
    let path = dir.join("external.calib");
    std::fs::write(&path, spec).expect("write spec");
    path
}

fn calls(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("calls.log"))
        .unwrap_or_default()
        .lines()
        .count()
}

fn run_spec(spec: &Path, out: &Path) -> std::process::Output {
    Command::new(bin())
        .arg("run")
        .arg(spec)
        .args(["--jobs", "2", "-q", "--out"])
        .arg(out)
        .output()
        .expect("calib run")
}

/// A record whose response was multiplied by 1.5 is detected, warned about and computed
/// again; the report is the one of the honest store.
#[test]
fn a_tampered_record_is_detected_and_recomputed() {
    let dir = tmpdir("tamper");
    let spec = external_spec(&dir, "0");
    assert!(run_spec(&spec, &dir.join("out1")).status.success());
    assert_eq!(calls(&dir), 15);
    let runs = dir.join(".calib/runs");
    let victim = std::fs::read_dir(&runs)
        .expect("runs")
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .expect("a record");
    let mut rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&victim).expect("read")).expect("json");
    let y = rec["outcome"]["responses"][0][1].as_f64().expect("y");
    rec["outcome"]["responses"][0][1] = serde_json::json!(y * 1.5);
    std::fs::write(&victim, rec.to_string()).expect("tamper");
    let again = run_spec(&spec, &dir.join("out2"));
    assert!(again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(err.contains("does not match its checksum"), "{err}");
    assert_eq!(calls(&dir), 16, "exactly the tampered run computed again");
    let r1 = std::fs::read_to_string(dir.join("out1/report.json")).expect("r1");
    let r2 = std::fs::read_to_string(dir.join("out2/report.json")).expect("r2");
    assert_eq!(r1, r2);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A campaign of slow runs (0.1 s each, one at a time) on `dir`'s store, once its first
/// run has begun: the spec and the process.
fn campaign_under_way(dir: &Path) -> (PathBuf, std::process::Child) {
    let spec = external_spec(dir, "0.1");
    let first = Command::new(bin())
        .arg("run")
        .arg(&spec)
        .args(["--jobs", "1", "-q", "--out"])
        .arg(dir.join("out1"))
        .spawn()
        .expect("first");
    let start = Instant::now();
    while calls(dir) < 1 && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    (spec, first)
}

/// Two campaigns at once on one store: the second refuses with a message, and no run is
/// computed twice.
#[test]
fn a_second_campaign_on_a_store_in_use_refuses() {
    let dir = tmpdir("lock");
    let (spec, mut first) = campaign_under_way(&dir);
    let second = run_spec(&spec, &dir.join("out2"));
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(
        err.contains("another campaign is running on the store"),
        "{err}"
    );
    assert!(first.wait().expect("first").success());
    assert_eq!(calls(&dir), 15, "each run computed once");
    // The lock of a finished (or killed) campaign does not block the next one.
    assert!(run_spec(&spec, &dir.join("out3")).status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `calib compare` takes the store's lock as `calib run` does: while a campaign runs on the
/// store, it refuses with the same message (exit 2) and computes nothing.
#[test]
fn compare_refuses_a_store_in_use() {
    let dir = tmpdir("compare-lock");
    let (spec, mut first) = campaign_under_way(&dir);
    let cmp = Command::new(bin())
        .arg("compare")
        .arg(&spec)
        .args([
            "--set", "a=0.5", "--set", "b=0.5", "--set", "c=0.5", "--out",
        ])
        .arg(dir.join("cmp"))
        .output()
        .expect("compare");
    let err = String::from_utf8_lossy(&cmp.stderr);
    assert_eq!(cmp.status.code(), Some(2), "{err}");
    assert!(
        err.contains("another campaign is running on the store"),
        "{err}"
    );
    assert!(first.wait().expect("first").success());
    assert_eq!(calls(&dir), 15, "compare computed nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `calib ARGS` with the store at `store` unwritable: as this user after `chmod a-w`, or,
/// for root (whom permission bits do not stop), as `nobody` through setpriv(1).
fn as_reader(store: &Path, args: &[&std::ffi::OsStr]) -> std::process::Output {
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if root {
        Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups", bin()])
            .args(args)
            .output()
            .expect("setpriv (util-linux) drops root for this test")
    } else {
        use std::os::unix::fs::PermissionsExt;
        for d in [store.join("runs"), store.to_path_buf()] {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o555)).expect("chmod");
        }
        let out = Command::new(bin()).args(args).output().expect("calib");
        for d in [store.to_path_buf(), store.join("runs")] {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        }
        out
    }
}

/// A read-only store (#16.9): a campaign it holds every run of runs from it with a note
/// and writes the same report; one it lacks a run of stops with the reason, no panic.
#[test]
fn a_read_only_store_serves_what_it_holds() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tmpdir("read-only");
    let spec = external_spec(&dir, "0");
    assert!(run_spec(&spec, &dir.join("out1")).status.success());
    // The out folders must take files whoever writes them.
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let store = dir.join(".calib");
    let args = |out: &str| -> Vec<std::ffi::OsString> {
        vec![
            "run".into(),
            spec.clone().into(),
            "-q".into(),
            "--out".into(),
            dir.join(out).into(),
        ]
    };
    let a = args("out2");
    let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
    let o = as_reader(&store, &refs);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("the store cannot be written"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("out1/report.json")).expect("r1"),
        std::fs::read_to_string(dir.join("out2/report.json")).expect("r2")
    );
    // A run it lacks: computed, then it cannot be kept: the campaign stops and says why.
    let victim = std::fs::read_dir(store.join("runs"))
        .expect("runs")
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "json"))
        .expect("a record");
    std::fs::remove_file(&victim).expect("remove a record");
    let a = args("out3");
    let refs: Vec<&std::ffi::OsStr> = a.iter().map(|s| s.as_os_str()).collect();
    let o = as_reader(&store, &refs);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot write") && err.contains("STOPPED EARLY"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Ctrl-C: the campaign says how many runs it kept; a rerun computes only the rest.
#[test]
fn an_interrupted_campaign_says_what_it_kept() {
    let dir = tmpdir("sigint");
    let spec = external_spec(&dir, "0.1");
    let child = Command::new(bin())
        .arg("run")
        .arg(&spec)
        .args(["--jobs", "1", "-q", "--out"])
        .arg(dir.join("out1"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let start = Instant::now();
    while calls(&dir) < 3 && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    let kept: usize = err
        .split("interrupted: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {err:?}"));
    let stored = std::fs::read_dir(dir.join(".calib/runs"))
        .expect("runs")
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .count();
    assert_eq!(kept, stored, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// An output folder that cannot be made is an error before any simulation.
#[test]
fn the_output_folder_is_checked_before_the_first_run() {
    let dir = tmpdir("out");
    let spec = external_spec(&dir, "0");
    let blocker = dir.join("a-file");
    std::fs::write(&blocker, "not a folder").expect("write");
    let out = run_spec(&spec, &blocker.join("out"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("checked before running anything"), "{err}");
    assert_eq!(calls(&dir), 0, "nothing simulated");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 7. a byte-order mark

#[test]
fn a_spec_with_a_byte_order_mark_checks_and_formats() {
    let quick = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/quickstart.calib"),
    )
    .expect("spec");
    let with_bom = format!("\u{feff}{quick}");
    let (spec, diags) = calib::check::check(&with_bom, &calib::check::NoFiles);
    let (_, plain) = calib::check::check(&quick, &calib::check::NoFiles);
    assert_eq!(spec.is_some(), !diags.has_errors());
    assert_eq!(diags.error_count(), plain.error_count(), "{diags:?}");
    let f = calib::syntax::format::format(&with_bom).expect("formats");
    assert!(!f.starts_with('\u{feff}'));
}

// ---- 8. `calib fit`

fn fit(csv: &str, args: &[&str]) -> (i32, String, String) {
    let dir = tmpdir(&format!("fit{}", csv.len()));
    let path = dir.join("runs.csv");
    std::fs::write(&path, csv).expect("csv");
    let mut all = vec!["fit", path.to_str().expect("path")];
    all.extend_from_slice(args);
    let r = calib(&all);
    let _ = std::fs::remove_dir_all(&dir);
    r
}

#[test]
fn fit_refuses_what_it_cannot_fit() {
    // 3 runs, a two-factor interaction model of 3 factors (6 terms + intercept).
    let (rc, _, err) = fit(
        "A,B,C,y\n-1,-1,1,1\n1,-1,-1,2\n-1,1,-1,3\n",
        &["-r", "y", "-f", "A,B,C", "-m", "2fi"],
    );
    assert_eq!(rc, 1, "{err}");
    assert!(
        err.contains("3 runs cannot fit the model's 7 coefficients"),
        "{err}"
    );
    let (rc, _, err) = fit("A,A,y\n1,2,3\n2,3,4\n3,4,6\n", &["-r", "y", "-f", "A"]);
    assert_eq!(rc, 1);
    assert!(err.contains("columns 1 and 2 are both named 'A'"), "{err}");
    let csv = "A,B,y\n-1,-1,1\n1,-1,2\n-1,1,3\n1,1,5\n0,0,2.5\n";
    let (rc, _, err) = fit(csv, &["-r", "y", "-f", "A,B,A"]);
    assert_eq!(rc, 1);
    assert!(err.contains("--factors names 'A' twice"), "{err}");
    let (rc, _, err) = fit(csv, &["-r", "y", "-f", "A,y"]);
    assert_eq!(rc, 1);
    assert!(err.contains("'y' is the response"), "{err}");
}

/// A model through every run: a note, and no missing-term candidate with an infinite F.
#[test]
fn an_exact_fit_lists_no_missing_terms() {
    let csv = "A,B,y\n-1,-1,1\n1,-1,3\n-1,1,5\n1,1,7\n0,0,4\n";
    let (rc, out, err) = fit(csv, &["-r", "y", "-f", "A,B", "--curvature", "off"]);
    assert_eq!(rc, 0, "{err}");
    assert!(!out.contains("Missing terms"), "{out}");
    assert!(!out.contains("e308"), "{out}");
    assert!(out.contains("goes through every run"), "{out}");
}

/// The study's Table 2 (a 20-run Plackett–Burman design of 13 factors plus a centre
/// point), fitted linearly: with nothing hidden, no candidate term is significant once
/// the probe adjusts for testing all of them (Holm), although some raw p-values are.
#[test]
fn table_2_has_no_missing_term_after_adjustment() {
    let factors: Vec<String> = (1..=13).map(|i| format!("x{i}")).collect();
    let (rc, out, err) = calib(&[
        "fit",
        "tests/data/table2_pb_runs.csv",
        "-r",
        "stacking_angle_deg",
        "-f",
        &factors.join(","),
        "--format",
        "json",
    ]);
    assert_eq!(rc, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("json");
    let probes = v["missing_terms"].as_array().expect("probes");
    assert!(!probes.is_empty());
    let raw = probes
        .iter()
        .filter(|p| p["p_value"].as_f64().unwrap_or(1.0) < 0.05)
        .count();
    let adjusted = probes
        .iter()
        .filter(|p| p["p_adjusted"].as_f64().unwrap_or(0.0) < 0.05)
        .count();
    assert!(raw > 0, "the unadjusted probe finds something: {raw}");
    assert_eq!(adjusted, 0, "{probes:?}");
    // 78 two-factor interactions, some the runs cannot tell apart given the model: fewer
    // alias sets than candidates, each tested once. (The squares are all the centre
    // point's curvature, already in the model: no candidates.)
    let candidates: usize = probes
        .iter()
        .map(|p| 1 + p["aliases"].as_array().map_or(0, Vec::len))
        .sum();
    assert_eq!(candidates, 78, "{probes:?}");
    assert!(probes.len() < 78);
}
