//! How the command line meets pipes: what happens when the reader of its output goes away.
//! (Colour on stderr is decided once for every binary, in `mimic_transport::service::stderr_colour`.)
//!
//! Commands that write data for other programs (`mimic angles | head`) end quietly then, as any
//! Unix filter: SIGPIPE gets its default action back, so the process ends by it and prints
//! nothing. The commands that own processes, a recording or the servos (`launch`, `record`,
//! `replay`, `servo`, `servo-sim`, `bench`) keep ignoring it (Rust's default), so that they
//! always stop their services, finalise their file and leave the servos safe; a write to the
//! closed pipe is then an error that [`is_broken_pipe`] recognises, and `main` ends quietly on it.

use std::io::Write;

/// For the data-writing commands: a closed pipe on stdout ends the process quietly.
pub fn end_quietly_on_broken_pipe() {
    // SAFETY: restores the default disposition of SIGPIPE before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Whether the error (or one of its causes) is a write to a pipe whose reader has gone.
pub fn is_broken_pipe(error: &anyhow::Error) -> bool {
    error
        .chain()
        .any(|cause| cause.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe))
}

/// Writes `text` to stdout, returning a closed pipe as an error instead of panicking as
/// `print!` does.
pub fn print_stdout(text: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_pipe_is_recognised_through_context() {
        let e = anyhow::Error::from(std::io::Error::from(std::io::ErrorKind::BrokenPipe)).context("writing the output");
        assert!(is_broken_pipe(&e));
        let other = anyhow::Error::from(std::io::Error::from(std::io::ErrorKind::NotFound)).context("reading");
        assert!(!is_broken_pipe(&other));
    }
}
