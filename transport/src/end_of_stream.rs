//! [`EndOfStreamWatch`]: how a processing stage learns that a finite source ended and tells the
//! launcher it has drained.

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use crate::control::{ControlPublisher, Stage, StageEvent, StageEventKind};
use crate::error::Result;
use crate::node::Transport;
use crate::ports::SampleSubscriber;
use crate::waiter::Pending;

/// Watches the control topic for the source's end of stream (capture or replay) and reports
/// [`StageEventKind::Drained`] once the stage's output for the last frame is out, or once it
/// has been idle for `idle_grace` after the end (the last frame may have been dropped).
pub struct EndOfStreamWatch {
    control: SampleSubscriber<StageEvent>,
    publisher: ControlPublisher,
    // Cells: the control listener stays attached to a wait set (a shared borrow) while the
    // loop updates the watch.
    end_frame: Cell<Option<u64>>,
    end_seen_at: Cell<Option<Instant>>,
    last_activity: Cell<Instant>,
    reported: Cell<bool>,
    idle_grace: Duration,
}

impl EndOfStreamWatch {
    pub fn new(transport: &Transport, stage: Stage, idle_grace: Duration) -> Result<Self> {
        Ok(Self {
            control: transport.control_subscriber()?,
            publisher: transport.control_publisher(stage)?,
            end_frame: Cell::new(None),
            end_seen_at: Cell::new(None),
            last_activity: Cell::new(Instant::now()),
            reported: Cell::new(false),
            idle_grace,
        })
    }

    /// Publishes another life-cycle event of this stage on the control topic.
    pub fn send(&self, kind: StageEventKind, frame_id: u64) -> Result<()> {
        self.publisher.send(kind, frame_id)
    }

    /// Announces that the stage is ready (all ports exist).
    pub fn send_ready(&self) -> Result<()> {
        self.publisher.send(StageEventKind::Ready, 0)
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.control.listener()
    }

    /// The source's last frame, once known.
    pub fn end_frame(&self) -> Option<u64> {
        self.end_frame.get()
    }

    /// Takes control events: a source's end of stream arms the watch; a source that starts
    /// again (ready) disarms it, so the stage serves the next run too.
    /// Wake-ups are consumed by [`crate::Waiter::wait_for`] (the watch is a [`Pending`] input).
    pub fn poll(&self) -> Result<()> {
        while let Some(ev) = self.control.receive()? {
            let from_source = matches!(ev.stage(), Some(Stage::Capture | Stage::Replay));
            match ev.kind() {
                Some(StageEventKind::EndOfStream) if from_source => {
                    self.end_frame.set(Some(ev.meta.frame_id));
                    self.end_seen_at.set(Some(Instant::now()));
                    self.reported.set(false);
                }
                Some(StageEventKind::Ready) if from_source => {
                    self.end_frame.set(None);
                    self.end_seen_at.set(None);
                    self.reported.set(false);
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn report(&self, end: u64) -> Result<()> {
        if !self.reported.get() {
            self.reported.set(true);
            self.publisher.send(StageEventKind::Drained, end)?;
        }
        Ok(())
    }

    /// Call after publishing the output for `frame_id`; reports drained at the last frame.
    pub fn after_output(&self, frame_id: u64) -> Result<()> {
        self.last_activity.set(Instant::now());
        match self.end_frame.get() {
            Some(end) if frame_id >= end => self.report(end),
            _ => Ok(()),
        }
    }

    /// Call when a frame with the end-of-stream flag was processed (no control event needed).
    pub fn end_seen_in_frame(&self, frame_id: u64) -> Result<()> {
        if self.end_frame.get().is_none() {
            self.end_frame.set(Some(frame_id));
            self.end_seen_at.set(Some(Instant::now()));
        }
        self.after_output(frame_id)
    }

    /// Call when the stage is idle: reports drained once the end is known and nothing has
    /// arrived for `idle_grace`.
    pub fn on_idle(&self) -> Result<()> {
        if let (Some(end), Some(seen)) = (self.end_frame.get(), self.end_seen_at.get()) {
            let quiet_since = self.last_activity.get().max(seen);
            if quiet_since.elapsed() >= self.idle_grace {
                return self.report(end);
            }
        }
        Ok(())
    }
}

impl Pending for EndOfStreamWatch {
    fn clear_notifications(&self) -> Result<()> {
        self.control.clear_notifications()
    }
    fn has_pending(&self) -> Result<bool> {
        self.control.has_pending()
    }
}
