//! The editor files under `editors/` are valid and agree with the language: the VS Code
//! manifest, language configuration and TextMate grammar parse as JSON, the grammar knows
//! every item keyword and unit atom, and (where `node` is installed) the extension's
//! JavaScript and every grammar regex compile.

use calib::syntax::{ITEM_KEYWORDS, UNIT_ATOMS};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn editors() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("editors/vscode")
}

fn json(rel: &str) -> Value {
    let p = editors().join(rel);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Every `match`, `begin` and `end` regex of a TextMate grammar.
fn regexes(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                match (k.as_str(), x) {
                    ("match" | "begin" | "end", Value::String(s)) => out.push(s.clone()),
                    _ => regexes(x, out),
                }
            }
        }
        Value::Array(a) => a.iter().for_each(|x| regexes(x, out)),
        _ => {}
    }
}

#[test]
fn vscode_extension_files_agree_with_the_language() {
    let pkg = json("package.json");
    let lang = &pkg["contributes"]["languages"][0];
    assert_eq!(lang["id"], "calib");
    assert_eq!(lang["extensions"][0], ".calib");
    let grammar_ref = &pkg["contributes"]["grammars"][0];
    let grammar_path = grammar_ref["path"].as_str().expect("a grammar path");
    let config_path = lang["configuration"]
        .as_str()
        .expect("a configuration path");
    assert!(editors()
        .join(pkg["main"].as_str().expect("main"))
        .is_file());

    let config = json(config_path);
    assert_eq!(config["comments"]["lineComment"], "#");

    let grammar = json(grammar_path);
    assert_eq!(grammar["scopeName"], grammar_ref["scopeName"]);
    let mut res = Vec::new();
    regexes(&grammar, &mut res);
    let all = res.join("\n");
    for kw in ITEM_KEYWORDS {
        assert!(all.contains(kw), "the grammar highlights `{kw}`");
    }
    let units = &grammar["repository"]["quantity"]["match"];
    for u in UNIT_ATOMS {
        assert!(
            units.as_str().is_some_and(|s| s.contains(&format!("|{u}|"))
                || s.contains(&format!("(?:{u}|"))
                || s.contains(&format!("|{u})"))),
            "the grammar highlights the unit `{u}`"
        );
    }

    // With node: the extension is valid JavaScript and every regex compiles.
    let Ok(out) = std::process::Command::new("node").arg("--version").output() else {
        eprintln!("node is not installed: JavaScript checks skipped");
        return;
    };
    assert!(out.status.success());
    let st = std::process::Command::new("node")
        .arg("--check")
        .arg(editors().join("extension.js"))
        .status()
        .expect("node runs");
    assert!(st.success(), "extension.js is valid JavaScript");
    let script = format!(
        "for (const r of {}) new RegExp(r, 'm');",
        serde_json::to_string(&res).expect("json")
    );
    let st = std::process::Command::new("node")
        .arg("-e")
        .arg(script)
        .status()
        .expect("node runs");
    assert!(st.success(), "every grammar regex compiles");
}
