//! [`Waiter`]: one blocking wait over several subscribers' listeners ("anything arrived").

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use crate::error::{Result, TransportError};
use crate::shutdown::shutdown_requested;

/// Result of [`Waiter::wait`] (the stages' loops, written against their ports, see the same
/// type from `mimic_common::port`).
pub use mimic_common::port::Wake;

/// An input a [`Waiter`] blocks on: a subscriber whose listener is attached to it.
pub trait Pending {
    /// Consumes the listener's pending wake-ups (a few microseconds: socket reads).
    fn clear_notifications(&self) -> Result<()>;
    /// Whether samples are queued now.
    fn has_pending(&self) -> Result<bool>;
}

/// A WaitSet over several subscribers' listeners: one blocking wait for "anything arrived".
///
/// ```ignore
/// let waiter = Waiter::new()?;
/// let _pose = waiter.attach(pose_sub.listener())?;
/// let _hands = waiter.attach(hands_sub.listener())?;
/// while waiter.wait_for(&[&pose_sub, &hands_sub], timeout)? != Wake::Shutdown {
///     while let Some(p) = pose_sub.receive()? { .. }
///     while let Some(h) = hands_sub.receive()? { .. }
/// }
/// ```
pub struct Waiter {
    waitset: WaitSet<ipc::Service>,
}

pub type WaiterGuard<'w, 'a> = WaitSetGuard<'w, 'a, ipc::Service>;

impl Waiter {
    pub fn new() -> Result<Self> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|source| TransportError::WaitSetCreate { source })?;
        Ok(Self { waitset })
    }

    /// Attaches a listener; it stays attached while the guard lives.
    pub fn attach<'w, 'a>(&'w self, listener: &'a Listener<ipc::Service>) -> Result<WaiterGuard<'w, 'a>> {
        self.waitset.attach_notification(listener).map_err(|source| TransportError::WaitSetAttach { source })
    }

    /// Blocks for the next input unless one is already queued. Takes the inputs' wake-ups
    /// *before* blocking (after the caller processed the previous batch), not after waking, so
    /// that a woken loop reaches its sample at once: the socket reads that consume wake-ups
    /// cost about as much as the rest of the receive path and are then off the latency path.
    /// No wake-up is lost: a sample sent after the queue check notifies after the clear.
    /// Returns [`Wake::Notified`] at once when an input has samples queued.
    pub fn wait_for(&self, inputs: &[&dyn Pending], timeout: Duration) -> Result<Wake> {
        for input in inputs {
            input.clear_notifications()?;
        }
        for input in inputs {
            if input.has_pending()? {
                return Ok(if shutdown_requested() { Wake::Shutdown } else { Wake::Notified });
            }
        }
        self.wait(timeout)
    }

    /// Blocks until a listener is notified, `timeout` passes or shutdown is requested. Waits
    /// are cut into slices of at most 200 ms so that a signal that arrives just before the
    /// wait starts is still seen promptly.
    pub fn wait(&self, timeout: Duration) -> Result<Wake> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if shutdown_requested() {
                return Ok(Wake::Shutdown);
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(Wake::Timeout);
            }
            let mut notified = false;
            let slice = (deadline - now).min(Duration::from_millis(200));
            let result = self.waitset.wait_and_process_once_with_timeout(
                |_| {
                    notified = true;
                    CallbackProgression::Continue
                },
                slice,
            );
            match result {
                Ok(_) if notified => return Ok(Wake::Notified),
                Ok(_) => {}
                Err(source) => return Err(TransportError::WaitSetWait { source }),
            }
        }
    }
}
