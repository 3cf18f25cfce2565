//! How NICO Mimic's processes talk to each other: iceoryx2 shared memory, and nothing else.
//!
//! What belongs here: joining a pipeline's domain ([`Transport::open`]), the ports of the
//! fixed-layout samples ([`SamplePublisher`] / [`SampleSubscriber`]) and of frames
//! ([`FramePublisher`] / [`FrameSubscriber`]), the stages' life-cycle events on the control
//! topic ([`control`]), how a processing stage learns that a finite source ended
//! ([`EndOfStreamWatch`]), blocking on several inputs at once ([`Waiter`]), the loop of a
//! frame-in, sample-out stage ([`serve_frames`]), the SIGINT/SIGTERM latch ([`shutdown`]) and
//! what a pipeline binary shares with the others ([`service`]: its `--config`/`--domain`
//! options, logging, exit code). What does not: the samples and configs themselves
//! (`mimic-common`, which builds without iceoryx2) and any stage's logic (each stage's library
//! defines a small port that its binary implements with these types).
//!
//! Modules by concern:
//! - [`node`]: one iceoryx2 node per process, in the config's domain (an iceoryx2 prefix, so two
//!   pipelines never see each other), after removing what dead processes left behind; each topic
//!   a publish-subscribe service paired with an event service of the same name, so subscribers
//!   block in a [`Waiter`] instead of spinning;
//! - [`sample`]: [`MetaSample`], the samples that carry `SampleMeta`;
//! - [`ports`]: sample publishers and subscribers, and what a publisher does when a queue is
//!   full ([`Delivery`]);
//! - [`frames`]: frames as a `[u8]` payload with `FrameHeader` as user header, loaned and
//!   written in place; the service is sized explicitly (subscribers, queue, borrowed and loaned
//!   samples) because every slot is a whole frame of /dev/shm;
//! - [`control`]: [`StageEvent`] (ready, end of stream, drained, calibration) and its publisher;
//! - [`end_of_stream`], [`waiter`], [`serve`], [`shutdown`], [`cpu_latency`], [`service`];
//! - [`shm`]: what a pipeline's topics take of /dev/shm (`mimic doctor`);
//! - [`error`]: [`TransportError`], which keeps iceoryx2's own error of each operation.

pub mod control;
pub mod cpu_latency;
pub mod end_of_stream;
pub mod error;
pub mod frames;
pub mod node;
pub mod ports;
pub mod sample;
pub mod serve;
pub mod service;
pub mod shm;
pub mod shutdown;
pub mod waiter;

pub use control::{ControlPublisher, Stage, StageEvent, StageEventKind};
pub use end_of_stream::EndOfStreamWatch;
pub use error::{Result, TransportError};
pub use frames::{FramePublisher, FrameSample, FrameSubscriber};
pub use node::{
    cleanup_dead_nodes, iceoryx2_config, live_nodes, node_census, LiveNode, NodeCensus, Transport,
    EVERY_FRAME_STALL_TIMEOUT,
};
pub use ports::{Delivery, SamplePublisher, SampleSubscriber};
pub use sample::MetaSample;
pub use serve::{serve_frames, FrameStageStats};
pub use shutdown::{request_shutdown, shutdown_requested};
pub use waiter::{Pending, Waiter, WaiterGuard, Wake};
