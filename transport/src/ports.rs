//! Ports of the fixed-layout sample topics: [`SamplePublisher`] stamps and publishes,
//! [`SampleSubscriber`] copies samples out of shared memory; each pairs with an event port so
//! that a subscriber can block in a [`crate::Waiter`].

use std::cell::Cell;
use std::marker::PhantomData;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::error::{Result, TransportError};
use crate::sample::MetaSample;
use crate::shutdown::shutdown_requested;
use crate::waiter::Pending;

/// What a sample publisher does when a subscriber's queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// That subscriber misses the sample (live pipeline: nobody waits for a slow reader).
    DropWhenFull,
    /// Wait until the subscriber takes one (lossless replay); a send fails after
    /// `stall_timeout` without progress.
    WaitWhenFull { stall_timeout: Duration },
}

pub struct SamplePublisher<T: MetaSample> {
    topic: String,
    service: PubSubFactory<ipc::Service, T, ()>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    /// Lossless publishers count subscribers a send did not reach.
    count_undelivered: bool,
    undelivered: Cell<u64>,
}

impl<T: MetaSample> SamplePublisher<T> {
    pub(crate) fn new(
        topic: &str,
        service: PubSubFactory<ipc::Service, T, ()>,
        publisher: Publisher<ipc::Service, T, ()>,
        notifier: Notifier<ipc::Service>,
        count_undelivered: bool,
    ) -> Self {
        Self { topic: topic.to_string(), service, publisher, notifier, count_undelivered, undelivered: Cell::new(0) }
    }

    /// Writes `value` into a loaned slot, stamps `meta.published_ns` and wakes the subscribers.
    /// Returns the stamp.
    pub fn publish(&self, value: &T) -> Result<u64> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|source| TransportError::Loan { topic: self.topic.clone(), source })?;
        let mut sample = sample.write_payload(*value);
        let published_ns = mimic_common::clock::monotonic_ns();
        sample.payload_mut().meta_mut().published_ns = published_ns;
        let recipients = sample.send().map_err(|source| TransportError::Send { topic: self.topic.clone(), source })?;
        self.wake_subscribers()?;
        if self.count_undelivered {
            let missed = self.subscriber_count().saturating_sub(recipients) as u64;
            self.undelivered.set(self.undelivered.get() + missed);
        }
        Ok(published_ns)
    }

    /// Wakes the subscribers without a sample. A subscriber attaches to a new publisher's
    /// queue only when it next looks at its own (iceoryx2 connects lazily), and until then a
    /// full queue cannot hold a waiting publisher back: a lossless publisher wakes them first.
    pub fn wake_subscribers(&self) -> Result<()> {
        self.notifier.notify().map_err(|source| TransportError::Notify { topic: self.topic.clone(), source })?;
        Ok(())
    }

    /// Sends that missed a subscriber (counted by lossless publishers only).
    pub fn undelivered(&self) -> u64 {
        self.undelivered.get()
    }

    /// Subscribers connected now (e.g. to wait for the pipeline before a finite source starts).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}

pub struct SampleSubscriber<T: MetaSample> {
    topic: String,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    _t: PhantomData<T>,
}

impl<T: MetaSample> SampleSubscriber<T> {
    pub(crate) fn new(
        topic: &str,
        subscriber: Subscriber<ipc::Service, T, ()>,
        listener: Listener<ipc::Service>,
    ) -> Self {
        Self { topic: topic.to_string(), subscriber, listener, _t: PhantomData }
    }

    /// The next queued sample, copied out of shared memory (they are small), or None.
    pub fn receive(&self) -> Result<Option<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(source) => Err(TransportError::Receive { topic: self.topic.clone(), source }),
        }
    }

    /// Consumes pending wake-ups (call before draining with [`Self::receive`], so that no
    /// notification for a sample not yet taken is lost).
    pub fn clear_notifications(&self) -> Result<()> {
        self.listener
            .try_wait(|_| {})
            .map_err(|source| TransportError::Listen { topic: self.topic.clone(), source })?;
        Ok(())
    }

    /// Blocks until a sample arrives, the timeout passes or shutdown is requested.
    pub fn receive_timeout(&self, timeout: Duration) -> Result<Option<T>> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(v) = self.receive()? {
                return Ok(Some(v));
            }
            // Wake-ups are consumed only when the queue is empty, then the queue is checked
            // again: a sample that arrives in between is taken, a later one notifies.
            self.clear_notifications()?;
            if let Some(v) = self.receive()? {
                return Ok(Some(v));
            }
            let now = std::time::Instant::now();
            if now >= deadline || shutdown_requested() {
                return Ok(None);
            }
            // Interrupted by a signal: the loop re-checks the shutdown latch.
            let _ = self.listener.timed_wait(|_| {}, (deadline - now).min(Duration::from_millis(200)));
            if let Some(v) = self.receive()? {
                return Ok(Some(v));
            }
        }
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}

impl<T: MetaSample> Pending for SampleSubscriber<T> {
    fn clear_notifications(&self) -> Result<()> {
        SampleSubscriber::clear_notifications(self)
    }
    fn has_pending(&self) -> Result<bool> {
        self.subscriber.has_samples().map_err(|source| TransportError::Queue { topic: self.topic.clone(), source })
    }
}
