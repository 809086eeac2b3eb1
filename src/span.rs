//! One span type for the whole compiler, and a line index to turn byte offsets into
//! 1-based lines and columns (characters for humans, UTF-16 code units for the LSP).

use serde::Serialize;

/// A half-open byte range `[start, end)` into one source text.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Span {
    pub start: usize,
    pub end: usize,
}

impl Span {
    pub fn new(start: usize, end: usize) -> Self {
        Span {
            start,
            end: end.max(start),
        }
    }
    /// The smallest span covering both.
    pub fn join(self, other: Span) -> Span {
        Span::new(self.start.min(other.start), self.end.max(other.end))
    }
    pub fn len(self) -> usize {
        self.end - self.start
    }
    pub fn is_empty(self) -> bool {
        self.start == self.end
    }
}

impl From<pest::Span<'_>> for Span {
    fn from(s: pest::Span<'_>) -> Self {
        Span::new(s.start(), s.end())
    }
}

/// A position: 1-based line, 1-based column in characters, and 0-based UTF-16 column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Position {
    pub line: usize,
    pub column: usize,
    pub utf16_column: usize,
}

/// Byte offsets of line starts, built once per text, with checkpoints along long lines so
/// that a position costs a binary search and at most [`CHECKPOINT`] bytes of counting
/// (not a scan from the start of a line a megabyte long).
#[derive(Clone, Debug)]
pub struct LineIndex<'a> {
    text: &'a str,
    starts: Vec<usize>,
    /// `(byte offset, characters, UTF-16 units)` since the start of its line: every line
    /// start, and a char boundary about every [`CHECKPOINT`] bytes within a line.
    marks: Vec<(usize, usize, usize)>,
}

/// Bytes between checkpoints of a long line.
const CHECKPOINT: usize = 1024;

impl<'a> LineIndex<'a> {
    pub fn new(text: &'a str) -> Self {
        let mut starts = vec![0];
        starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        let mut marks = Vec::with_capacity(starts.len());
        for (k, &start) in starts.iter().enumerate() {
            let end = starts.get(k + 1).copied().unwrap_or(text.len());
            marks.push((start, 0, 0));
            let (mut chars, mut units, mut last) = (0, 0, start);
            for (i, c) in text[start..end].char_indices() {
                let at = start + i;
                if at - last >= CHECKPOINT {
                    marks.push((at, chars, units));
                    last = at;
                }
                chars += 1;
                units += c.len_utf16();
            }
        }
        LineIndex {
            text,
            starts,
            marks,
        }
    }

    /// The checkpoint at or before `offset` on its line.
    fn mark(&self, offset: usize) -> (usize, usize, usize) {
        let k = self.marks.partition_point(|m| m.0 <= offset);
        self.marks[k.saturating_sub(1)]
    }

    /// The position of a byte offset (clamped to the text, snapped back to a char boundary).
    pub fn position(&self, offset: usize) -> Position {
        let mut offset = offset.min(self.text.len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.starts.partition_point(|&s| s <= offset) - 1;
        let (at, chars, units) = self.mark(offset);
        let before = &self.text[at..offset];
        Position {
            line: line + 1,
            column: chars + before.chars().count() + 1,
            utf16_column: units + before.encode_utf16().count(),
        }
    }

    /// The byte offset of a 0-based line and UTF-16 column (as an LSP client sends them).
    pub fn offset_utf16(&self, line: usize, utf16_column: usize) -> usize {
        let Some(&start) = self.starts.get(line) else {
            return self.text.len();
        };
        let end = self
            .starts
            .get(line + 1)
            .copied()
            .unwrap_or(self.text.len());
        // The last checkpoint of this line before the column.
        let first = self.marks.partition_point(|m| m.0 < start);
        let last = self.marks.partition_point(|m| m.0 < end);
        let k = first + self.marks[first..last].partition_point(|m| m.2 <= utf16_column);
        let (from, _, mut units) = self.marks[k.saturating_sub(1).max(first)];
        for (i, c) in self.text[from..end].char_indices() {
            if units >= utf16_column {
                return from + i;
            }
            units += c.len_utf16();
        }
        end
    }

    /// The 0-based line of a byte offset.
    pub fn line_of(&self, offset: usize) -> usize {
        self.starts.partition_point(|&s| s <= offset).max(1) - 1
    }

    /// The byte range of a 0-based line, without its line break.
    pub fn line_range(&self, line: usize) -> (usize, usize) {
        let start = self.starts.get(line).copied().unwrap_or(self.text.len());
        let end = self
            .starts
            .get(line + 1)
            .map_or(self.text.len(), |&e| e - 1);
        (start, end.max(start))
    }

    pub fn line_count(&self) -> usize {
        self.starts.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_count_characters_and_utf16_units() {
        let text = "ab\nx±𝜇z\n";
        let idx = LineIndex::new(text);
        assert_eq!(
            idx.position(0),
            Position {
                line: 1,
                column: 1,
                utf16_column: 0
            }
        );
        let z = text.find('z').unwrap();
        // 'x', '±' (1 UTF-16 unit), '𝜇' (2 UTF-16 units) precede 'z'.
        assert_eq!(
            idx.position(z),
            Position {
                line: 2,
                column: 4,
                utf16_column: 4
            }
        );
        assert_eq!(idx.offset_utf16(1, 4), z);
        // An offset inside a multi-byte char snaps back to its start.
        let pm = text.find('±').unwrap();
        assert_eq!(idx.position(pm + 1).column, 2);
        assert_eq!(idx.position(10_000).line, 3);
    }

    /// Issue 16: positions along a line of some megabytes come from checkpoints; they
    /// agree with counting from the start of the line, around multi-byte characters too.
    #[test]
    fn positions_on_a_long_line_agree_with_counting() {
        let line: String = (0..20_000)
            .map(|i| if i % 7 == 0 { "±𝜇" } else { "ab" })
            .collect();
        let text = format!("x\n{line}\nz");
        let idx = LineIndex::new(&text);
        for offset in (0..text.len())
            .step_by(997)
            .chain([text.len() - 1, text.len()])
        {
            let p = idx.position(offset);
            let mut o = offset.min(text.len());
            while !text.is_char_boundary(o) {
                o -= 1;
            }
            let start = text[..o].rfind('\n').map_or(0, |i| i + 1);
            let before = &text[start..o];
            assert_eq!(p.column, before.chars().count() + 1, "at {offset}");
            assert_eq!(p.utf16_column, before.encode_utf16().count(), "at {offset}");
            if p.line == 2 {
                assert_eq!(idx.offset_utf16(1, p.utf16_column), o, "at {offset}");
            }
        }
    }
}
