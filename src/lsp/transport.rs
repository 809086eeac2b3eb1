//! The transport: JSON-RPC messages over stdin/stdout, framed by [`super::framing`]; a
//! malformed message is logged and skipped, not fatal.

use super::framing;
use lsp_server::{Connection, Message};

/// Like `lsp_server::Connection::stdio`, but a malformed message is skipped, not fatal.
pub(super) fn stdio() -> (Connection, std::thread::JoinHandle<()>) {
    let (to_writer, from_server) = crossbeam_channel::unbounded::<Message>();
    let (to_server, from_reader) = crossbeam_channel::unbounded::<Message>();
    let writer = std::thread::spawn(move || {
        let mut out = std::io::stdout().lock();
        for msg in from_server {
            if msg.write(&mut out).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        let mut input = framing::Reader::new(std::io::stdin().lock());
        loop {
            match input.read_frame() {
                Ok(framing::Frame::Message(body)) => match serde_json::from_slice::<Message>(&body)
                {
                    Ok(msg) => {
                        if to_server.send(msg).is_err() {
                            break;
                        }
                    }
                    Err(e) => eprintln!("calib lsp: skipped a message that is no JSON-RPC: {e}"),
                },
                Ok(framing::Frame::Skipped(why)) => {
                    eprintln!("calib lsp: skipped a badly framed message: {why}");
                }
                Ok(framing::Frame::End) => break,
                Err(e) => {
                    eprintln!("calib lsp: cannot read stdin: {e}");
                    break;
                }
            }
        }
    });
    (
        Connection {
            sender: to_writer,
            receiver: from_reader,
        },
        writer,
    )
}
