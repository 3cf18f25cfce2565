//! iceoryx2 plumbing shared by every process of the pipeline.
//!
//! - [`Transport::open`]: one node per process, in the config's domain (an iceoryx2 prefix, so
//!   two pipelines never see each other), after removing what dead processes left behind.
//! - [`SamplePublisher`] / [`SampleSubscriber`]: the fixed-layout samples of [`crate::samples`],
//!   each topic a publish-subscribe service paired with an event service of the same name so
//!   that subscribers block in a [`Waiter`] instead of spinning.
//! - [`FramePublisher`] / [`FrameSubscriber`]: frames as a `[u8]` payload with [`FrameHeader`] as
//!   user header, loaned and written in place; the service is sized explicitly (subscribers,
//!   queue, borrowed and loaned samples) because every slot is a whole frame of /dev/shm.
//! - [`shutdown_requested`]: SIGINT/SIGTERM latch so that loops end cleanly.
//! - [`StageEvent`]: life-cycle events (ready, end of stream, drained) on the control topic.

use std::cell::Cell;
use std::fmt::Debug;
use std::marker::PhantomData;
use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;
use std::time::Duration;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::config::PipelineConfig;
use crate::cpu_latency::CpuLatencyRequest;
use crate::samples::{ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState, SampleMeta};

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("iceoryx2: {what}: {detail}")]
    Ipc { what: String, detail: String },
    #[error(
        "frame of {len} bytes does not fit the frame topic (sized for {max} bytes; raise capture.max_frame_bytes)"
    )]
    FrameTooLarge { len: usize, max: usize },
    #[error("{0}")]
    Invalid(String),
}

fn ipc_err(what: impl Into<String>, e: impl Debug) -> TransportError {
    TransportError::Ipc { what: what.into(), detail: format!("{e:?}") }
}

pub type Result<T, E = TransportError> = std::result::Result<T, E>;

// ---------------------------------------------------------------------------------------------
// Shutdown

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
fn install_shutdown_handler(node: &Node<ipc::Service>) {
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

// ---------------------------------------------------------------------------------------------
// Samples with metadata

/// A fixed-layout sample that carries [`SampleMeta`].
pub trait MetaSample: Debug + Copy + ZeroCopySend + 'static {
    fn meta(&self) -> &SampleMeta;
    fn meta_mut(&mut self) -> &mut SampleMeta;
}

macro_rules! impl_meta_sample {
    ($($t:ty),*) => {$(
        impl MetaSample for $t {
            fn meta(&self) -> &SampleMeta { &self.meta }
            fn meta_mut(&mut self) -> &mut SampleMeta { &mut self.meta }
        }
    )*};
}
impl_meta_sample!(PoseLandmarks, HandLandmarks, ArmAngles, MotorGoals, RobotState);

/// Stage life-cycle event on the control topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("mimic::StageEvent")]
#[repr(C)]
pub struct StageEvent {
    pub meta: SampleMeta,
    /// A [`Stage`] discriminant.
    pub stage: u8,
    /// A [`StageEventKind`] discriminant.
    pub kind: u8,
    pub _reserved: [u8; 6],
    /// Process id of the stage (to tell a restarted process from its predecessor).
    pub pid: u32,
    pub _reserved2: u32,
}
impl_meta_sample!(StageEvent);

/// The processes of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Stage {
    Capture = 1,
    Pose = 2,
    Hands = 3,
    Reconstruct = 4,
    Motors = 5,
    Recorder = 6,
    Replay = 7,
}

impl Stage {
    pub const ALL: [Stage; 7] =
        [Stage::Capture, Stage::Pose, Stage::Hands, Stage::Reconstruct, Stage::Motors, Stage::Recorder, Stage::Replay];
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u8 == v)
    }
    pub fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Pose => "pose",
            Stage::Hands => "hands",
            Stage::Reconstruct => "reconstruct",
            Stage::Motors => "motors",
            Stage::Recorder => "recorder",
            Stage::Replay => "replay",
        }
    }
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StageEventKind {
    /// Every port is created: the stage takes input from now on.
    Ready = 1,
    /// A finite source published its last frame; `meta.frame_id` is that frame.
    EndOfStream = 2,
    /// The stage has published its output for the last frame (`meta.frame_id`).
    Drained = 3,
}

