//! The SIGINT/SIGTERM latch: every loop of a process reads it, so that loops end cleanly (the
//! recorder finalises its file, the motors stage parks the servos).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;
use std::time::Duration;

use iceoryx2::prelude::*;

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static HANDLER: Once = Once::new();

extern "C" fn on_termination_signal(_signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM latch read by [`shutdown_requested`]. Idempotent.
///
/// iceoryx2 installs its own handlers lazily (the first time anything asks its signal handler,
/// e.g. while creating shared memory), and its flag is consumed by whoever reads it first. So we
/// let it install first (`Node::wait` asks it) and then put ours on top: one latch that every
/// loop can read any number of times.
pub(crate) fn install_handler(node: &Node<ipc::Service>) {
    HANDLER.call_once(|| {
        let _ = node.wait(Duration::ZERO);
        // SAFETY: sigaction with a handler that only stores an atomic; the struct is zeroed and
        // then filled as POSIX requires. SA_RESTART: reads and writes (e.g. on a serial port)
        // resume instead of failing with EINTR; waits (epoll, sleeps) still return early, and
        // every wait here is sliced so the latch is seen within 200 ms anyway.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_termination_signal as *const () as usize;
            libc::sigemptyset(&mut action.sa_mask);
            action.sa_flags = libc::SA_RESTART;
            libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
            libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
        }
    });
}

/// True once SIGINT or SIGTERM arrived (or [`request_shutdown`] was called).
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::SeqCst)
}

/// Makes [`shutdown_requested`] true, e.g. when a stage decides to end itself.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}
