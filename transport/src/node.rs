//! [`Transport`]: the iceoryx2 node of one process, in the pipeline config's domain, and the
//! services (topics) its ports are built on.

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use mimic_common::config::PipelineConfig;
use mimic_common::FrameHeader;

use crate::control::{ControlPublisher, Stage, StageEvent};
use crate::cpu_latency::{self, CpuLatencyRequest};
use crate::error::{Result, TransportError};
use crate::frames::{FramePublisher, FrameSubscriber};
use crate::ports::{Delivery, SamplePublisher, SampleSubscriber};
use crate::sample::MetaSample;
use crate::shutdown::{self, shutdown_requested};

/// Publishers and subscribers the control topic allows (every process has one of each).
const CONTROL_MAX_PORTS: usize = 16;

/// With `ipc.every_frame`, how long a publisher waits for a subscriber that takes nothing
/// before the send fails (a stage that died; a live one takes its next input well within it
/// however slow the machine).
pub const EVERY_FRAME_STALL_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// iceoryx2's backpressure handler for a waiting publisher: retry until `stall_timeout` passes
/// without delivery, stop waiting on a shutdown request.
fn wait_handler(stall_timeout: std::time::Duration) -> impl Fn(&BackpressureInfo) -> BackpressureAction {
    move |info: &BackpressureInfo| {
        if shutdown_requested() {
            BackpressureAction::DiscardData
        } else if info.elapsed_time > stall_timeout {
            BackpressureAction::DiscardDataAndFail
        } else {
            BackpressureAction::Retry
        }
    }
}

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
    cfg.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|source| TransportError::Name { what: format!("domain {domain:?} as prefix"), source })?;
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
                cpu_latency::DEVICE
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
    .map_err(|source| TransportError::NodeList { source })?;
    Ok(cleaned)
}

/// The iceoryx2 nodes of a domain by state (names of the live and dead ones).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NodeCensus {
    /// Nodes of running processes (a pipeline, or a tool, in this domain).
    pub alive: Vec<String>,
    /// Nodes whose process died without cleaning up ([`cleanup_dead_nodes`] removes them).
    pub dead: Vec<String>,
    /// Nodes this user may not inspect (another user's processes).
    pub inaccessible: usize,
}

/// The nodes of `domain` and their state.
pub fn node_census(domain: &str) -> Result<NodeCensus> {
    use iceoryx2::node::NodeView;
    let cfg = iceoryx2_config(domain)?;
    let mut census = NodeCensus::default();
    let name = |d: &Option<iceoryx2::node::NodeDetails>| {
        d.as_ref().map(|d| d.name().to_string()).unwrap_or_else(|| "?".into())
    };
    Node::<ipc::Service>::list(&cfg, |state| {
        match state {
            NodeState::Alive(view) => census.alive.push(name(view.details())),
            NodeState::Dead(view) => census.dead.push(name(view.details())),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => census.inaccessible += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(|source| TransportError::NodeList { source })?;
    Ok(census)
}

/// A live process in a domain: its node's name (the stage, `launch`, `replay`, ...) and pid.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveNode {
    pub name: String,
    pub pid: i32,
}

impl std::fmt::Display for LiveNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (pid {})", self.name, self.pid)
    }
}

