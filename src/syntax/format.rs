//! The canonical layout of a spec (`calib fmt`, the language server's formatting).
//!
//! The formatter changes only the space between tokens; it never moves a token to another
//! line, so the author's line breaks stay (blank lines collapse to one). On each line:
//! - indentation is two spaces per open `{`, `(` or `[` that ends its line; inside one that
//!   does not end its line, continuation lines line up with its first token;
//! - one space between tokens, none inside `(...)`/`[...]`, before `,` or around the `.` of
//!   a dotted name; a call's name touches its `(` exactly as in the source (that touch is
//!   what makes it a call);
//! - two spaces between properties that share a line, two before a trailing comment;
//! - consecutive lines of the same kind (parameters, materials, bodies, ...) are aligned in
//!   columns: after the defined name, after a parameter's label and at each property that
//!   shares the line. The values of properties that start their lines (a `design` block)
//!   are aligned when the author aligned any of them (two spaces or more after a key),
//!   and follow their key after one space otherwise.
//!
//! Comments (silent in the grammar) are recovered from the text between tokens. The result
//! is checked to hold the same tokens as the input; a spec with syntax errors is refused.

use super::{CalibParser, Rule};
use crate::diagnostics::Diagnostics;
use pest::iterators::Pair;
use pest::Parser;

#[derive(Debug)]
pub enum FormatError {
    /// The spec does not parse; these are the parser's diagnostics.
    Syntax(Diagnostics),
    /// The formatter would have changed the tokens (a bug; the text is left alone).
    Internal(String),
}

impl std::fmt::Display for FormatError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FormatError::Syntax(d) => write!(f, "{} syntax errors", d.error_count()),
            FormatError::Internal(m) => write!(f, "internal formatter error: {m}"),
        }
    }
}

/// Format a whole spec.
pub fn format(source: &str) -> Result<String, FormatError> {
    // A byte-order mark is dropped: calib writes UTF-8 without one.
    let source = source.strip_prefix(super::BOM).unwrap_or(source);
    let (_, diags) = super::parse(source);
    if diags.has_errors() {
        return Err(FormatError::Syntax(diags));
    }
    let toks = tokens(source).ok_or_else(|| {
        FormatError::Internal("the item parser accepted what the file parser did not".into())
    })?;
    let out = render(&toks);
    // The output must hold the same tokens, with the same call-making touches.
    let again = tokens(&out)
        .ok_or_else(|| FormatError::Internal("the formatted text does not parse".into()))?;
    let same = toks.len() == again.len()
        && toks
            .iter()
            .zip(&again)
            .all(|(a, b)| a.text == b.text && a.touches_call() == b.touches_call());
    if !same {
        return Err(FormatError::Internal(
            "the formatted text has other tokens".into(),
        ));
    }
    Ok(out)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// Names, keywords, numbers, units, strings.
    Word,
    Punct,
    Comment,
}

/// Where a token starts an aligned column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Align {
    /// After an item's name (`material steel {`), after a parameter's label.
    Head,
    /// A property's key.
    Prop,
    /// A property's value.
    Value,
}

#[derive(Clone, Debug)]
struct Tok<'a> {
    text: &'a str,
    kind: Kind,
    /// Line breaks before it in the source.
    newlines: usize,
    /// Whitespace or a comment before it in the source.
    spaced: bool,
    /// Whether the previous token is a word.
    after_word: bool,
    /// Spaces and tabs before it in the source, on its line.
    space: usize,
    align: Option<Align>,
}

impl Tok<'_> {
    fn touches_call(&self) -> bool {
        self.text == "(" && self.after_word && !self.spaced
    }
    fn opens(&self) -> bool {
        self.kind == Kind::Punct && matches!(self.text, "{" | "(" | "[")
    }
    fn closes(&self) -> bool {
        self.kind == Kind::Punct && matches!(self.text, "}" | ")" | "]")
    }
}

/// The tokens of a spec that parses as a whole file, comments included.
fn tokens(source: &str) -> Option<Vec<Tok<'_>>> {
    let file = CalibParser::parse(Rule::file, source).ok()?.next()?;
    let mut w = Walk {
        src: source,
        toks: Vec::new(),
        cursor: 0,
        newlines: 0,
        spaced: false,
        space: 0,
        pending: None,
    };
    w.pair(file);
    w.gap(source.len());
    Some(w.toks)
}

