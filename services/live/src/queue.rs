//! One client's outgoing queue: the pipeline's messages wait here for the client's socket. It is
//! bounded in messages and bytes; when a client falls behind (slow link, stalled, gone) its
//! oldest data messages are dropped and counted, so whoever publishes never waits. Protocol
//! messages (server info, advertise, status, pongs) go on a lane of their own that is never
//! dropped from.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use serde::Serialize;

/// A message on one of the client's subscriptions.
#[derive(Debug, Clone)]
pub struct DataMessage {
    pub subscription_id: u32,
    pub log_time_ns: u64,
    /// The encoded message, shared by every client that gets it.
    pub payload: Arc<[u8]>,
}

/// A protocol message.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    /// JSON text (server info, advertise, status).
    Text(String),
    /// The answer to a client's ping.
    Pong(Vec<u8>),
}

#[derive(Debug, Clone)]
pub enum Outgoing {
    Control(Control),
    Data(DataMessage),
}

/// What a queue has seen, for the status channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct QueueCounters {
    /// Data messages put in the queue.
    pub queued: u64,
    /// Data messages dropped, oldest first, because the queue was full.
    pub dropped: u64,
    /// Messages (data and protocol) written to the socket, and their bytes on the wire.
    pub sent: u64,
    pub sent_bytes: u64,
}

/// The bounds of a queue; beyond either, the oldest data messages go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueLimits {
    pub messages: usize,
    pub bytes: usize,
}

/// What [`ClientQueue::pop`] found.
#[derive(Debug)]
pub enum Pop {
    Item(Outgoing),
    /// Nothing within the timeout.
    Empty,
    /// The queue was closed (the client is gone or the server stops).
    Closed,
}

#[derive(Default)]
struct State {
    control: VecDeque<Control>,
    data: VecDeque<DataMessage>,
    data_bytes: usize,
    closed: bool,
    counters: QueueCounters,
}

pub struct ClientQueue {
    limits: QueueLimits,
    state: Mutex<State>,
    ready: Condvar,
}

impl ClientQueue {
    pub fn new(limits: QueueLimits) -> Self {
        Self { limits, state: Mutex::new(State::default()), ready: Condvar::new() }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A writer thread that panicked cannot leave the queue inconsistent (every update is
        // complete under the lock): go on with it.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues a data message, dropping the oldest while the queue is over its limits (a single
    /// message larger than the byte limit is kept alone). Returns how many were dropped.
    pub fn push_data(&self, message: DataMessage) -> usize {
        let mut s = self.lock();
        if s.closed {
            return 0;
        }
        s.data_bytes += message.payload.len();
        s.data.push_back(message);
        s.counters.queued += 1;
        let mut dropped = 0;
        while s.data.len() > 1 && (s.data.len() > self.limits.messages || s.data_bytes > self.limits.bytes) {
            if let Some(old) = s.data.pop_front() {
                s.data_bytes -= old.payload.len();
                dropped += 1;
            }
        }
        s.counters.dropped += dropped as u64;
        drop(s);
        self.ready.notify_one();
        dropped
    }

    /// Queues a protocol message; false when the queue is closed.
    pub fn push_control(&self, message: Control) -> bool {
        let mut s = self.lock();
        if s.closed {
            return false;
        }
        s.control.push_back(message);
        drop(s);
        self.ready.notify_one();
        true
    }

    /// The next message, protocol messages first; waits up to `timeout` for one.
    pub fn pop(&self, timeout: Duration) -> Pop {
        let mut s = self.lock();
        loop {
            if s.closed {
                return Pop::Closed;
            }
            if let Some(c) = s.control.pop_front() {
                return Pop::Item(Outgoing::Control(c));
            }
            if let Some(d) = s.data.pop_front() {
                s.data_bytes -= d.payload.len();
                return Pop::Item(Outgoing::Data(d));
            }
            let (next, wait) = self.ready.wait_timeout(s, timeout).unwrap_or_else(|e| e.into_inner());
            s = next;
            if wait.timed_out() && s.control.is_empty() && s.data.is_empty() {
                return if s.closed { Pop::Closed } else { Pop::Empty };
            }
        }
    }

    /// Counts a message written to the socket.
    pub fn mark_sent(&self, wire_bytes: usize) {
        let mut s = self.lock();
        s.counters.sent += 1;
        s.counters.sent_bytes += wire_bytes as u64;
    }

    /// Closes the queue: what is in it is discarded, pushes are ignored, `pop` returns `Closed`.
    pub fn close(&self) {
        let mut s = self.lock();
        s.closed = true;
        s.control.clear();
        s.data.clear();
        s.data_bytes = 0;
        drop(s);
        self.ready.notify_all();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    pub fn counters(&self) -> QueueCounters {
        self.lock().counters
    }

    /// Data messages and their bytes waiting now.
    pub fn backlog(&self) -> (usize, usize) {
        let s = self.lock();
        (s.data.len(), s.data_bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(id: u32, len: usize) -> DataMessage {
        DataMessage { subscription_id: id, log_time_ns: id as u64, payload: vec![0u8; len].into() }
    }

    fn pop_id(q: &ClientQueue) -> Option<u32> {
        match q.pop(Duration::ZERO) {
            Pop::Item(Outgoing::Data(d)) => Some(d.subscription_id),
            _ => None,
        }
    }

    #[test]
    fn a_full_queue_drops_its_oldest_and_counts_them() {
        let q = ClientQueue::new(QueueLimits { messages: 3, bytes: 1 << 20 });
        for id in 0..5 {
            q.push_data(data(id, 10));
        }
        assert_eq!(q.counters(), QueueCounters { queued: 5, dropped: 2, sent: 0, sent_bytes: 0 });
        assert_eq!(q.backlog(), (3, 30));
        assert_eq!((pop_id(&q), pop_id(&q), pop_id(&q), pop_id(&q)), (Some(2), Some(3), Some(4), None));
        assert_eq!(q.backlog(), (0, 0));
    }

    #[test]
    fn the_byte_limit_drops_too_but_keeps_the_newest_message() {
        let q = ClientQueue::new(QueueLimits { messages: 100, bytes: 100 });
        q.push_data(data(0, 60));
        assert_eq!(q.push_data(data(1, 60)), 1, "two would be 120 bytes");
        assert_eq!(q.push_data(data(2, 500)), 1, "an oversized message stays alone");
        assert_eq!(q.backlog(), (1, 500));
        assert_eq!(pop_id(&q), Some(2));
    }

    #[test]
    fn protocol_messages_come_first_are_never_dropped_and_close_wakes_a_waiter() {
        let q = Arc::new(ClientQueue::new(QueueLimits { messages: 8, bytes: 1 << 20 }));
        for id in 0..20 {
            q.push_data(data(id, 1));
        }
        for i in 0..20 {
            assert!(q.push_control(Control::Text(format!("{i}"))));
        }
        for i in 0..20 {
            match q.pop(Duration::ZERO) {
                Pop::Item(Outgoing::Control(Control::Text(t))) => assert_eq!(t, format!("{i}")),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(pop_id(&q), Some(12));
        let waiter = {
            let q = q.clone();
            std::thread::spawn(move || {
                // Drain, then block until closed.
                loop {
                    if let Pop::Closed = q.pop(Duration::from_secs(30)) {
                        return true;
                    }
                }
            })
        };
        std::thread::sleep(Duration::from_millis(20));
        q.close();
        assert!(waiter.join().unwrap());
        assert!(!q.push_control(Control::Text("late".into())));
        assert_eq!(q.push_data(data(99, 1)), 0);
    }
}
