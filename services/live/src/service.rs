//! The viewer process: subscribes to every topic like the recorder (its own queues,
//! pipeline.toml's `recorder_*_queue`), turns what clients watch into Foxglove messages and
//! hands them to the hub. [`Viewer`] is the logic (no IPC); [`run`] the wiring.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use foxglove::ws_protocol::server::{RemoveStatus, Status};
use foxglove::ws_protocol::JsonMessage;
use foxglove::Encode;
use mimic_common::clock::monotonic_ns;
use mimic_common::config::PipelineConfig;
use mimic_common::FrameHeader;
use mimic_recorder::view_channels::{topics, SampleViews, ViewMessage};
use mimic_recorder::{views, AnySample};
use mimic_transport::{SampleSubscriber, Stage, StageEventKind, Transport, Waiter, Wake};

use crate::config::LiveConfig;
use crate::hub::Hub;
use crate::image::{encode_scaled, scaled_frame, RateLimiter};
use crate::queue::QueueLimits;
use crate::server::{LiveServer, ServerOptions};
use crate::status::{StatusTracker, ViewerSnapshot, STATUS_TOPIC};

/// Nice value of the viewer process: it yields the CPU to the pipeline's stages; when it falls
/// behind, its own queues overflow (counted), never theirs.
pub const LIVE_NICE: i32 = 10;

/// How long the clients get at the end to take what is queued for them.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(1);

/// The status id of the "no pipeline" warning shown in Foxglove.
const WAITING_STATUS_ID: &str = "mimic-live.waiting";

/// A frame's image taken out of shared memory, to be encoded after the slot is returned.
pub enum PendingImage {
    /// The source's own JPEG (it fits the configured size).
    Jpeg(FrameHeader, Vec<u8>),
    /// Pixels scaled into the viewer's scratch buffer; the header describes them.
    Scaled(FrameHeader),
}

/// What the viewer does with each frame and sample (no IPC: tests drive it directly).
pub struct Viewer {
    hub: Arc<Hub>,
    cfg: LiveConfig,
    views: SampleViews,
    messages: Vec<ViewMessage>,
    status: StatusTracker,
    images: RateLimiter,
    robot: RateLimiter,
    scratch: Vec<u8>,
    images_sent: u64,
    started: Instant,
    waiting: bool,
}

impl Viewer {
    pub fn new(hub: Arc<Hub>, cfg: LiveConfig) -> Self {
        Self {
            status: StatusTracker::new(cfg.status.window_ms * 1_000_000),
            images: RateLimiter::new(cfg.image.max_rate_fps),
            robot: RateLimiter::new(cfg.robot.max_rate_hz),
            hub,
            cfg,
            views: SampleViews::default(),
            messages: Vec::new(),
            scratch: Vec::new(),
            images_sent: 0,
            started: Instant::now(),
            waiting: false,
        }
    }

    pub fn hub(&self) -> &Arc<Hub> {
        &self.hub
    }

    /// Takes what the image needs out of a frame (while its slot is held); None when no client
    /// watches the image, or it is not this frame's turn.
    pub fn take_frame(&mut self, header: &FrameHeader, payload: &[u8], now_ns: u64) -> Option<PendingImage> {
        self.status.observe_frame(header, now_ns);
        if !self.hub.wants(topics::IMAGE) || !self.images.admit(header.capture_ns) {
            return None;
        }
        let fits = header.width <= self.cfg.image.max_width && header.height <= self.cfg.image.max_height;
        if let Some(jpeg) = header.source_jpeg(payload).filter(|_| fits) {
            return Some(PendingImage::Jpeg(*header, jpeg.to_vec()));
        }
        match scaled_frame(header, payload, &self.cfg.image, &mut self.scratch) {
            Ok(scaled) => Some(PendingImage::Scaled(scaled)),
            Err(e) => {
                tracing::warn!("live image: {e}");
                None
            }
        }
    }

    /// Encodes and publishes a taken image.
    pub fn publish_image(&mut self, pending: PendingImage) {
        let image = match pending {
            PendingImage::Jpeg(header, jpeg) => Ok(views::jpeg_image(&header, jpeg)),
            PendingImage::Scaled(header) => encode_scaled(&header, &self.scratch, self.cfg.image.jpeg_quality),
        };
        let image = match image {
            Ok(image) => image,
            Err(e) => return tracing::warn!("live image: {e}"),
        };
        let mut data = Vec::with_capacity(image.data.len() + 64);
        if let Err(e) = image.encode(&mut data) {
            return tracing::warn!("live image: encoding: {e}");
        }
        let log_time = image.timestamp.map(|t| t.sec() as u64 * 1_000_000_000 + t.nsec() as u64).unwrap_or(0);
        self.hub.publish(topics::IMAGE, log_time, data.into());
        self.images_sent += 1;
    }