impl StageEventKind {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Ready),
            2 => Some(Self::EndOfStream),
            3 => Some(Self::Drained),
            _ => None,
        }
    }
}

impl StageEvent {
    pub fn new(stage: Stage, kind: StageEventKind, frame_id: u64) -> Self {
        Self {
            meta: SampleMeta { frame_id, ..SampleMeta::default() },
            stage: stage as u8,
            kind: kind as u8,
            pid: std::process::id(),
            ..Self::default()
        }
    }
    pub fn stage(&self) -> Option<Stage> {
        Stage::from_u8(self.stage)
    }
    pub fn kind(&self) -> Option<StageEventKind> {
        StageEventKind::from_u8(self.kind)
    }
}

// ---------------------------------------------------------------------------------------------
// Node

/// What a sample publisher does when a subscriber's queue is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// That subscriber misses the sample (live pipeline: nobody waits for a slow reader).
    DropWhenFull,
    /// Wait until the subscriber takes one (lossless replay); a send fails after
    /// `stall_timeout` without progress.
    WaitWhenFull { stall_timeout: Duration },
}

/// Publishers and subscribers the control topic allows (every process has one of each).
const CONTROL_MAX_PORTS: usize = 16;

/// The iceoryx2 node of one process plus the pipeline config it was opened with.
pub struct Transport {
    node: Node<ipc::Service>,
    cfg: PipelineConfig,
    /// `ipc.cpu_dma_latency_us`, held while the process is in the pipeline.
    cpu_latency: Option<CpuLatencyRequest>,
}

/// The iceoryx2 config of a domain: defaults (no config file search, no warning) with the
/// domain as prefix of every resource.
pub fn iceoryx2_config(domain: &str) -> Result<Config> {
    let mut cfg = Config::default();
    let prefix = format!("{domain}_");
    cfg.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| ipc_err(format!("domain {domain:?} as prefix"), e))?;
    cfg.global.node.cleanup_dead_nodes_on_creation = true;
    cfg.global.service.cleanup_dead_nodes_on_open = true;
    Ok(cfg)
}

/// Holds the PM QoS request `ipc.cpu_dma_latency_us` asks for (-1: none). Failing to (no write
/// access to the device) only costs wake-up latency: logged, not an error.
fn request_cpu_latency(latency_us: i32) -> Option<CpuLatencyRequest> {
    if latency_us < 0 {
        return None;
    }
    match CpuLatencyRequest::hold(latency_us) {
        Ok(r) => {
            tracing::debug!(latency_us, "holding a CPU wake-up latency request");
            Some(r)
        }
        Err(e) => {
            tracing::info!(
                "ipc.cpu_dma_latency_us = {latency_us} not applied ({}: {e}; it needs write access, root by \
                 default): wake-ups follow the kernel's idle policy",
                crate::cpu_latency::DEVICE
            );
            None
        }
    }
}

/// Removes the resources of every dead node in `domain` (a process killed with -9 leaves its
/// shared memory and service registrations behind). Returns how many dead nodes were cleaned.
pub fn cleanup_dead_nodes(domain: &str) -> Result<usize> {
    let cfg = iceoryx2_config(domain)?;
    let mut cleaned = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ipc_err("listing nodes", e))?;
    Ok(cleaned)
}

