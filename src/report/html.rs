//! `report.html`: the report's document as one self-contained page: inline CSS, the
//! plots' SVG inlined, no scripts and no external links. Every text is escaped.

use super::doc::{document, Block, Inline};
use super::plots::Plot;
use super::Provenance;
use crate::run::campaign::Campaign;
use std::fmt::Write;

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;border-bottom:2px solid #467;padding-bottom:.2em}
h2{font-size:1.3em;margin-top:2em;border-bottom:1px solid #bbb}
h3{font-size:1.1em;margin-top:1.4em}
table{border-collapse:collapse;margin:.8em 0;font-size:.9em;display:block;overflow-x:auto}
th,td{border:1px solid #ccc;padding:.2em .5em}
th{background:#eef2f6}
td.n{text-align:right;font-variant-numeric:tabular-nums}
tr:nth-child(even) td{background:#fafafa}
code{background:#f2f2f2;padding:0 .2em}
figure{margin:1.2em 0}
figure svg{max-width:100%;height:auto}
figcaption{font-size:.9em;color:#555}";

/// Escapes text for HTML element content and attribute values.
pub(crate) fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

fn inline(s: &mut String, parts: &[Inline]) {
    for p in parts {
        match p {
            Inline::Text(x) => s.push_str(&escape(x)),
            Inline::Strong(x) => {
                let _ = write!(s, "<strong>{}</strong>", escape(x));
            }
            Inline::Code(x) => {
                let _ = write!(s, "<code>{}</code>", escape(x));
            }
        }
    }
}

/// The SVG without its XML prologue, for inlining.
fn svg_body(svg: &str) -> &str {
    match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => "",
    }
}

/// `report.html`.
pub fn html(c: &Campaign, p: &Provenance, plots: &[Plot]) -> String {
    let doc = document(c, p, plots);
    let mut s =
        String::from("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    let _ = writeln!(s, "<title>{}</title>", escape(&p.study));
    let _ = writeln!(s, "<style>\n{STYLE}\n</style>\n</head>\n<body>");
    for b in &doc {
        match b {
            Block::Heading(level, text) => {
                let _ = writeln!(s, "<h{level}>{}</h{level}>", escape(text));
            }
            Block::Para(parts) => {
                s.push_str("<p>");
                inline(&mut s, parts);
                s.push_str("</p>\n");
            }
            Block::List(items) => {
                s.push_str("<ul>\n");
                for it in items {
                    s.push_str("<li>");
                    inline(&mut s, it);
                    s.push_str("</li>\n");
                }
                s.push_str("</ul>\n");
            }
            Block::Table(tb) => {
                s.push_str("<table>\n<thead><tr>");
                for h in &tb.header {
                    let _ = write!(s, "<th>{}</th>", escape(h));
                }
                s.push_str("</tr></thead>\n<tbody>\n");
                for r in &tb.rows {
                    s.push_str("<tr>");
                    for (k, cell) in r.iter().enumerate() {
                        let class = if tb.numeric.get(k).copied().unwrap_or(false) {
                            " class=\"n\""
                        } else {
                            ""
                        };
                        let _ = write!(s, "<td{class}>{}</td>", escape(cell));
                    }
                    s.push_str("</tr>\n");
                }
                s.push_str("</tbody>\n</table>\n");
            }
            Block::Figure(i) => {
                if let Some(pl) = plots.get(*i) {
                    let _ = writeln!(
                        s,
                        "<figure>\n{}\n<figcaption>{} ({})</figcaption>\n</figure>",
                        svg_body(&pl.svg).trim_end(),
                        escape(&pl.title),
                        escape(&pl.file)
                    );
                }
            }
        }
    }
    s.push_str("</body>\n</html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(
            escape("a<b & \"c\" 'd'>"),
            "a&lt;b &amp; &quot;c&quot; &#39;d&#39;&gt;"
        );
    }
}
