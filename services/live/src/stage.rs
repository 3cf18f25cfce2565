//! The viewer's loop as library code, behind a small port: frames and every other topic's
//! samples in ([`LivePort::next_frame`], [`LivePort::next_sample`]), its ready event out; what
//! clients watch goes to the [`Hub`] as Foxglove messages, and the status once a period. The
//! `mimic-live` binary implements the port with the transport (subscribers on their own queues,
//! pipeline.toml's `recorder_*_queue`, like the recorder's); the tests below implement it in
//! process. [`Viewer`] is what happens to each frame and sample; [`start_server`] lowers the
//! process's priority and starts the WebSocket server before the port exists.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::ws_protocol::server::{RemoveStatus, Status};
use foxglove::ws_protocol::JsonMessage;
use foxglove::Encode;
use mimic_common::clock::monotonic_ns;
use mimic_common::port::Wake;
use mimic_common::FrameHeader;
use mimic_recorder::view_channels::{topics, SampleViews, ViewMessage};
use mimic_recorder::{views, AnySample};

use crate::config::LiveConfig;
use crate::hub::Hub;
use crate::image::{encode_scaled, scaled_frame, RateLimiter};
use crate::queue::{QueueCounters, QueueLimits};
use crate::server::{LiveServer, ServerOptions};
use crate::status::{StatusTracker, ViewerSnapshot, STATUS_TOPIC};
use crate::LiveError;

/// Nice value of the viewer process: it yields the CPU to the pipeline's stages; when it falls
/// behind, its own queues overflow (counted), never theirs.
pub const LIVE_NICE: i32 = 10;

/// How long the clients get at the end to take what is queued for them.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(1);

/// The status id of the "no pipeline" warning shown in Foxglove.
const WAITING_STATUS_ID: &str = "mimic-live.waiting";

/// What the viewer's loop takes from and gives to the pipeline.
pub trait LivePort {
    type Error;
    /// Blocks until an input may have arrived, `timeout` passed, or the viewer is to stop.
    fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error>;
    /// Hands the next queued frame (its header and payload, while its shared-memory slot is
    /// held) to `take` and returns what `take` returned; None when no frame is queued.
    fn next_frame<R>(&mut self, take: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, Self::Error>;
    /// The next queued sample of any other topic (pose, hands, angles, goals, robot state,
    /// control), if any.
    fn next_sample(&mut self) -> Result<Option<AnySample>, Self::Error>;
    /// Announces on the control topic that the viewer serves.
    fn ready(&mut self) -> Result<(), Self::Error>;
    /// Whether the viewer is to stop (SIGINT/SIGTERM), asked while it waits for its first
    /// clients.
    fn stop_requested(&self) -> bool;
}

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
pub fn lower_priority(nice: i32) {
    // SAFETY: setpriority on the calling thread; no memory is passed.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } != 0 {
        tracing::debug!("cannot lower the viewer's priority: {}", std::io::Error::last_os_error());
    }
}