impl Transport {
    /// Creates this process's node `name` in the config's domain, after cleaning up dead nodes,
    /// and installs the SIGINT/SIGTERM latch.
    pub fn open(cfg: &PipelineConfig, name: &str) -> Result<Self> {
        // iceoryx2 logs at info by default; our processes log through tracing.
        set_log_level_from_env_or(LogLevel::Error);
        let ice = iceoryx2_config(&cfg.ipc.domain)?;
        cleanup_dead_nodes(&cfg.ipc.domain)?;
        let node_name = NodeName::new(name).map_err(|e| ipc_err(format!("node name {name:?}"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&ice)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|e| ipc_err(format!("creating node {name:?} in domain {:?}", cfg.ipc.domain), e))?;
        install_shutdown_handler(&node);
        let cpu_latency = request_cpu_latency(cfg.ipc.cpu_dma_latency_us);
        Ok(Self { node, cfg: cfg.clone(), cpu_latency })
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// The CPU wake-up latency this process holds a request for (`ipc.cpu_dma_latency_us`);
    /// `None`: no request (-1, or no access to the device).
    pub fn cpu_latency_request_us(&self) -> Option<i32> {
        self.cpu_latency.as_ref().map(CpuLatencyRequest::latency_us)
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    fn service_name(topic: &str) -> Result<ServiceName> {
        ServiceName::new(topic).map_err(|e| ipc_err(format!("topic name {topic:?}"), e))
    }

    /// The control topic: every process publishes and most subscribe.
    fn is_control(&self, topic: &str) -> bool {
        topic == self.cfg.topics.control
    }

    fn event_ports(&self, topic: &str) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        let max = if self.is_control(topic) { CONTROL_MAX_PORTS } else { self.cfg.ipc.max_subscribers };
        self.node
            .service_builder(&Self::service_name(topic)?)
            .event()
            .max_listeners(max + 2)
            .max_notifiers(if self.is_control(topic) { CONTROL_MAX_PORTS } else { 4 })
            .max_nodes(max + 8) // as the publish-subscribe service of the same name: iceoryx2 checks them against each other
            .open_or_create()
            .map_err(|e| ipc_err(format!("event service {topic:?}"), e))
    }

    fn sample_service<T: MetaSample>(&self, topic: &str) -> Result<PubSubFactory<ipc::Service, T, ()>> {
        let ipc_cfg = &self.cfg.ipc;
        let (publishers, subscribers) =
            if self.is_control(topic) { (CONTROL_MAX_PORTS, CONTROL_MAX_PORTS) } else { (2, ipc_cfg.max_subscribers) };
        self.node
            .service_builder(&Self::service_name(topic)?)
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .max_nodes(publishers.max(subscribers) + 8)
            .subscriber_max_buffer_size(ipc_cfg.sample_queue.max(ipc_cfg.recorder_sample_queue))
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            // No overwriting: a full queue is the publisher's decision (`Delivery`), so that a
            // replay can wait for a slow subscriber while the live pipeline never does. The
            // control topic (events nobody must wait on) overwrites its oldest.
            .enable_safe_overflow(self.is_control(topic))
            .open_or_create()
            .map_err(|e| ipc_err(format!("publish-subscribe service {topic:?}"), e))
    }

    /// Publisher of a fixed-layout sample topic for the live pipeline: a subscriber whose queue
    /// is full misses the sample (it shows as a frame-id gap), nobody waits.
    pub fn sample_publisher<T: MetaSample>(&self, topic: &str) -> Result<SamplePublisher<T>> {
        self.sample_publisher_with(topic, Delivery::DropWhenFull)
    }

    /// Publisher of a fixed-layout sample topic with the given delivery (e.g.
    /// [`Delivery::WaitWhenFull`] for a lossless replay).
    pub fn sample_publisher_with<T: MetaSample>(&self, topic: &str, delivery: Delivery) -> Result<SamplePublisher<T>> {
        let service = self.sample_service::<T>(topic)?;
        let builder = service.publisher_builder().max_loaned_samples(2);
        let builder = match delivery {
            Delivery::DropWhenFull => builder.backpressure_strategy(BackpressureStrategy::DiscardData),
            Delivery::WaitWhenFull { stall_timeout } => builder
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                // iceoryx2 retries with an adaptive wait (yield, then sleeps); a subscriber that
                // takes nothing for `stall_timeout` (e.g. killed) fails the send instead of
                // blocking forever; a shutdown request stops waiting.
                .set_backpressure_handler(move |info: &BackpressureInfo| {
                    if shutdown_requested() {
                        BackpressureAction::DiscardData
                    } else if info.elapsed_time > stall_timeout {
                        BackpressureAction::DiscardDataAndFail
                    } else {
                        BackpressureAction::Retry
                    }
                }),
        };
        let publisher = builder.create().map_err(|e| ipc_err(format!("publisher on {topic:?}"), e))?;
        let notifier = self
            .event_ports(topic)?
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err(format!("notifier on {topic:?}"), e))?;
        Ok(SamplePublisher {
            topic: topic.to_string(),
            service,
            publisher,
            notifier,
            count_undelivered: delivery != Delivery::DropWhenFull,
            undelivered: Cell::new(0),
        })
    }

    /// Subscriber of a fixed-layout sample topic with a queue of `queue` samples (the oldest is
    /// overwritten when the subscriber falls behind).
    pub fn sample_subscriber<T: MetaSample>(&self, topic: &str, queue: usize) -> Result<SampleSubscriber<T>> {
        let service = self.sample_service::<T>(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(queue.max(1))
            .create()
            .map_err(|e| ipc_err(format!("subscriber on {topic:?}"), e))?;
        let listener = self
            .event_ports(topic)?
            .listener_builder()
            .create()
            .map_err(|e| ipc_err(format!("listener on {topic:?}"), e))?;
        Ok(SampleSubscriber { topic: topic.to_string(), subscriber, listener, _t: PhantomData })
    }

    fn frame_service(&self) -> Result<PubSubFactory<ipc::Service, [u8], FrameHeader>> {
        let ipc_cfg = &self.cfg.ipc;
        let topic = &self.cfg.topics.frames;
        self.node
            .service_builder(&Self::service_name(topic)?)
            .publish_subscribe::<[u8]>()
            .user_header::<FrameHeader>()
            .max_publishers(1)
            .max_subscribers(ipc_cfg.max_subscribers)
            .max_nodes(ipc_cfg.max_subscribers + 8)
            .subscriber_max_buffer_size(ipc_cfg.frame_queue.max(ipc_cfg.recorder_frame_queue))
            // Two: `receive_latest` holds one frame while it takes the next.
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| ipc_err(format!("frame service {topic:?}"), e))
    }

    /// Publisher of frames of at most `max_frame_bytes` (each slot of shared memory is that big).
    pub fn frame_publisher(&self, max_frame_bytes: usize) -> Result<FramePublisher> {
        if max_frame_bytes == 0 || max_frame_bytes > self.cfg.capture.max_frame_bytes {
            return Err(TransportError::FrameTooLarge { len: max_frame_bytes, max: self.cfg.capture.max_frame_bytes });
        }
        let topic = &self.cfg.topics.frames;
        let service = self.frame_service()?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(max_frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| ipc_err(format!("frame publisher on {topic:?}"), e))?;
        let notifier = self
            .event_ports(topic)?
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err(format!("notifier on {topic:?}"), e))?;
        Ok(FramePublisher { service, publisher, notifier, max_frame_bytes })
    }

