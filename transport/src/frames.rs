//! Frame ports: a frame is a `[u8]` payload (the pixels, then the source's JPEG when it has one)
//! with [`FrameHeader`] as iceoryx2 user header, loaned and written in place.

use std::mem::MaybeUninit;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use mimic_common::FrameHeader;

use crate::error::{Result, TransportError};
use crate::waiter::Pending;

pub struct FramePublisher {
    topic: String,
    service: PubSubFactory<ipc::Service, [u8], FrameHeader>,
    publisher: Publisher<ipc::Service, [u8], FrameHeader>,
    notifier: Notifier<ipc::Service>,
    max_frame_bytes: usize,
}

impl FramePublisher {
    pub(crate) fn new(
        topic: &str,
        service: PubSubFactory<ipc::Service, [u8], FrameHeader>,
        publisher: Publisher<ipc::Service, [u8], FrameHeader>,
        notifier: Notifier<ipc::Service>,
        max_frame_bytes: usize,
    ) -> Self {
        Self { topic: topic.to_string(), service, publisher, notifier, max_frame_bytes }
    }

    /// Loans a slot of `header.payload_len()` bytes, lets `fill` write the pixels (and the
    /// source JPEG after them, if the header has one) straight into shared memory, then stamps
    /// `published_ns` and sends. A `fill` error abandons the loan
    /// (nothing is sent). Returns the header as sent.
    pub fn publish_with<E>(
        &self,
        mut header: FrameHeader,
        fill: impl FnOnce(&mut [u8]) -> std::result::Result<(), E>,
    ) -> Result<std::result::Result<FrameHeader, E>> {
        let len = header.payload_len();
        if len == 0 {
            return Err(TransportError::Invalid(format!("frame header describes an empty frame: {header:?}")));
        }
        if len > self.max_frame_bytes {
            return Err(TransportError::FrameTooLarge { len, max: self.max_frame_bytes });
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|source| TransportError::Loan { topic: self.topic.clone(), source })?;
        let payload: &mut [MaybeUninit<u8>] = sample.payload_mut();
        // SAFETY: the data segment is shared memory that iceoryx2 zero-fills when it creates it
        // and that only ever holds bytes of earlier frames, so every byte is an initialised u8;
        // MaybeUninit<u8> and u8 have the same layout. Writing through &mut [u8] lets decoders
        // fill the slot directly (no intermediate buffer, no extra memset of a whole frame).
        let bytes: &mut [u8] = unsafe { &mut *(payload as *mut [MaybeUninit<u8>] as *mut [u8]) };
        if let Err(e) = fill(bytes) {
            return Ok(Err(e));
        }
        // SAFETY: see above; every byte is initialised.
        let mut sample = unsafe { sample.assume_init() };
        header.published_ns = mimic_common::clock::monotonic_ns();
        *sample.user_header_mut() = header;
        sample.send().map_err(|source| TransportError::Send { topic: self.topic.clone(), source })?;
        self.notifier.notify().map_err(|source| TransportError::Notify { topic: self.topic.clone(), source })?;
        Ok(Ok(header))
    }

    /// Publishes a frame copied from `payload` (for sources that already hold the bytes): the
    /// pixels, then the source JPEG when the header has one.
    pub fn publish_copy(&self, header: FrameHeader, payload: &[u8]) -> Result<FrameHeader> {
        if payload.len() != header.payload_len() {
            return Err(TransportError::Invalid(format!(
                "frame header says {} bytes, the payload has {}",
                header.payload_len(),
                payload.len()
            )));
        }
        self.publish_with(header, |dst| {
            dst.copy_from_slice(payload);
            Ok::<(), std::convert::Infallible>(())
        })
        .map(|r| match r {
            Ok(h) => h,
            Err(never) => match never {},
        })
    }

    pub fn max_frame_bytes(&self) -> usize {
        self.max_frame_bytes
    }

    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// A received frame: borrowed shared memory, returned to the publisher when dropped.
pub type FrameSample = Sample<ipc::Service, [u8], FrameHeader>;

pub struct FrameSubscriber {
    topic: String,
    subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
    listener: Listener<ipc::Service>,
}

impl FrameSubscriber {
    pub(crate) fn new(
        topic: &str,
        subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
        listener: Listener<ipc::Service>,
    ) -> Self {
        Self { topic: topic.to_string(), subscriber, listener }
    }

    /// The next queued frame (header via `user_header()`, pixels via `payload()`), or None.
    /// At most two frames may be borrowed at a time.
    pub fn receive(&self) -> Result<Option<FrameSample>> {
        self.subscriber.receive().map_err(|source| TransportError::Receive { topic: self.topic.clone(), source })
    }

    /// The newest queued frame, returning older ones unread; and how many were skipped.
    pub fn receive_latest(&self) -> Result<Option<(FrameSample, u64)>> {
        let mut latest = None;
        let mut skipped = 0u64;
        while let Some(s) = self.receive()? {
            if latest.is_some() {
                skipped += 1;
            }
            latest = Some(s); // the previous one is dropped (returned) here
        }
        Ok(latest.map(|s| (s, skipped)))
    }

    pub fn clear_notifications(&self) -> Result<()> {
        self.listener
            .try_wait(|_| {})
            .map_err(|source| TransportError::Listen { topic: self.topic.clone(), source })?;
        Ok(())
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

impl Pending for FrameSubscriber {
    fn clear_notifications(&self) -> Result<()> {
        FrameSubscriber::clear_notifications(self)
    }
    fn has_pending(&self) -> Result<bool> {
        self.subscriber.has_samples().map_err(|source| TransportError::Queue { topic: self.topic.clone(), source })
    }
}