struct Walk<'a> {
    src: &'a str,
    toks: Vec<Tok<'a>>,
    cursor: usize,
    newlines: usize,
    spaced: bool,
    space: usize,
    pending: Option<Align>,
}

impl<'a> Walk<'a> {
    fn push(&mut self, text: &'a str, kind: Kind) {
        let align = if kind == Kind::Comment {
            None
        } else {
            self.pending.take()
        };
        let after_word = self.toks.last().is_some_and(|t| t.kind == Kind::Word);
        self.toks.push(Tok {
            text,
            kind,
            newlines: self.newlines,
            spaced: self.spaced,
            after_word,
            space: self.space,
            align,
        });
        self.newlines = 0;
        self.spaced = false;
        self.space = 0;
    }

    /// The text between the cursor and `end`: whitespace, comments and literal punctuation.
    fn gap(&mut self, end: usize) {
        let src = self.src;
        let mut i = self.cursor;
        while i < end {
            let rest = &src[i..end];
            let c = rest.chars().next().unwrap_or(' ');
            let len = if c.is_whitespace() {
                if c == '\n' {
                    self.newlines += 1;
                    self.space = 0;
                } else {
                    self.space += 1;
                }
                self.spaced = true;
                c.len_utf8()
            } else if c == '#' {
                let len = rest.find('\n').unwrap_or(rest.len());
                self.push(rest[..len].trim_end(), Kind::Comment);
                self.spaced = true;
                len
            } else {
                let len = if rest.starts_with("..") || rest.starts_with("+-") {
                    2
                } else {
                    c.len_utf8()
                };
                self.push(&rest[..len], Kind::Punct);
                len
            };
            i += len;
        }
        self.cursor = self.cursor.max(end);
    }

    fn pair(&mut self, p: Pair<'a, Rule>) {
        let span = p.as_span();
        let parent = p.as_rule();
        let mut children = p.into_inner().peekable();
        if children.peek().is_none() {
            self.gap(span.start());
            // A word (name, keyword, number, unit, string), or a rule of literals only
            // (`±`, an empty `()`), lexed like the text between tokens.
            let text = span.as_str();
            if text.starts_with(|c: char| c.is_ascii_alphanumeric() || "_-%\"".contains(c)) {
                self.push(text, Kind::Word);
                self.cursor = span.end();
            } else {
                self.gap(span.end());
            }
            return;
        }
        let mut prev: Option<Rule> = None;
        for child in children {
            let rule = child.as_rule();
            let role = match (parent, rule, prev) {
                (Rule::property, Rule::key, _) => Some(Align::Prop),
                (Rule::property, Rule::value, _) => Some(Align::Value),
                (Rule::parameter, _, Some(Rule::string)) => Some(Align::Head),
                (
                    Rule::parameter
                    | Rule::material
                    | Rule::particle
                    | Rule::fidelity
                    | Rule::body
                    | Rule::factory
                    | Rule::response
                    | Rule::condition,
                    _,
                    Some(Rule::ident),
                ) => Some(Align::Head),
                (Rule::interaction, _, Some(Rule::pair | Rule::kw_default)) => Some(Align::Head),
                (Rule::measure, _, Some(Rule::path)) => Some(Align::Head),
                _ => None,
            };
            if role.is_some() {
                self.pending = role;
            }
            self.gap(child.as_span().start());
            self.pair(child);
            prev = Some(rule);
        }
        self.gap(span.end());
    }
}

/// A source line: indices into the tokens.
struct Line {
    toks: std::ops::Range<usize>,
    blank_before: bool,
}

fn lines(toks: &[Tok]) -> Vec<Line> {
    let mut out: Vec<Line> = Vec::new();
    for (i, t) in toks.iter().enumerate() {
        match out.last_mut() {
            Some(l) if t.newlines == 0 => l.toks.end = i + 1,
            _ => out.push(Line {
                toks: i..i + 1,
                blank_before: t.newlines > 1 && i > 0,
            }),
        }
    }
    out
}