    /// Subscriber of frames with a queue of `queue` frames.
    pub fn frame_subscriber(&self, queue: usize) -> Result<FrameSubscriber> {
        let topic = &self.cfg.topics.frames;
        let subscriber = self
            .frame_service()?
            .subscriber_builder()
            .buffer_size(queue.max(1))
            .create()
            .map_err(|e| ipc_err(format!("frame subscriber on {topic:?}"), e))?;
        let listener = self
            .event_ports(topic)?
            .listener_builder()
            .create()
            .map_err(|e| ipc_err(format!("listener on {topic:?}"), e))?;
        Ok(FrameSubscriber { subscriber, listener })
    }

    /// Publisher of this process's life-cycle events.
    pub fn control_publisher(&self, stage: Stage) -> Result<ControlPublisher> {
        Ok(ControlPublisher { stage, publisher: self.sample_publisher(&self.cfg.topics.control)? })
    }

    pub fn control_subscriber(&self) -> Result<SampleSubscriber<StageEvent>> {
        self.sample_subscriber(&self.cfg.topics.control, self.cfg.ipc.recorder_sample_queue)
    }
}

// ---------------------------------------------------------------------------------------------
// Sample ports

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
    /// Writes `value` into a loaned slot, stamps `meta.published_ns` and wakes the subscribers.
    /// Returns the stamp.
    pub fn publish(&self, value: &T) -> Result<u64> {
        let sample = self.publisher.loan_uninit().map_err(|e| ipc_err(format!("loan on {:?}", self.topic), e))?;
        let mut sample = sample.write_payload(*value);
        let published_ns = crate::clock::monotonic_ns();
        sample.payload_mut().meta_mut().published_ns = published_ns;
        let recipients = sample.send().map_err(|e| ipc_err(format!("send on {:?}", self.topic), e))?;
        self.notifier.notify().map_err(|e| ipc_err(format!("notify on {:?}", self.topic), e))?;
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
        self.notifier.notify().map_err(|e| ipc_err(format!("notify on {:?}", self.topic), e))?;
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
    /// The next queued sample, copied out of shared memory (they are small), or None.
    pub fn receive(&self) -> Result<Option<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(ipc_err(format!("receive on {:?}", self.topic), e)),
        }
    }

    /// Consumes pending wake-ups (call before draining with [`Self::receive`], so that no
    /// notification for a sample not yet taken is lost).
    pub fn clear_notifications(&self) -> Result<()> {
        self.listener.try_wait(|_| {}).map_err(|e| ipc_err(format!("listener on {:?}", self.topic), e))?;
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
        self.subscriber.has_samples().map_err(|e| ipc_err(format!("queue of {:?}", self.topic), e))
    }
}

