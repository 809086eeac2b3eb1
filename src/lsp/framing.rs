//! Reading JSON-RPC messages framed by `Content-Length` headers, robustly: a frame that is
//! wrong in any way (no or a bad `Content-Length`, one too short or too long for its body,
//! a body that is no JSON, noise between messages) is skipped and the reader
//! resynchronises at the next `Content-Length:` header, so the next well-formed message is
//! read. A length above [`MAX_MESSAGE`] is refused without allocating it.
//!
//! The body of a frame is also scanned as JSON as it arrives: a frame ends where its
//! JSON value ends. Only a value that ends exactly at its `Content-Length` (whitespace
//! after it allowed) is a message; a value that ends early, or a length that ends inside
//! the value, is a bad frame. The reader never waits for bytes beyond the value it reads,
//! so a length that claims more than was sent cannot stall it past the next message.

use std::io::{self, Read};

/// The largest message accepted: 64 MiB (a spec of some megabytes, JSON-escaped, fits).
pub const MAX_MESSAGE: usize = 64 << 20;
/// The longest header line accepted.
const MAX_HEADER_LINE: usize = 8 << 10;
const HEADER: &[u8] = b"content-length:";

/// What [`Reader::read_frame`] read.
#[derive(Debug, PartialEq)]
pub enum Frame {
    /// A message's body (valid JSON, not yet interpreted).
    Message(Vec<u8>),
    /// A bad frame was skipped (why); the reader is at the next header or the end.
    Skipped(String),
    /// The input ended.
    End,
}

pub struct Reader<R> {
    inner: R,
    buf: Vec<u8>,
    /// `buf[start..]` is unread.
    start: usize,
    eof: bool,
}

/// Where a frame went wrong, and from where to look for the next header.
struct Bad(String);

impl<R: Read> Reader<R> {
    pub fn new(inner: R) -> Self {
        Reader {
            inner,
            buf: Vec::new(),
            start: 0,
            eof: false,
        }
    }

    /// The unread bytes.
    fn rest(&self) -> &[u8] {
        &self.buf[self.start..]
    }

