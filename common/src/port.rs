//! The vocabulary of the ports that the stages' loops are written against. Each stage's library
//! defines its own small port trait (inputs in, outputs out); the binary implements it with the
//! transport, tests implement it in process.

/// What waiting for a stage's inputs ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// At least one input was notified (or has samples queued): drain it.
    Notified,
    /// The timeout passed with no notification.
    Timeout,
    /// SIGINT/SIGTERM arrived (or the port's owner asked to stop): end the loop.
    Shutdown,
}