/// Lines of the same kind (and depth) are aligned together.
fn line_kind(toks: &[Tok], line: &Line) -> Option<String> {
    let first = &toks[line.toks.start];
    if first.align == Some(Align::Prop) {
        return Some(String::from("property"));
    }
    (first.kind == Kind::Word
        && toks[line.toks.clone()]
            .iter()
            .any(|t| t.align == Some(Align::Head)))
    .then(|| first.text.to_string())
}

/// Whether a line closes everything it opens, and nothing more.
fn balanced(toks: &[Tok]) -> bool {
    let mut depth = 0i64;
    for t in toks {
        if t.opens() {
            depth += 1;
        } else if t.closes() {
            depth -= 1;
            if depth < 0 {
                return false;
            }
        }
    }
    depth == 0
}

fn separator(prev: &Tok, cur: &Tok) -> &'static str {
    match (prev.text, cur.text) {
        _ if cur.kind == Kind::Comment => "  ",
        (_, "," | ")" | "]") | ("(" | "[", _) | ("{", "}") | (_, ".") | (".", _) => "",
        (_, "(") if cur.touches_call() => "",
        _ => " ",
    }
}

/// A line cut into aligned cells, and the minimum gap before each cell after the first.
struct Cells {
    cells: Vec<String>,
    gaps: Vec<usize>,
    comment: Option<String>,
    /// For each token, its cell and byte offset in the cell.
    at: Vec<(usize, usize)>,
}

/// Whether the value of a property that starts the line is aligned by its author (two
/// spaces or more after the key).
fn value_aligned(toks: &[Tok]) -> bool {
    toks.get(1)
        .is_some_and(|t| t.align == Some(Align::Value) && t.space > 1)
}

fn cells(toks: &[Tok], align_values: bool) -> Cells {
    let mut c = Cells {
        cells: vec![String::new()],
        gaps: vec![0],
        comment: None,
        at: Vec::new(),
    };
    for (k, t) in toks.iter().enumerate() {
        if t.kind == Kind::Comment {
            c.comment = Some(t.text.to_string());
            c.at.push((usize::MAX, 0));
            continue;
        }
        let split = match t.align {
            // A call's `(` stays on its name, even where the grammar read the name as
            // a property key whose value column is aligned (`lackett_burman(...)` on a
            // line of its own after `screen p`).
            _ if k == 0 || t.touches_call() => None,
            Some(Align::Head) => Some(1),
            Some(Align::Prop) if toks[k - 1].text != "{" => Some(2),
            Some(Align::Value) if k == 1 && align_values => Some(1),
            _ => None,
        };
        match split {
            Some(gap) => {
                c.cells.push(String::new());
                c.gaps.push(gap);
            }
            None if k > 0 => {
                let sep = separator(&toks[k - 1], t);
                if let Some(cell) = c.cells.last_mut() {
                    cell.push_str(sep);
                }
            }
            None => {}
        }
        let cell = c.cells.len() - 1;
        c.at.push((cell, c.cells[cell].len()));
        c.cells[cell].push_str(t.text);
    }
    c
}

fn width(s: &str) -> usize {
    s.chars().count()
}