/// Publishes this process's [`StageEvent`]s.
pub struct ControlPublisher {
    stage: Stage,
    publisher: SamplePublisher<StageEvent>,
}

impl ControlPublisher {
    pub fn send(&self, kind: StageEventKind, frame_id: u64) -> Result<()> {
        self.publisher.publish(&StageEvent::new(self.stage, kind, frame_id)).map(|_| ())
    }
}

/// How a processing stage learns that a finite source ended and tells the launcher it has
/// drained: it watches the control topic for the source's end-of-stream (capture or replay)
/// and reports [`StageEventKind::Drained`] once its output for the last frame is out, or once
/// it has been idle for `idle_grace` after the end (the last frame may have been dropped).
pub struct EndOfStreamWatch {
    control: SampleSubscriber<StageEvent>,
    publisher: ControlPublisher,
    // Cells: the control listener stays attached to a wait set (a shared borrow) while the
    // loop updates the watch.
    end_frame: Cell<Option<u64>>,
    end_seen_at: Cell<Option<std::time::Instant>>,
    last_activity: Cell<std::time::Instant>,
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
            last_activity: Cell::new(std::time::Instant::now()),
            reported: Cell::new(false),
            idle_grace,
        })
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
    /// Wake-ups are consumed by [`Waiter::wait_for`] (the watch is a [`Pending`] input).
    pub fn poll(&self) -> Result<()> {
        while let Some(ev) = self.control.receive()? {
            let from_source = matches!(ev.stage(), Some(Stage::Capture | Stage::Replay));
            match ev.kind() {
                Some(StageEventKind::EndOfStream) if from_source => {
                    self.end_frame.set(Some(ev.meta.frame_id));
                    self.end_seen_at.set(Some(std::time::Instant::now()));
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
        self.last_activity.set(std::time::Instant::now());
        match self.end_frame.get() {
            Some(end) if frame_id >= end => self.report(end),
            _ => Ok(()),
        }
    }

    /// Call when a frame with the end-of-stream flag was processed (no control event needed).
    pub fn end_seen_in_frame(&self, frame_id: u64) -> Result<()> {
        if self.end_frame.get().is_none() {
            self.end_frame.set(Some(frame_id));
            self.end_seen_at.set(Some(std::time::Instant::now()));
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

// ---------------------------------------------------------------------------------------------
// Frame ports

pub struct FramePublisher {
    service: PubSubFactory<ipc::Service, [u8], FrameHeader>,
    publisher: Publisher<ipc::Service, [u8], FrameHeader>,
    notifier: Notifier<ipc::Service>,
    max_frame_bytes: usize,
}

impl FramePublisher {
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
        let mut sample = self.publisher.loan_slice_uninit(len).map_err(|e| ipc_err("frame loan", e))?;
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
        header.published_ns = crate::clock::monotonic_ns();
        *sample.user_header_mut() = header;
        sample.send().map_err(|e| ipc_err("frame send", e))?;
        self.notifier.notify().map_err(|e| ipc_err("frame notify", e))?;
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
    subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
    listener: Listener<ipc::Service>,
}

impl FrameSubscriber {
    /// The next queued frame (header via `user_header()`, pixels via `payload()`), or None.
    /// At most two frames may be borrowed at a time.
    pub fn receive(&self) -> Result<Option<FrameSample>> {
        self.subscriber.receive().map_err(|e| ipc_err("frame receive", e))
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
        self.listener.try_wait(|_| {}).map_err(|e| ipc_err("frame listener", e))?;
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
        self.subscriber.has_samples().map_err(|e| ipc_err("frame queue", e))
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

// ---------------------------------------------------------------------------------------------
// A frame-processing stage (pose, hands)

/// Counts of a [`serve_frames`] run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStageStats {
    pub processed: u64,
    /// Frames skipped because a newer one was already queued (the stage was busy).
    pub skipped: u64,
    pub failed: u64,
}

/// The loop of a stage that turns each frame into one sample: blocks for frames, always takes
/// the newest (older queued ones are skipped and counted), calls `process` on the pixels in
/// shared memory, stamps the sample's meta (frame id, capture, received) and publishes it on
/// `output_topic`. A `process` error is logged by the caller's closure and skips the frame.
/// Returns at SIGINT/SIGTERM.
pub fn serve_frames<T: MetaSample, E: std::fmt::Display>(
    transport: &Transport,
    stage: Stage,
    output_topic: &str,
    mut process: impl FnMut(&FrameHeader, &[u8]) -> std::result::Result<T, E>,
    mut on_error: impl FnMut(&FrameHeader, E),
) -> Result<FrameStageStats> {
    let frames = transport.frame_subscriber(transport.config().ipc.frame_queue)?;
    let output = transport.sample_publisher::<T>(output_topic)?;
    let eos = EndOfStreamWatch::new(transport, stage, Duration::from_millis(500))?;
    let waiter = Waiter::new()?;
    let _g = [waiter.attach(frames.listener())?, waiter.attach(eos.listener())?];
    eos.send_ready()?;
    let mut stats = FrameStageStats::default();
    loop {
        let wake = waiter.wait_for(&[&frames, &eos], Duration::from_millis(200))?;
        if wake == Wake::Shutdown {
            return Ok(stats);
        }
        eos.poll()?;
        let Some((frame, skipped)) = frames.receive_latest()? else {
            if wake == Wake::Timeout {
                eos.on_idle()?;
            }
            continue;
        };
        let received_ns = crate::clock::monotonic_ns();
        stats.skipped += skipped;
        let header = *frame.user_header();
        // The pixels only: a source JPEG after them is for the recorder.
        let len = header.pixels_len().min(frame.payload().len());
        match process(&header, &frame.payload()[..len]) {
            Ok(mut sample) => {
                drop(frame); // the slot goes back before we publish
                let meta = sample.meta_mut();
                meta.frame_id = header.frame_id;
                meta.capture_ns = header.capture_ns;
                meta.received_ns = received_ns;
                output.publish(&sample)?;
                stats.processed += 1;
            }
            Err(e) => {
                drop(frame);
                stats.failed += 1;
                on_error(&header, e);
            }
        }
        if header.end_of_stream != 0 {
            eos.end_seen_in_frame(header.frame_id)?;
        } else {
            eos.after_output(header.frame_id)?;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Waiting

/// An input a [`Waiter`] blocks on: a subscriber whose listener is attached to it.
pub trait Pending {
    /// Consumes the listener's pending wake-ups (a few microseconds: socket reads).
    fn clear_notifications(&self) -> Result<()>;
    /// Whether samples are queued now.
    fn has_pending(&self) -> Result<bool>;
}

/// Result of [`Waiter::wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// At least one attached listener was notified: drain its subscriber.
    Notified,
    /// The timeout passed with no notification.
    Timeout,
    /// SIGINT/SIGTERM arrived: end the loop.
    Shutdown,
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
            .map_err(|e| ipc_err("creating wait set", e))?;
        Ok(Self { waitset })
    }

    /// Attaches a listener; it stays attached while the guard lives.
    pub fn attach<'w, 'a>(&'w self, listener: &'a Listener<ipc::Service>) -> Result<WaiterGuard<'w, 'a>> {
        self.waitset.attach_notification(listener).map_err(|e| ipc_err("attaching listener to wait set", e))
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
                Err(e) => return Err(ipc_err("waiting on wait set", e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::parse_toml;
    use crate::samples::PixelFormat;

    fn test_config(tag: &str) -> PipelineConfig {
        let text =
            std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/pipeline.toml"))
                .unwrap();
        let mut cfg: PipelineConfig = parse_toml(&text, std::path::Path::new("pipeline.toml")).unwrap();
        cfg.ipc.domain = format!("t{}_{tag}", std::process::id());
        cfg.capture.max_frame_bytes = 64 * 48 * 3;
        cfg
    }

    #[test]
    fn samples_travel_between_nodes_and_wake_the_waiter() {
        let cfg = test_config("s");
        let a = Transport::open(&cfg, "pub").unwrap();
        let b = Transport::open(&cfg, "sub").unwrap();
        let sub = b.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, 4).unwrap();
        let publisher = a.sample_publisher::<PoseLandmarks>(&cfg.topics.pose).unwrap();
        assert_eq!(publisher.subscriber_count(), 1);

        let waiter = Waiter::new().unwrap();
        let _guard = waiter.attach(sub.listener()).unwrap();
        assert_eq!(waiter.wait(Duration::from_millis(20)).unwrap(), Wake::Timeout);

        let mut pose = PoseLandmarks::default();
        pose.meta.frame_id = 41;
        pose.person_present = 1;
        let stamp = publisher.publish(&pose).unwrap();
        assert_eq!(waiter.wait(Duration::from_secs(5)).unwrap(), Wake::Notified);
        sub.clear_notifications().unwrap();
        let got = sub.receive().unwrap().expect("sample");
        assert_eq!(got.meta.frame_id, 41);
        assert_eq!(got.meta.published_ns, stamp);
        assert!(sub.receive().unwrap().is_none());
    }

    #[test]
    fn wait_for_sees_queued_samples_and_loses_no_wake_up() {
        let cfg = test_config("w");
        let t = Transport::open(&cfg, "waitfor").unwrap();
        let sub = t.sample_subscriber::<ArmAngles>(&cfg.topics.angles, 4).unwrap();
        let publisher = t.sample_publisher::<ArmAngles>(&cfg.topics.angles).unwrap();
        let waiter = Waiter::new().unwrap();
        let _guard = waiter.attach(sub.listener()).unwrap();
        let short = Duration::from_millis(20);
        assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Timeout);

        // Two queued, one taken: the second is still reported although its wake-up was consumed.
        publisher.publish(&ArmAngles::default()).unwrap();
        publisher.publish(&ArmAngles::default()).unwrap();
        assert_eq!(waiter.wait_for(&[&sub], Duration::from_secs(5)).unwrap(), Wake::Notified);
        assert!(sub.receive().unwrap().is_some());
        assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Notified);
        assert!(sub.receive().unwrap().is_some());
        // Drained and wake-ups consumed: no spurious wake (a spinning loop would show here).
        assert_eq!(waiter.wait_for(&[&sub], short).unwrap(), Wake::Timeout);
        // A sample published after the check wakes the next wait.
        publisher.publish(&ArmAngles::default()).unwrap();
        assert_eq!(waiter.wait(Duration::from_secs(5)).unwrap(), Wake::Notified);
        assert!(sub.receive().unwrap().is_some());
    }

    /// A subscriber with a queue of 2 that starts reading only after the publisher is done:
    /// the live publisher's extra samples are lost, the waiting publisher loses none.
    #[test]
    fn wait_when_full_delivers_every_sample_to_a_slow_subscriber() {
        for (delivery, tag) in
            [(Delivery::DropWhenFull, "dd"), (Delivery::WaitWhenFull { stall_timeout: Duration::from_secs(10) }, "dw")]
        {
            let cfg = test_config(tag);
            let sub_transport = Transport::open(&cfg, "slow").unwrap();
            let sub = sub_transport.sample_subscriber::<ArmAngles>(&cfg.topics.angles, 2).unwrap();
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            // The publisher stays until the reader is done: its samples die with it.
            let (exit_tx, exit_rx) = std::sync::mpsc::channel::<()>();
            // iceoryx2 connects lazily: the subscriber attaches to a new publisher's queue when it
            // next looks at its own, and until then a full queue cannot hold the publisher back
            // (what `SamplePublisher::wake_subscribers` is for). The reader looks once after the
            // publisher exists, as `mimic replay`'s subscribers do on its wake-up.
            let (created_tx, created_rx) = std::sync::mpsc::channel::<()>();
            let (attached_tx, attached_rx) = std::sync::mpsc::channel::<()>();
            let pub_cfg = cfg.clone();
            let publisher_thread = std::thread::spawn(move || {
                let t = Transport::open(&pub_cfg, "fast").unwrap();
                let p = t.sample_publisher_with::<ArmAngles>(&pub_cfg.topics.angles, delivery).unwrap();
                p.wake_subscribers().unwrap();
                created_tx.send(()).unwrap();
                attached_rx.recv_timeout(Duration::from_secs(20)).unwrap();
                for id in 0..20 {
                    let mut a = ArmAngles::default();
                    a.meta.frame_id = id;
                    p.publish(&a).unwrap();
                }
                done_tx.send(()).unwrap();
                let _ = exit_rx.recv_timeout(Duration::from_secs(20));
            });
            created_rx.recv_timeout(Duration::from_secs(20)).unwrap();
            assert!(sub.receive().unwrap().is_none(), "nothing published yet");
            attached_tx.send(()).unwrap();
            let mut ids = Vec::new();
            let deadline = std::time::Instant::now() + Duration::from_secs(20);
            if delivery == Delivery::DropWhenFull {
                done_rx.recv_timeout(Duration::from_secs(20)).unwrap();
            }
            while ids.len() < 20 && std::time::Instant::now() < deadline {
                match sub.receive().unwrap() {
                    Some(a) => ids.push(a.meta.frame_id),
                    None if done_rx.try_recv().is_ok() || delivery == Delivery::DropWhenFull => {
                        if sub.receive().unwrap().is_none() {
                            break;
                        }
                    }
                    None => std::thread::sleep(Duration::from_millis(2)),
                }
            }
            while let Some(a) = sub.receive().unwrap() {
                ids.push(a.meta.frame_id);
            }
            exit_tx.send(()).unwrap();
            publisher_thread.join().unwrap();
            match delivery {
                Delivery::DropWhenFull => assert_eq!(ids, vec![0, 1], "the live publisher drops beyond the queue"),
                Delivery::WaitWhenFull { .. } => assert_eq!(ids, (0..20).collect::<Vec<_>>()),
            }
        }
    }

    #[test]
    fn domains_are_isolated() {
        let cfg_a = test_config("ia");
        let cfg_b = test_config("ib");
        let a = Transport::open(&cfg_a, "a").unwrap();
        let b = Transport::open(&cfg_b, "b").unwrap();
        let sub_b = b.sample_subscriber::<ArmAngles>(&cfg_b.topics.angles, 4).unwrap();
        let pub_a = a.sample_publisher::<ArmAngles>(&cfg_a.topics.angles).unwrap();
        assert_eq!(pub_a.subscriber_count(), 0);
        pub_a.publish(&ArmAngles::default()).unwrap();
        assert!(sub_b.receive_timeout(Duration::from_millis(50)).unwrap().is_none());
    }

    #[test]
    fn frames_are_written_in_place_with_header() {
        let cfg = test_config("f");
        let t = Transport::open(&cfg, "frames").unwrap();
        let sub = t.frame_subscriber(2).unwrap();
        let publisher = t.frame_publisher(cfg.capture.max_frame_bytes).unwrap();
        let header = FrameHeader {
            frame_id: 3,
            capture_ns: 99,
            width: 64,
            height: 48,
            stride: 64 * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            end_of_stream: 1,
            ..FrameHeader::default()
        };
        let sent = publisher
            .publish_with(header, |px| {
                for (i, b) in px.iter_mut().enumerate() {
                    *b = (i % 251) as u8;
                }
                Ok::<(), ()>(())
            })
            .unwrap()
            .unwrap();
        let frame = sub.receive().unwrap().expect("frame");
        assert_eq!(*frame.user_header(), sent);
        assert_eq!(frame.payload().len(), 64 * 48 * 3);
        assert!(frame.payload().iter().enumerate().all(|(i, b)| *b == (i % 251) as u8));
        drop(frame);

        // A failing fill sends nothing; an oversized frame is a clear error.
        assert_eq!(publisher.publish_with(header, |_| Err("decode failed")).unwrap(), Err("decode failed"));
        assert!(sub.receive().unwrap().is_none());
        let big = FrameHeader { height: 4800, ..header };
        assert!(matches!(publisher.publish_with(big, |_| Ok::<(), ()>(())), Err(TransportError::FrameTooLarge { .. })));
    }

    #[test]
    fn stage_events_round_trip() {
        let ev = StageEvent::new(Stage::Reconstruct, StageEventKind::Drained, 12);
        assert_eq!(ev.stage(), Some(Stage::Reconstruct));
        assert_eq!(ev.kind(), Some(StageEventKind::Drained));
        assert_eq!(Stage::from_name("motors"), Some(Stage::Motors));
        assert_eq!(StageEventKind::from_u8(9), None);
    }
}