/// The live processes of `domain` other than this one (after removing what dead ones left
/// behind): what a second pipeline in the same domain would collide with.
pub fn live_nodes(domain: &str) -> Result<Vec<LiveNode>> {
    use iceoryx2::node::NodeView;
    set_log_level_from_env_or(LogLevel::Error);
    cleanup_dead_nodes(domain)?;
    let cfg = iceoryx2_config(domain)?;
    let own_pid = std::process::id() as i32;
    let mut nodes = Vec::new();
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Alive(view) = state {
            if let Some(details) = view.details() {
                let pid = details.process_id().value();
                if pid != own_pid {
                    nodes.push(LiveNode { name: details.name().as_str().to_string(), pid });
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|source| TransportError::NodeList { source })?;
    nodes.sort_by(|a, b| (&a.name, a.pid).cmp(&(&b.name, b.pid)));
    Ok(nodes)
}

impl Transport {
    /// Creates this process's node `name` in the config's domain, after cleaning up dead nodes,
    /// and installs the SIGINT/SIGTERM latch.
    pub fn open(cfg: &PipelineConfig, name: &str) -> Result<Self> {
        // iceoryx2 logs at info by default; our processes log through tracing.
        set_log_level_from_env_or(LogLevel::Error);
        let ice = iceoryx2_config(&cfg.ipc.domain)?;
        cleanup_dead_nodes(&cfg.ipc.domain)?;
        let node_name = NodeName::new(name)
            .map_err(|source| TransportError::Name { what: format!("node name {name:?}"), source })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&ice)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(|source| TransportError::NodeCreate {
                name: name.to_string(),
                domain: cfg.ipc.domain.clone(),
                source,
            })?;
        shutdown::install_handler(&node);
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
        ServiceName::new(topic).map_err(|source| TransportError::TopicName { topic: topic.to_string(), source })
    }

    /// The control topic: every process publishes and most subscribe.
    fn is_control(&self, topic: &str) -> bool {
        topic == self.cfg.topics.control
    }

    pub(crate) fn event_ports(&self, topic: &str) -> Result<EventFactory<ipc::Service>> {
        let max = if self.is_control(topic) { CONTROL_MAX_PORTS } else { self.cfg.ipc.max_subscribers };
        self.node
            .service_builder(&Self::service_name(topic)?)
            .event()
            .max_listeners(max + 2)
            .max_notifiers(if self.is_control(topic) { CONTROL_MAX_PORTS } else { 4 })
            .max_nodes(max + 8) // as the publish-subscribe service of the same name: iceoryx2 checks them against each other
            .open_or_create()
            .map_err(|source| TransportError::EventService { topic: topic.to_string(), source })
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
            .map_err(|source| TransportError::PubSubService { topic: topic.to_string(), source })
    }

    /// Publisher of a fixed-layout sample topic: in the live pipeline a subscriber whose queue
    /// is full misses the sample (it shows as a frame-id gap), nobody waits; with
    /// `ipc.every_frame` the publisher waits for it (the control topic never waits).
    pub fn sample_publisher<T: MetaSample>(&self, topic: &str) -> Result<SamplePublisher<T>> {
        self.sample_publisher_with(topic, self.default_delivery(topic))
    }

    /// What a full subscriber queue means for this pipeline's publishers on `topic`.
    pub fn default_delivery(&self, topic: &str) -> Delivery {
        if self.cfg.ipc.every_frame && !self.is_control(topic) {
            Delivery::WaitWhenFull { stall_timeout: EVERY_FRAME_STALL_TIMEOUT }
        } else {
            Delivery::DropWhenFull
        }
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
                .set_backpressure_handler(wait_handler(stall_timeout)),
        };
        let publisher =
            builder.create().map_err(|source| TransportError::PublisherCreate { topic: topic.to_string(), source })?;
        let notifier = self
            .event_ports(topic)?
            .notifier_builder()
            .create()
            .map_err(|source| TransportError::NotifierCreate { topic: topic.to_string(), source })?;
        Ok(SamplePublisher::new(topic, service, publisher, notifier, delivery != Delivery::DropWhenFull))
    }

    /// Subscriber of a fixed-layout sample topic with a queue of `queue` samples (the oldest is
    /// overwritten when the subscriber falls behind).
    pub fn sample_subscriber<T: MetaSample>(&self, topic: &str, queue: usize) -> Result<SampleSubscriber<T>> {
        let service = self.sample_service::<T>(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(queue.max(1))
            .create()
            .map_err(|source| TransportError::SubscriberCreate { topic: topic.to_string(), source })?;
        let listener = self
            .event_ports(topic)?
            .listener_builder()
            .create()
            .map_err(|source| TransportError::ListenerCreate { topic: topic.to_string(), source })?;
        Ok(SampleSubscriber::new(topic, subscriber, listener))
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
            // Live: a slow subscriber's oldest queued frame is overwritten (it wants the newest).
            // Every frame: no overwriting, the publisher waits (below).
            .enable_safe_overflow(!ipc_cfg.every_frame)
            .open_or_create()
            .map_err(|source| TransportError::PubSubService { topic: topic.clone(), source })
    }

    /// Publisher of frames of at most `max_frame_bytes` (each slot of shared memory is that big).
    pub fn frame_publisher(&self, max_frame_bytes: usize) -> Result<FramePublisher> {
        if max_frame_bytes == 0 || max_frame_bytes > self.cfg.capture.max_frame_bytes {
            return Err(TransportError::FrameTooLarge { len: max_frame_bytes, max: self.cfg.capture.max_frame_bytes });
        }
        let topic = &self.cfg.topics.frames;
        let service = self.frame_service()?;
        let builder = service
            .publisher_builder()
            .initial_max_slice_len(max_frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1);
        let builder = match self.cfg.ipc.every_frame {
            true => builder
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(wait_handler(EVERY_FRAME_STALL_TIMEOUT)),
            false => builder,
        };
        let publisher =
            builder.create().map_err(|source| TransportError::PublisherCreate { topic: topic.clone(), source })?;
        let notifier = self
            .event_ports(topic)?
            .notifier_builder()
            .create()
            .map_err(|source| TransportError::NotifierCreate { topic: topic.clone(), source })?;
        Ok(FramePublisher::new(topic, service, publisher, notifier, max_frame_bytes))
    }

    /// Subscriber of frames with a queue of `queue` frames.
    pub fn frame_subscriber(&self, queue: usize) -> Result<FrameSubscriber> {
        let topic = &self.cfg.topics.frames;
        let subscriber = self
            .frame_service()?
            .subscriber_builder()
            .buffer_size(queue.max(1))
            .create()
            .map_err(|source| TransportError::SubscriberCreate { topic: topic.clone(), source })?;
        let listener = self
            .event_ports(topic)?
            .listener_builder()
            .create()
            .map_err(|source| TransportError::ListenerCreate { topic: topic.clone(), source })?;
        Ok(FrameSubscriber::new(topic, subscriber, listener))
    }

    /// Publisher of this process's life-cycle events.
    pub fn control_publisher(&self, stage: Stage) -> Result<ControlPublisher> {
        Ok(ControlPublisher { stage, publisher: self.sample_publisher(&self.cfg.topics.control)? })
    }

    pub fn control_subscriber(&self) -> Result<SampleSubscriber<StageEvent>> {
        self.sample_subscriber(&self.cfg.topics.control, self.cfg.ipc.recorder_sample_queue)
    }
}
