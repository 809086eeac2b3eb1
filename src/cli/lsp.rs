//! `calib lsp`: the language server on stdin/stdout (see `crate::lsp`).

use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Accepted for editors that pass it; stdio is the only transport
    #[arg(long)]
    pub stdio: bool,
}

pub fn run(_args: &Args) -> ExitCode {
    match crate::lsp::serve_stdio() {
        Ok(true) => ExitCode::SUCCESS,
        // `exit` without `shutdown`: the protocol asks for 1.
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: calib lsp: {e}");
            ExitCode::from(2)
        }
    }
}
