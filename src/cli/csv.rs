//! A small CSV reader for the `fit` command: comma-separated, first line is the
//! header, fields may be quoted with `"` (a doubled `""` inside is a quote),
//! blank lines are skipped, surrounding spaces are trimmed.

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
    let mut headers: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    // A byte-order mark (spreadsheets write one) is no part of the first header.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    for (i, raw) in text.lines().enumerate() {
        let lineno = i + 1;
        let line = raw.trim_end_matches('\r');
        if line.trim().is_empty() {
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
                        "line {lineno}: {} fields, but the header has {}",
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
}