    /// Read more input; `false` at its end.
    fn fill(&mut self) -> io::Result<bool> {
        if self.eof {
            return Ok(false);
        }
        if self.start > 0 && self.start * 2 >= self.buf.len() {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        let mut chunk = [0u8; 64 << 10];
        loop {
            match self.inner.read(&mut chunk) {
                Ok(0) => {
                    self.eof = true;
                    return Ok(false);
                }
                Ok(n) => {
                    self.buf.extend_from_slice(&chunk[..n]);
                    return Ok(true);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }

    /// The next frame.
    pub fn read_frame(&mut self) -> io::Result<Frame> {
        // Blank lines between messages are no frame.
        loop {
            match self.rest().first().copied() {
                Some(c) if c.is_ascii_whitespace() => self.start += 1,
                Some(_) => break,
                None if !self.fill()? => return Ok(Frame::End),
                None => {}
            }
        }
        match self.frame()? {
            Ok(Some(body)) => Ok(Frame::Message(body)),
            Ok(None) => Ok(Frame::End),
            Err(Bad(why)) => {
                // Look for the next header from the byte after this frame's start.
                self.start += 1;
                self.seek_header()?;
                Ok(Frame::Skipped(why))
            }
        }
    }

    /// Skip to the next `Content-Length:` (any case), or to the end.
    fn seek_header(&mut self) -> io::Result<()> {
        loop {
            let rest = self.rest();
            if let Some(i) = find_header(rest) {
                self.start += i;
                return Ok(());
            }
            // Keep a tail that may be the start of a header cut by the read.
            let keep = rest.len().min(HEADER.len() - 1);
            self.start += rest.len() - keep;
            if !self.fill()? {
                self.start = self.buf.len();
                return Ok(());
            }
        }
    }

    /// One frame at `start`: `Ok(Ok(Some(body)))` consumes it; `Ok(Err(bad))` consumes
    /// nothing. `Ok(Ok(None))`: the input ended inside the frame.
    fn frame(&mut self) -> io::Result<Result<Option<Vec<u8>>, Bad>> {
        // Headers, up to an empty line.
        let mut at = 0; // relative to start
        let mut length: Option<usize> = None;
        loop {
            let line_end = loop {
                if let Some(i) = self.rest()[at..].iter().position(|&b| b == b'\n') {
                    break at + i;
                }
                if self.rest().len() - at > MAX_HEADER_LINE {
                    return Ok(Err(Bad("a header line longer than 8 KiB".into())));
                }
                if !self.fill()? {
                    return Ok(Ok(None));
                }
            };
            let line = &self.rest()[at..line_end];
            let line = line.strip_suffix(b"\r").unwrap_or(line);
            at = line_end + 1;
            if line.is_empty() {
                break;
            }
            let Some(colon) = line.iter().position(|&b| b == b':') else {
                return Ok(Err(Bad("a header line without `:`".into())));
            };
            let (name, value) = (&line[..colon], &line[colon + 1..]);
            if name.eq_ignore_ascii_case(&HEADER[..HEADER.len() - 1]) {
                let text = String::from_utf8_lossy(value);
                let text = text.trim();
                match text.parse::<u64>() {
                    Ok(n) if n as u128 <= MAX_MESSAGE as u128 => length = Some(n as usize),
                    Ok(n) => {
                        return Ok(Err(Bad(format!(
                            "Content-Length {n} is above the limit of {MAX_MESSAGE} bytes"
                        ))))
                    }
                    Err(_) => {
                        return Ok(Err(Bad(format!(
                            "Content-Length `{}` is not a length",
                            text.chars().take(40).collect::<String>()
                        ))))
                    }
                }
            } else if !name.iter().all(|b| b.is_ascii_graphic()) || name.is_empty() {
                return Ok(Err(Bad("a header line that is no header".into())));
            }
        }
        let Some(length) = length else {
            return Ok(Err(Bad("a message without Content-Length".into())));
        };
        // The body: scanned as JSON as it arrives, never read past the value's end
        // unless whitespace pads it up to its length.
        let body_start = at;
        let mut scan = JsonScan::default();
        let mut i = 0;
        while i < length {
            let Some(&b) = self.rest().get(body_start + i) else {
                if !self.fill()? {
                    return Ok(Ok(None));
                }
                continue;
            };
            if let Step::Bad = scan.push(b) {
                return Ok(Err(Bad(if scan.done() {
                    "Content-Length is longer than its message".into()
                } else {
                    "a message body that is no JSON".into()
                })));
            }
            i += 1;
        }
        if !scan.done() {
            return Ok(Err(
                Bad("Content-Length is shorter than its message".into()),
            ));
        }
        let body = self.rest()[body_start..body_start + length].to_vec();
        self.start += body_start + length;
        Ok(Ok(Some(body)))
    }
}

/// The offset of the first `Content-Length:` in `s`, any case.
fn find_header(s: &[u8]) -> Option<usize> {
    s.windows(HEADER.len())
        .position(|w| w.eq_ignore_ascii_case(HEADER))
}

enum Step {
    More,
    Bad,
}

/// Just enough of JSON to find where an object or array ends: strings (with escapes) and
/// bracket depth. A value must start with `{` or `[`.
#[derive(Default)]
struct JsonScan {
    depth: usize,
    started: bool,
    finished: bool,
    in_string: bool,
    escaped: bool,
}

impl JsonScan {
    fn push(&mut self, b: u8) -> Step {
        if self.finished {
            return if b.is_ascii_whitespace() {
                Step::More
            } else {
                Step::Bad
            };
        }
        if self.in_string {
            if self.escaped {
                self.escaped = false;
            } else if b == b'\\' {
                self.escaped = true;
            } else if b == b'"' {
                self.in_string = false;
            }
            return Step::More;
        }
        match b {
            b'{' | b'[' => {
                self.started = true;
                self.depth += 1;
            }
            b'}' | b']' if self.depth > 0 => {
                self.depth -= 1;
                self.finished = self.depth == 0;
            }
            b'"' if self.started => self.in_string = true,
            c if c.is_ascii_whitespace() => {}
            _ if !self.started => return Step::Bad,
            _ => {}
        }
        Step::More
    }
    fn done(&self) -> bool {
        self.finished
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(input: &[u8]) -> Vec<Frame> {
        let mut r = Reader::new(input);
        let mut out = Vec::new();
        loop {
            let f = r.read_frame().expect("read");
            if f == Frame::End {
                return out;
            }
            out.push(f);
        }
    }

    fn msg(body: &str) -> Vec<u8> {
        format!("Content-Length: {}\r\n\r\n{body}", body.len()).into_bytes()
    }

    const GOOD: &str = r#"{"jsonrpc":"2.0","id":7,"method":"x","params":{"s":"a}\"b"}}"#;

    fn messages(f: &[Frame]) -> Vec<String> {
        f.iter()
            .filter_map(|f| match f {
                Frame::Message(b) => Some(String::from_utf8_lossy(b).to_string()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn well_formed_messages_are_read() {
        let mut input = msg(GOOD);
        input.extend(msg("[1, 2]  "));
        let f = frames(&input);
        assert_eq!(messages(&f), [GOOD, "[1, 2]  "]);
        assert_eq!(f.len(), 2);
    }

    /// Each kind of bad framing is skipped, and the message after it is read.
    #[test]
    fn bad_frames_are_skipped_and_the_next_message_read() {
        let body = r#"{"jsonrpc":"2.0","method":"bad"}"#;
        let bad: Vec<Vec<u8>> = vec![
            format!("Content-Length: abc\r\n\r\n{body}").into_bytes(),
            format!("Content-Type: x\r\n\r\n{body}").into_bytes(),
            format!("Content-Length: {}\r\n\r\n{body}", body.len() - 5).into_bytes(),
            format!("Content-Length: {}\r\n\r\n{body}", body.len() + 40).into_bytes(),
            b"Content-Length: 99999999999999\r\n\r\n".to_vec(),
            b"Content-Length: 99999999999999999999999\r\n\r\n".to_vec(),
            vec![b'x'; 4096],
            b"\x00\xff{{{\"\r\n\r\n".to_vec(),
            format!("Content-Length: {}\r\n\r\nnot json at all!", 15).into_bytes(),
        ];
        for b in bad {
            let mut input = b.clone();
            input.extend(msg(GOOD));
            let f = frames(&input);
            assert_eq!(
                messages(&f),
                [GOOD],
                "after {:?}",
                String::from_utf8_lossy(&b[..b.len().min(60)])
            );
            assert!(
                f.iter().any(|f| matches!(f, Frame::Skipped(_))),
                "a skip is reported after {:?}",
                String::from_utf8_lossy(&b[..b.len().min(60)])
            );
        }
    }

    /// Input arriving one byte at a time reads the same.
    #[test]
    fn byte_by_byte_input_reads_the_same() {
        struct Trickle<'a>(&'a [u8]);
        impl Read for Trickle<'_> {
            fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
                match self.0.split_first() {
                    Some((b, rest)) => {
                        out[0] = *b;
                        self.0 = rest;
                        Ok(1)
                    }
                    None => Ok(0),
                }
            }
        }
        let mut input = b"garbage Content-Len".to_vec();
        input.extend(msg(GOOD));
        input.extend(b"Content-Length: 3\r\n\r\n{\"a\": 1}");
        input.extend(msg(GOOD));
        let mut r = Reader::new(Trickle(&input));
        let mut got = Vec::new();
        loop {
            match r.read_frame().expect("read") {
                Frame::End => break,
                Frame::Message(b) => got.push(String::from_utf8_lossy(&b).to_string()),
                Frame::Skipped(_) => {}
            }
        }
        assert_eq!(got, [GOOD, GOOD]);
    }
}