fn render(toks: &[Tok]) -> String {
    let lines = lines(toks);
    let mut out = String::new();
    // Open delimiters: (indent of lines inside, indent of the line that opened it).
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let kind = line_kind(toks, &lines[i]);
        let mut j = i + 1;
        while j < lines.len()
            && kind.is_some()
            && !lines[j].blank_before
            && line_kind(toks, &lines[j]) == kind
            && balanced(&toks[lines[j - 1].toks.clone()])
        {
            j += 1;
        }
        // Values line up if the author lined up any in the run: a choice kept, not imposed
        // (stable: aligned values keep two spaces or more after the shorter keys).
        let align_values = lines[i..j]
            .iter()
            .any(|l| value_aligned(&toks[l.toks.clone()]));
        let run: Vec<Cells> = lines[i..j]
            .iter()
            .map(|l| cells(&toks[l.toks.clone()], align_values))
            .collect();
        // Column starts, relative to the indentation.
        let columns = run.iter().map(|c| c.cells.len()).max().unwrap_or(1);
        let mut start = vec![0usize; columns];
        for col in 1..columns {
            start[col] = run
                .iter()
                .filter(|c| c.cells.len() > col)
                .map(|c| start[col - 1] + width(&c.cells[col - 1]) + c.gaps[col])
                .max()
                .unwrap_or(0);
        }
        for (line, c) in lines[i..j].iter().zip(&run) {
            let first = &toks[line.toks.start];
            let indent = if first.closes() {
                stack.last().map_or(0, |s| s.1)
            } else {
                stack.last().map_or(0, |s| s.0)
            };
            if line.blank_before {
                out.push('\n');
            }
            let mut text = " ".repeat(indent);
            let mut cell_col = Vec::with_capacity(c.cells.len());
            for (col, cell) in c.cells.iter().enumerate() {
                if col > 0 {
                    let target = if c.cells.len() > 1 { start[col] } else { 0 };
                    let pad = (indent + target)
                        .saturating_sub(width(&text))
                        .max(c.gaps[col]);
                    text.push_str(&" ".repeat(pad));
                }
                cell_col.push(width(&text));
                text.push_str(cell);
            }
            if let Some(comment) = &c.comment {
                if c.cells.iter().any(|s| !s.is_empty()) {
                    text.push_str("  ");
                }
                text.push_str(comment);
            }
            // Delimiters opened and closed on this line.
            let ltoks = &toks[line.toks.clone()];
            for (k, t) in ltoks.iter().enumerate() {
                if t.opens() {
                    let inner = match (ltoks.get(k + 1), c.at.get(k + 1)) {
                        (Some(next), Some(&(cell, off))) if next.kind != Kind::Comment => {
                            cell_col[cell] + width(&c.cells[cell][..off])
                        }
                        _ => indent + 2,
                    };
                    stack.push((inner, indent));
                } else if t.closes() {
                    stack.pop();
                }
            }
            out.push_str(text.trim_end());
            out.push('\n');
        }
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(s: &str) -> String {
        match format(s) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn spacing_indentation_and_comments() {
        let src = "# head\n\n\n\nmaterial  steel{density 7850   kg/m3 poisson 0.3 # trailing\nshear_modulus 79 GPa\n}\n";
        assert_eq!(
            fmt(src),
            "# head\n\nmaterial steel { density 7850 kg/m3  poisson 0.3  # trailing\n                 shear_modulus 79 GPa\n}\n"
        );
    }

    #[test]
    fn a_call_keeps_its_touch_and_a_spaced_paren_its_space() {
        let src = "test t {\nbody b plane( ) { material steel at ( 0,0 , 1 ) mm }\n}\n";
        assert_eq!(
            fmt(src),
            "test t {\n  body b plane() { material steel  at (0, 0, 1) mm }\n}\n"
        );
    }

    /// Found by tests/fmt.rs's proptest: a newline inserted inside `plackett_burman` left
    /// `lackett_burman(...)` at the head of a line in an aligned block, and the padding
    /// went between the name and its `(` (the formatter then refused its own output).
    #[test]
    fn a_call_at_the_head_of_an_aligned_line_keeps_its_touch() {
        let src = "design {\n  screen   p\nlackett_burman(runs 20)\n  optimise target(t.r)\n}\n";
        let out = fmt(src);
        assert!(out.contains("lackett_burman(runs 20)"), "{out}");
        assert_eq!(fmt(&out), out);
    }

    #[test]
    fn runs_of_lines_align_in_columns() {
        let src = "parameter x1 \"a\" in 0.1 .. 0.2\nparameter x10 \"longer\" in 1 .. 2\n\ndesign {\nscreen  plackett_burman(runs 12)\noptimise target(t.r)\n}\nstudy \"s\" {\n  seed 1\n  fidelity quick\n}\n";
        assert_eq!(
            fmt(src),
            "parameter x1  \"a\"      in 0.1 .. 0.2\nparameter x10 \"longer\" in 1 .. 2\n\ndesign {\n  screen   plackett_burman(runs 12)\n  optimise target(t.r)\n}\nstudy \"s\" {\n  seed 1\n  fidelity quick\n}\n"
        );
    }

    #[test]
    fn syntax_errors_are_refused() {
        assert!(matches!(
            format("material steel { density }"),
            Err(FormatError::Syntax(_))
        ));
    }

    #[test]
    fn empty_and_comment_only_files() {
        assert_eq!(fmt(""), "");
        assert_eq!(fmt("\n  # only a comment  \n\n"), "# only a comment\n");
    }
}