/// Lowers this thread's priority to [`LIVE_NICE`] (the server's threads, started here, inherit
/// it), builds the hub of the live channels and starts the WebSocket server on `addr`; logs the
/// URL as soon as it listens. An address other than loopback is served as asked, and logged.
pub fn start_server(live: &LiveConfig, addr: SocketAddr, domain: &str) -> Result<(Arc<Hub>, LiveServer), LiveError> {
    lower_priority(LIVE_NICE);
    if !addr.ip().is_loopback() {
        tracing::warn!(
            %addr,
            "serving on an address other than loopback, as asked: anyone who can reach it sees the camera image"
        );
    }
    let metadata = BTreeMap::from([
        ("domain".to_string(), domain.to_string()),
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
    Ok((hub, server))
}

/// Serves the pipeline behind `port` to the hub's clients until the port says stop
/// ([`Wake::Shutdown`]) or fails: waits for `wait_for_clients` subscribed clients first, then
/// reports ready; what was queued when the stop came goes out too (the end of a finite session).
/// Returns the hub's totals.
pub fn run<P: LivePort>(
    port: &mut P,
    hub: Arc<Hub>,
    live: &LiveConfig,
    domain: &str,
) -> Result<QueueCounters, P::Error> {
    if live.wait_for_clients > 0 {
        tracing::info!(clients = live.wait_for_clients, "waiting for clients to subscribe before reporting ready");
        while hub.client_stats().iter().filter(|c| c.subscriptions > 0).count() < live.wait_for_clients {
            if port.stop_requested() {
                return Ok(hub.totals());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    port.ready()?;
    tracing::info!(%domain, "live view ready: serving the pipeline's topics");
    let mut viewer = Viewer::new(hub, live.clone());
    let period = Duration::from_millis(live.status.period_ms);
    let mut next_status = Instant::now() + period;
    loop {
        let wait = next_status.saturating_duration_since(Instant::now());
        let wake = port.wait(wait)?;
        drain(&mut viewer, port)?;
        if Instant::now() >= next_status {
            viewer.tick(monotonic_ns(), domain);
            next_status += period;
            if next_status < Instant::now() {
                next_status = Instant::now() + period;
            }
        }
        if wake == Wake::Shutdown {
            break;
        }
    }
    drain(&mut viewer, port)?;
    Ok(viewer.hub().totals())
}

/// Takes everything queued: frames first (each slot goes back before its image is encoded),
/// then the other topics' samples.
fn drain<P: LivePort>(viewer: &mut Viewer, port: &mut P) -> Result<(), P::Error> {
    while let Some(pending) = port.next_frame(|header, payload| viewer.take_frame(header, payload, monotonic_ns()))? {
        if let Some(p) = pending {
            viewer.publish_image(p);
        }
    }
    while let Some(sample) = port.next_sample()? {
        viewer.on_sample(&sample, monotonic_ns());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    use crate::queue::{Outgoing, Pop};
    use mimic_common::{MotorGoals, PixelFormat, PoseLandmarks, RobotState};

    /// A hub with one client subscribed to every channel (subscription id = channel index).
    fn hub_with_client() -> (Arc<Hub>, Arc<crate::hub::Client>) {
        let limits = QueueLimits { messages: 4096, bytes: 64 << 20 };
        let hub = Arc::new(Hub::new(crate::live_channels().unwrap(), limits, 4, BTreeMap::new()).unwrap());
        let client = hub.connect("127.0.0.1:1".parse().unwrap()).unwrap();
        for (i, ch) in hub.channels().iter().enumerate() {
            hub.subscribe(&client, i as u32, ch.id).unwrap();
        }
        (hub, client)
    }

    fn viewer() -> (Viewer, Arc<crate::hub::Client>) {
        let (hub, client) = hub_with_client();
        (Viewer::new(hub, LiveConfig::default()), client)
    }

    /// Topics of the data messages in the client's queue, by channel id -> topic.
    fn topics_in(hub: &Hub, client: &crate::hub::Client) -> Vec<String> {
        let mut out = Vec::new();
        loop {
            match client.queue.pop(Duration::ZERO) {
                Pop::Item(Outgoing::Data(d)) => {
                    out.push(hub.channels()[d.subscription_id as usize].view.topic.to_string())
                }
                Pop::Item(_) => {}
                _ => return out,
            }
        }
    }

    fn topics_of(v: &Viewer, client: &crate::hub::Client) -> Vec<String> {
        topics_in(v.hub(), client)
    }

    /// What the pipeline delivers at one wake-up: frames and samples (or nothing, time passes),
    /// or the stop, with what is still queued when it comes.
    enum Step {
        Deliver(Vec<(FrameHeader, Vec<u8>)>, Vec<AnySample>),
        Quiet,
        Stop(Vec<AnySample>),
    }

    /// An in-process port: each wait takes the next step of a script.
    #[derive(Default)]
    struct ScriptedPort {
        script: VecDeque<Step>,
        frames: VecDeque<(FrameHeader, Vec<u8>)>,
        samples: VecDeque<AnySample>,
        readies: usize,
        stop: bool,
    }

    impl LivePort for ScriptedPort {
        type Error = std::convert::Infallible;
        fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error> {
            Ok(match self.script.pop_front() {
                Some(Step::Deliver(frames, samples)) => {
                    self.frames.extend(frames);
                    self.samples.extend(samples);
                    Wake::Notified
                }
                Some(Step::Quiet) => {
                    std::thread::sleep(timeout.min(Duration::from_millis(5)));
                    Wake::Timeout
                }
                Some(Step::Stop(samples)) => {
                    self.samples.extend(samples);
                    Wake::Shutdown
                }
                None => Wake::Shutdown,
            })
        }
        fn next_frame<R>(&mut self, take: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, Self::Error> {
            Ok(self.frames.pop_front().map(|(header, payload)| take(&header, &payload)))
        }
        fn next_sample(&mut self) -> Result<Option<AnySample>, Self::Error> {
            Ok(self.samples.pop_front())
        }
        fn ready(&mut self) -> Result<(), Self::Error> {
            self.readies += 1;
            Ok(())
        }
        fn stop_requested(&self) -> bool {
            self.stop
        }
    }

    fn goals(frame_id: u64) -> AnySample {
        let mut g = MotorGoals::default();
        g.meta.frame_id = frame_id;
        AnySample::Goals(g)
    }

    /// The loop reports ready, turns each wake-up's frames and samples into the watched
    /// channels' messages, and what is still queued when the stop comes goes out too.
    #[test]
    fn the_loop_serves_what_arrives_until_the_stop_and_what_was_queued_then() {
        let (hub, client) = hub_with_client();
        let header = FrameHeader {
            width: 64,
            height: 48,
            stride: 64 * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            ..Default::default()
        };
        let mut pose = PoseLandmarks { person_present: 1, image_width: 64, image_height: 48, ..Default::default() };
        pose.meta.frame_id = 0;
        let script = VecDeque::from([
            Step::Deliver(vec![(header, vec![90; 64 * 48 * 3])], vec![AnySample::Pose(pose), goals(0)]),
            Step::Quiet,
            Step::Deliver(vec![], vec![goals(1)]),
            Step::Stop(vec![goals(2)]),
        ]);
        let mut port = ScriptedPort { script, ..ScriptedPort::default() };
        let totals = run(&mut port, hub.clone(), &LiveConfig::default(), "d").unwrap();
        assert_eq!(port.readies, 1);
        let topics = topics_in(&hub, &client);
        assert_eq!(topics, ["/camera/image", "/pose/annotations", "/pose/skeleton", "/goals", "/goals", "/goals"]);
        assert_eq!(totals.queued, 6);
        assert!(port.frames.is_empty() && port.samples.is_empty());
    }

    /// With `wait_for_clients`, ready waits for a subscribed client; a stop while waiting ends
    /// the loop without it.
    #[test]
    fn ready_waits_for_the_clients_it_is_told_to() {
        let cfg = LiveConfig { wait_for_clients: 1, ..LiveConfig::default() };
        let limits = QueueLimits { messages: 64, bytes: 1 << 20 };
        let hub = Arc::new(Hub::new(crate::live_channels().unwrap(), limits, 4, BTreeMap::new()).unwrap());
        let _unsubscribed = hub.connect("127.0.0.1:1".parse().unwrap()).unwrap();
        let mut port = ScriptedPort { stop: true, ..ScriptedPort::default() };
        run(&mut port, hub, &cfg, "d").unwrap();
        assert_eq!(port.readies, 0, "no subscribed client came");

        let (hub, _client) = hub_with_client();
        let mut port = ScriptedPort { stop: true, ..ScriptedPort::default() };
        run(&mut port, hub, &cfg, "d").unwrap();
        assert_eq!(port.readies, 1);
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
