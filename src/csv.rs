//! The one CSV reader: comma-separated, the first line is the header, fields may be
//! quoted with `"` (a doubled `""` inside is a quote), blank lines are skipped,
//! surrounding spaces are trimmed, a byte-order mark is dropped. [`parse`] reads any table
//! as text (`calib fit`); [`numeric`] reads a table of finite numbers and skips `#`
//! comment lines (the checker's measurement and size-distribution files). Pure: the
//! callers read the files.

/// A parsed table; `lines[i]` is the 1-based file line of `rows[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Column names.
    pub headers: Vec<String>,
    /// Data rows, as text.
    pub rows: Vec<Vec<String>>,
    /// File line of each row.
    pub lines: Vec<usize>,
}

fn split_line(line: &str, lineno: usize) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        if quoted {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    cur.push('"');
                    chars.next();
                } else {
                    quoted = false;
                }
            } else {
                cur.push(c);
            }
        } else if c == '"' && cur.trim().is_empty() && !was_quoted {
            cur.clear();
            quoted = true;
            was_quoted = true;
        } else if c == ',' {
            out.push(if was_quoted {
                cur.clone()
            } else {
                cur.trim().to_string()
            });
            cur.clear();
            was_quoted = false;
        } else if !(was_quoted && c.is_whitespace()) {
            cur.push(c);
        }
    }
    if quoted {
        return Err(format!("line {lineno}: unterminated quoted field"));
    }
    out.push(if was_quoted {
        cur
    } else {
        cur.trim().to_string()
    });
    Ok(out)
}

/// Parses CSV text.
pub fn parse(text: &str) -> Result<Table, String> {
    read(text, false)
}

/// The table of `text`; with `comments`, lines whose first non-blank character is `#`
/// are skipped like blank ones.
fn read(text: &str, comments: bool) -> Result<Table, String> {
    let mut headers: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    // A byte-order mark (spreadsheets write one) is no part of the first header.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (i, raw) in text.lines().enumerate() {
        let lineno = i + 1;
        let line = raw.trim_end_matches('\r');
        if line.trim().is_empty() || (comments && line.trim_start().starts_with('#')) {
            continue;
        }
        let fields = split_line(line, lineno)?;
        match &headers {
            None => {
                for (j, f) in fields.iter().enumerate() {
                    if let Some(k) = fields[..j].iter().position(|g| g == f) {
                        return Err(format!(
                            "line {lineno}: columns {} and {} are both named '{f}'",
                            k + 1,
                            j + 1
                        ));
                    }
                }
                headers = Some(fields)
            }
            Some(h) => {
                if fields.len() != h.len() {
                    return Err(format!(
                        "line {lineno}: {} cells where the header has {}",
                        fields.len(),
                        h.len()
                    ));
                }
                rows.push(fields);
                lines.push(lineno);
            }
        }
    }
    let Some(headers) = headers else {
        return Err("the file is empty".into());
    };
    Ok(Table {
        headers,
        rows,
        lines,
    })
}

/// The numeric values of column `name`; errors name the column and the file line.
pub fn column(table: &Table, name: &str) -> Result<Vec<f64>, String> {
    let Some(j) = table.headers.iter().position(|h| h == name) else {
        return Err(format!(
            "no column '{name}' (columns: {})",
            table.headers.join(", ")
        ));
    };
    table
        .rows
        .iter()
        .zip(&table.lines)
        .map(|(r, &l)| match r[j].parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(format!(
                "column '{name}', line {l}: '{}' is not a finite number",
                r[j]
            )),
        })
        .collect()
}

/// A numeric table: a header of names, then rows of finite numbers, each with its 1-based
/// line number.
pub type Numeric = (Vec<String>, Vec<(usize, Vec<f64>)>);

/// A table of finite numbers (`#` comment lines skipped); errors name the line and column.
pub fn numeric(text: &str) -> Result<Numeric, String> {
    let table = read(text, true)?;
    let mut rows = Vec::new();
    for (cells, &line) in table.rows.iter().zip(&table.lines) {
        let row = cells
            .iter()
            .zip(&table.headers)
            .map(|(c, name)| match c.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(format!(
                    "line {line}, column `{name}`: `{c}` is not a finite number"
                )),
            })
            .collect::<Result<Vec<f64>, String>>()?;
        rows.push((line, row));
    }
    if rows.is_empty() {
        return Err("the table has a header but no rows".into());
    }
    Ok((table.headers, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_and_errors() {
        let t = parse("a, \"b,c\" ,d\n1,\"x\"\"y\",3\n\n 4 ,5,6\n").unwrap();
        assert_eq!(t.headers, ["a", "b,c", "d"]);
        assert_eq!(t.rows[0][1], "x\"y");
        assert_eq!(column(&t, "a").unwrap(), [1.0, 4.0]);
        assert_eq!(t.lines, [2, 4]);
        let e = column(&t, "b,c").unwrap_err();
        assert!(e.contains("line 2"), "{e}");
        assert!(column(&t, "zz").unwrap_err().contains("no column 'zz'"));
        assert!(parse("a,b\n1\n").unwrap_err().contains("line 2"));
    }

    #[test]
    fn numeric_tables_skip_comments_and_name_bad_cells() {
        let (h, rows) =
            numeric("\u{feff}# made by hand\nx [mm], value\n\n1, 2.5\n # note\n3,4\n").unwrap();
        assert_eq!(h, ["x [mm]", "value"]);
        assert_eq!(rows, [(4, vec![1.0, 2.5]), (6, vec![3.0, 4.0])]);
        let e = numeric("a,b\n1,inf\n").unwrap_err();
        assert_eq!(e, "line 2, column `b`: `inf` is not a finite number");
        assert_eq!(
            numeric("a,b\n1\n").unwrap_err(),
            "line 2: 1 cells where the header has 2"
        );
        assert_eq!(numeric("# only\n").unwrap_err(), "the file is empty");
        assert_eq!(
            numeric("a\n").unwrap_err(),
            "the table has a header but no rows"
        );
    }
}