    /// A sample of any topic but frames: counted for the status, converted for who watches.
    pub fn on_sample(&mut self, sample: &AnySample, now_ns: u64) {
        self.status.observe(sample, now_ns);
        if let AnySample::RobotState(s) = sample {
            if !self.robot.admit(s.meta.published_ns) {
                return;
            }
        }
        self.messages.clear();
        let hub = &self.hub;
        if let Err(e) = self.views.views(sample, &|topic| hub.wants(topic), &mut self.messages) {
            tracing::warn!("live view: {e}");
        }
        for m in self.messages.drain(..) {
            self.hub.publish(m.topic, m.log_time_ns, m.data.into());
        }
    }

    /// The status message now (published if watched), and the "waiting for a pipeline" state
    /// updated: it is logged and shown to clients when it changes.
    pub fn tick(&mut self, now_ns: u64, domain: &str) -> serde_json::Value {
        let idle_ns = self.cfg.status.idle_warning_ms * 1_000_000;
        let waiting = match self.status.last_sample_ns() {
            Some(t) => now_ns.saturating_sub(t) > idle_ns,
            None => self.started.elapsed() > Duration::from_millis(self.cfg.status.idle_warning_ms),
        };
        if waiting != self.waiting {
            self.waiting = waiting;
            if waiting {
                let message = format!(
                    "no samples from a pipeline in domain {domain:?} for {} ms: waiting (start one with `mimic launch \
                     --domain {domain}`)",
                    self.cfg.status.idle_warning_ms
                );
                tracing::warn!("{message}");
                self.hub.broadcast_text(&Status::warning(message).with_id(WAITING_STATUS_ID).to_string());
            } else {
                tracing::info!(domain, "the pipeline is producing");
                self.hub.broadcast_text(&RemoveStatus::new([WAITING_STATUS_ID]).to_string());
            }
        }
        let snapshot = ViewerSnapshot {
            clients: self.hub.client_stats(),
            totals: self.hub.totals(),
            images_sent: self.images_sent,
            cpu_ns: process_cpu_ns(),
        };
        let status = self.status.snapshot(now_ns, domain, waiting, snapshot);
        if self.hub.wants(STATUS_TOPIC) {
            if let Ok(bytes) = serde_json::to_vec(&status) {
                self.hub.publish(STATUS_TOPIC, now_ns, bytes.into());
            }
        }
        status
    }
}

/// CPU time (user + system) of this process so far.
pub fn process_cpu_ns() -> u64 {
    // SAFETY: getrusage fills the zeroed struct we pass; no other memory is touched.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut usage) != 0 {
            return 0;
        }
        usage
    };
    let ns = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    ns(usage.ru_utime) + ns(usage.ru_stime)
}

/// Lowers the priority of this thread and of every thread it starts afterwards (Linux: a nice
/// value is per thread and inherited). A failure only costs the pipeline CPU: logged.
fn lower_priority(nice: i32) {
    // SAFETY: setpriority on the calling thread; no memory is passed.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
        tracing::debug!("cannot lower the viewer's priority: {}", std::io::Error::last_os_error());
    }
}

/// Serves the pipeline of `pipeline`'s domain on `addr` until SIGINT/SIGTERM.
pub fn run(pipeline: &PipelineConfig, live: &LiveConfig, addr: SocketAddr) -> Result<()> {
    lower_priority(LIVE_NICE);
    let domain = pipeline.ipc.domain.clone();
    if !addr.ip().is_loopback() {
        tracing::warn!(
            %addr,
            "serving on an address other than loopback, as asked: anyone who can reach it sees the camera image"
        );
    }
    let metadata = BTreeMap::from([
        ("domain".to_string(), domain.clone()),
        ("mimic_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
    ]);
    let limits = QueueLimits { messages: live.client.queue_messages, bytes: live.client.queue_bytes };
    let hub = Arc::new(Hub::new(crate::live_channels()?, limits, live.max_clients, metadata)?);
    let options = ServerOptions { socket_send_buffer_bytes: live.client.socket_send_buffer_bytes };
    let server = LiveServer::start(addr, hub.clone(), options)?;
    tracing::info!(
        url = %format!("ws://{}", server.local_addr()),
        "live view listening (Foxglove: Open connection -> Foxglove WebSocket -> this URL; layout: \
         config/foxglove-layout.json)"
    );

    let transport = Transport::open(pipeline, "live").context("joining the pipeline")?;
    let q = pipeline.ipc.recorder_sample_queue;
    let topics = &pipeline.topics;
    let subs = Subscribers {
        frames: transport.frame_subscriber(pipeline.ipc.recorder_frame_queue)?,
        pose: transport.sample_subscriber(&topics.pose, q)?,
        hands: transport.sample_subscriber(&topics.hands, q)?,
        angles: transport.sample_subscriber(&topics.angles, q)?,
        goals: transport.sample_subscriber(&topics.goals, q)?,
        state: transport.sample_subscriber(&topics.robot_state, q)?,
        control: transport.control_subscriber()?,
    };
    let control_pub = transport.control_publisher(Stage::Live)?;
    let waiter = Waiter::new()?;
    let _guards = [
        waiter.attach(subs.frames.listener())?,
        waiter.attach(subs.pose.listener())?,
        waiter.attach(subs.hands.listener())?,
        waiter.attach(subs.angles.listener())?,
        waiter.attach(subs.goals.listener())?,
        waiter.attach(subs.state.listener())?,
        waiter.attach(subs.control.listener())?,
    ];
    if live.wait_for_clients > 0 {
        tracing::info!(clients = live.wait_for_clients, "waiting for clients to subscribe before reporting ready");
        while hub.client_stats().iter().filter(|c| c.subscriptions > 0).count() < live.wait_for_clients {
            if mimic_transport::shutdown_requested() {
                server.shutdown();
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    control_pub.send(StageEventKind::Ready, 0)?;
    tracing::info!(%domain, "live view ready: serving the pipeline's topics");
    let mut viewer = Viewer::new(hub, live.clone());
    let period = Duration::from_millis(live.status.period_ms);
    let mut next_status = Instant::now() + period;
    loop {
        let wait = next_status.saturating_duration_since(Instant::now());
        let wake = waiter.wait(wait)?;
        drain_all(&mut viewer, &subs)?;
        if Instant::now() >= next_status {
            viewer.tick(monotonic_ns(), &domain);
            next_status += period;
            if next_status < Instant::now() {
                next_status = Instant::now() + period;
            }
        }
        if wake == Wake::Shutdown {
            break;
        }
    }
    // What was queued when the stop came goes out too (the end of a finite session).
    drain_all(&mut viewer, &subs)?;
    let totals = viewer.hub().totals();
    server.shutdown_after(SHUTDOWN_GRACE);
    tracing::info!(sent = totals.sent, dropped = totals.dropped, bytes = totals.sent_bytes, "live view stopped");
    Ok(())
}

/// Takes everything queued on every subscriber.
fn drain_all(viewer: &mut Viewer, subs: &Subscribers) -> Result<()> {
    let Subscribers { frames, pose, hands, angles, goals, state, control } = subs;
    frames.clear_notifications()?;
    while let Some(frame) = frames.receive()? {
        let header = *frame.user_header();
        let pending = viewer.take_frame(&header, frame.payload(), monotonic_ns());
        drop(frame); // the slot goes back before the encoding
        if let Some(p) = pending {
            viewer.publish_image(p);
        }
    }
    macro_rules! drain {
        ($sub:expr, $variant:path) => {
            $sub.clear_notifications()?;
            while let Some(s) = $sub.receive()? {
                viewer.on_sample(&$variant(s), monotonic_ns());
            }
        };
    }
    drain!(pose, AnySample::Pose);
    drain!(hands, AnySample::Hands);
    drain!(angles, AnySample::Angles);
    drain!(goals, AnySample::Goals);
    drain!(state, AnySample::RobotState);
    drain!(control, AnySample::Control);
    Ok(())
}

/// The viewer's subscribers, one per topic.
struct Subscribers {
    frames: mimic_transport::FrameSubscriber,
    pose: SampleSubscriber<mimic_common::PoseLandmarks>,
    hands: SampleSubscriber<mimic_common::HandLandmarks>,
    angles: SampleSubscriber<mimic_common::ArmAngles>,
    goals: SampleSubscriber<mimic_common::MotorGoals>,
    state: SampleSubscriber<mimic_common::RobotState>,
    /// Life-cycle events: the reconstruct stage's calibration state.
    control: SampleSubscriber<mimic_transport::StageEvent>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::queue::{Outgoing, Pop};
    use mimic_common::{MotorGoals, PixelFormat, PoseLandmarks, RobotState};

    fn viewer() -> (Viewer, Arc<crate::hub::Client>) {
        let cfg = LiveConfig::default();
        let limits = QueueLimits { messages: 4096, bytes: 64 << 20 };
        let hub = Arc::new(Hub::new(crate::live_channels().unwrap(), limits, 4, BTreeMap::new()).unwrap());
        let client = hub.connect("127.0.0.1:1".parse().unwrap()).unwrap();
        for (i, ch) in hub.channels().iter().enumerate() {
            hub.subscribe(&client, i as u32, ch.id).unwrap();
        }
        (Viewer::new(hub, cfg), client)
    }

    /// Topics of the data messages in the client's queue, by channel id -> topic.
    fn topics_of(v: &Viewer, client: &crate::hub::Client) -> Vec<String> {
        let mut out = Vec::new();
        loop {
            match client.queue.pop(Duration::ZERO) {
                Pop::Item(Outgoing::Data(d)) => {
                    out.push(v.hub().channels()[d.subscription_id as usize].view.topic.to_string())
                }
                Pop::Item(_) => {}
                _ => return out,
            }
        }
    }

    #[test]
    fn frames_become_scaled_jpegs_at_the_configured_rate() {
        let (mut v, client) = viewer();
        let header = FrameHeader {
            width: 1280,
            height: 720,
            stride: 1280 * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            ..Default::default()
        };
        let pixels = vec![128u8; 1280 * 720 * 3];
        let mut sent = 0;
        for i in 0..30u64 {
            let h = FrameHeader { frame_id: i, capture_ns: i * 33_333_333, ..header };
            if let Some(p) = v.take_frame(&h, &pixels, i) {
                v.publish_image(p);
                sent += 1;
            }
        }
        assert_eq!(sent, 15, "30 fps to 15");
        let mut images = 0;
        while let Pop::Item(item) = client.queue.pop(Duration::ZERO) {
            if let Outgoing::Data(d) = item {
                let img = <foxglove::messages::CompressedImage as foxglove::Decode>::decode(&d.payload[..]).unwrap();
                let jpeg = mozjpeg::Decompress::new_mem(&img.data).unwrap();
                assert_eq!((jpeg.width(), jpeg.height()), (640, 360));
                images += 1;
            }
        }
        assert_eq!(images, 15);
    }

    #[test]
    fn samples_become_the_recordings_views_and_robot_states_are_thinned() {
        let (mut v, client) = viewer();
        let mut pose = PoseLandmarks { person_present: 1, image_width: 10, image_height: 10, ..Default::default() };
        pose.meta.frame_id = 3;
        v.on_sample(&AnySample::Pose(pose), 1);
        v.on_sample(&AnySample::Goals(MotorGoals::default()), 2);
        assert_eq!(topics_of(&v, &client), ["/pose/annotations", "/pose/skeleton", "/goals"]);
        // 100 Hz robot states over one second -> 30.
        for i in 0..100u64 {
            let mut s = RobotState::default();
            s.meta.published_ns = 1_000_000_000 + i * 10_000_000;
            v.on_sample(&AnySample::RobotState(s), i);
        }
        let topics = topics_of(&v, &client);
        assert_eq!(topics.iter().filter(|t| *t == "/robot_state").count(), 30);
        assert_eq!(topics.iter().filter(|t| *t == "/robot/skeleton").count(), 30);
        let status = v.tick(2_000_000_000, "d");
        assert_eq!(status["stages"]["motors"]["total"], 100, "the status counts every state");
        assert_eq!(topics_of(&v, &client), [STATUS_TOPIC]);
    }

    #[test]
    fn nothing_is_encoded_for_nobody() {
        let cfg = LiveConfig::default();
        let hub = Arc::new(
            Hub::new(crate::live_channels().unwrap(), QueueLimits { messages: 8, bytes: 1 << 20 }, 4, BTreeMap::new())
                .unwrap(),
        );
        let client = hub.connect("127.0.0.1:1".parse().unwrap()).unwrap();
        let mut v = Viewer::new(hub, cfg);
        let header = FrameHeader {
            width: 64,
            height: 64,
            stride: 192,
            pixel_format: PixelFormat::Rgb8 as u32,
            ..Default::default()
        };
        assert!(v.take_frame(&header, &[0; 64 * 192], 0).is_none());
        v.on_sample(&AnySample::Goals(MotorGoals::default()), 0);
        assert_eq!(client.queue.counters().queued, 0);
    }
}
