//! `mimic-reconstruct`: joins pose and hand samples by frame id (waiting a bounded time for
//! hands), computes the arm angles and NICO's motor goals, publishes both.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::clock::monotonic_ns;
use mimic_common::{ArmAngles, HandLandmarks, MotorGoals, PoseLandmarks};
use mimic_nico::NicoConfig;
use mimic_reconstruct::improved::CalibrationEvent;
use mimic_reconstruct::{GoalMapper, ReconstructConfig};
use mimic_transport::service::PipelineArgs;
use mimic_transport::{EndOfStreamWatch, Stage, Transport, Waiter, Wake};

#[derive(Parser)]
#[command(
    name = "mimic-reconstruct",
    version,
    about = "Reconstruct stage: pose + hands -> arm angles and NICO motor goals"
)]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Reconstruction settings (method, landmarks, hands).
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("reconstruct.toml"))]
    reconstruct_config: PathBuf,
    /// NICO's joints and their mapping.
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("nico.toml"))]
    nico_config: PathBuf,
    /// How long a pose waits for its hands, in ms (overrides reconstruct.hands_wait_ms).
    #[arg(long)]
    hands_wait_ms: Option<u64>,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

/// A frame ready for reconstruction: its pose, its hands if they came in time, and when the
/// last of them arrived.
#[derive(Debug, Clone, Copy)]
struct Joined {
    pose: PoseLandmarks,
    hands: Option<HandLandmarks>,
    received_ns: u64,
}

struct Pending {
    pose: PoseLandmarks,
    received_ns: u64,
    deadline: Instant,
}

/// Joins poses with hands by frame id. Frames leave strictly in frame order (the goal mapper
/// holds state across frames, so order matters for exact replay); a pose whose hands have not
/// come by its deadline leaves without them; hands that come after their pose left are dropped.
struct Joiner {
    wait: Duration,
    max_pending: usize,
    poses: BTreeMap<u64, Pending>,
    hands: BTreeMap<u64, (HandLandmarks, u64)>,
    /// Highest frame id emitted.
    emitted: Option<u64>,
    /// Frame of the latest hands: the hands stage works in frame order and skips frames only
    /// forward (it takes the newest frame when busy), so a pose of an earlier frame without
    /// hands will get none and need not wait.
    latest_hands: Option<u64>,
    late_hands: u64,
}

impl Joiner {
    fn new(wait: Duration, max_pending: usize) -> Self {
        Self {
            wait,
            max_pending,
            poses: BTreeMap::new(),
            hands: BTreeMap::new(),
            emitted: None,
            latest_hands: None,
            late_hands: 0,
        }
    }

    fn is_past(&self, frame_id: u64) -> bool {
        self.emitted.is_some_and(|e| frame_id <= e)
    }

    fn push_pose(&mut self, pose: PoseLandmarks, received_ns: u64, now: Instant) {
        let id = pose.meta.frame_id;
        if self.is_past(id) {
            // A restarted source starts again at frame 0: begin a new run.
            self.emitted = None;
            self.latest_hands = None;
            self.hands.retain(|k, _| *k >= id);
        }
        self.poses.insert(id, Pending { pose, received_ns, deadline: now + self.wait });
    }

    fn push_hands(&mut self, hands: HandLandmarks, received_ns: u64) {
        let id = hands.meta.frame_id;
        self.latest_hands = Some(id);
        if self.is_past(id) && !self.poses.contains_key(&id) {
            self.late_hands += 1;
            return;
        }
        self.hands.insert(id, (hands, received_ns));
        // Hands whose pose never comes must not pile up.
        while self.hands.len() > 4 * self.max_pending.max(1) {
            self.hands.pop_first();
        }
    }

    /// Frames that may leave now, in order.
    fn ready(&mut self, now: Instant) -> Vec<Joined> {
        let mut out = Vec::new();
        while let Some((&id, first)) = self.poses.first_key_value() {
            let has_hands = self.hands.contains_key(&id);
            let hands_skipped_it = self.latest_hands.is_some_and(|h| h > id);
            let overdue =
                now >= first.deadline || self.poses.len() > self.max_pending || self.wait.is_zero() || hands_skipped_it;
            if !has_hands && !overdue {
                break;
            }
            let (_, pending) = self.poses.pop_first().expect("first exists");
            let hands = self.hands.remove(&id);
            let received_ns = hands.map_or(pending.received_ns, |(_, t)| t.max(pending.received_ns));
            out.push(Joined { pose: pending.pose, hands: hands.map(|(h, _)| h), received_ns });
            self.emitted = Some(id);
            self.hands.retain(|k, _| *k > id);
        }
        out
    }

    /// When the oldest waiting pose times out.
    fn next_deadline(&self) -> Option<Instant> {
        self.poses.first_key_value().map(|(_, p)| p.deadline)
    }
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let reconstruct_cfg = ReconstructConfig::load(&args.reconstruct_config)?;
    let options = reconstruct_cfg.options();
    // Temporal smoothing for video ([filter] in reconstruct.toml; off by default, a pass-through then).
    let mut filter = mimic_reconstruct::filter::AngleFilter::new(reconstruct_cfg.filter);
    let nico = NicoConfig::load(&args.nico_config)?;
    let mut mapper = GoalMapper::new(&nico).context("nico config")?;
    let wait = Duration::from_millis(args.hands_wait_ms.unwrap_or(cfg.reconstruct.hands_wait_ms));

    let transport = Transport::open(&cfg, "reconstruct").context("joining the pipeline")?;
    let q = cfg.ipc.sample_queue;
    let pose_sub = transport.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, q)?;
    let hands_sub = transport.sample_subscriber::<HandLandmarks>(&cfg.topics.hands, q)?;
    let angles_pub = transport.sample_publisher::<ArmAngles>(&cfg.topics.angles)?;
    let goals_pub = transport.sample_publisher::<MotorGoals>(&cfg.topics.goals)?;
    let eos = EndOfStreamWatch::new(&transport, Stage::Reconstruct, wait + Duration::from_millis(200))?;

    let waiter = Waiter::new()?;
    let _g =
        [waiter.attach(pose_sub.listener())?, waiter.attach(hands_sub.listener())?, waiter.attach(eos.listener())?];
    let mut joiner = Joiner::new(wait, cfg.reconstruct.max_pending_frames);
    // Frames leave the joiner in order: the improved method's temporal depth-sign consistency
    // (timed by capture stamps, so a replay with shifted stamps reconstructs identically).
    let mut stream = mimic_reconstruct::StreamReconstructor::from_config(&reconstruct_cfg);
    eos.send_ready()?;
    tracing::info!(domain = %cfg.ipc.domain, hands_wait_ms = wait.as_millis() as u64, method = options.method.name(), focal_px = reconstruct_cfg.focal_px, t_pose_frames = reconstruct_cfg.calibration.t_pose_frames, "reconstruct ready");

    let mut frames_done = 0u64;
    loop {
        let timeout = joiner
            .next_deadline()
            .map(|d| d.saturating_duration_since(Instant::now()))
            .unwrap_or(Duration::from_millis(200))
            .min(Duration::from_millis(200));
        let wake = waiter.wait_for(&[&pose_sub, &hands_sub, &eos], timeout)?;
        if wake == Wake::Shutdown {
            break;
        }
        eos.poll()?;
        // Hands first: a pose that arrives in this same wake-up then finds its hands at once.
        while let Some(h) = hands_sub.receive()? {
            joiner.push_hands(h, monotonic_ns());
        }
        while let Some(p) = pose_sub.receive()? {
            joiner.push_pose(p, monotonic_ns(), Instant::now());
        }
        while let Some(h) = hands_sub.receive()? {
            joiner.push_hands(h, monotonic_ns());
        }
        let ready = joiner.ready(Instant::now());
        if ready.is_empty() && wake == Wake::Timeout {
            eos.on_idle()?;
        }
        for j in ready {
            let (mut angles, event) = stream.reconstruct_with_events(&j.pose, j.hands.as_ref(), &options);
            match event {
                Some(CalibrationEvent::Calibrated(c)) => tracing::info!(
                    frame = j.pose.meta.frame_id,
                    shoulder_drop_per_torso = c.shoulder_drop_per_torso,
                    "calibrated on the person's T-pose"
                ),
                Some(CalibrationEvent::Forgotten) => {
                    tracing::info!(frame = j.pose.meta.frame_id, "person gone: calibration cleared")
                }
                None => {}
            }
            angles.meta = j.pose.meta;
            let mut angles = filter.apply(&angles);
            angles.meta.received_ns = j.received_ns;
            let published_ns = angles_pub.publish(&angles)?;
            angles.meta.published_ns = published_ns;
            let mut goals = mapper.map(&angles);
            goals.meta.received_ns = j.received_ns;
            goals_pub.publish(&goals)?;
            frames_done += 1;
            eos.after_output(j.pose.meta.frame_id)?;
        }
    }
    tracing::info!(frames = frames_done, late_hands = joiner.late_hands, "reconstruct stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(id: u64) -> PoseLandmarks {
        let mut p = PoseLandmarks::default();
        p.meta.frame_id = id;
        p
    }
    fn hands(id: u64) -> HandLandmarks {
        let mut h = HandLandmarks::default();
        h.meta.frame_id = id;
        h
    }

    #[test]
    fn pose_waits_for_its_hands_then_leaves_with_them() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        assert!(j.ready(t0).is_empty());
        j.push_hands(hands(1), 20);
        let out = j.ready(t0);
        assert_eq!(out.len(), 1);
        assert!(out[0].hands.is_some());
        assert_eq!(out[0].received_ns, 20);
    }

    #[test]
    fn missing_hands_time_out_and_order_is_kept() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        j.push_pose(pose(2), 11, t0);
        // No hands yet for either: both wait until their deadline, then leave in order.
        assert!(j.ready(t0 + Duration::from_millis(39)).is_empty());
        let out = j.ready(t0 + Duration::from_millis(41));
        assert_eq!(out.iter().map(|f| f.pose.meta.frame_id).collect::<Vec<_>>(), vec![1, 2]);
        assert!(out[0].hands.is_none() && out[1].hands.is_none());
        // Hands of an emitted frame are late and dropped.
        j.push_hands(hands(1), 13);
        assert_eq!(j.late_hands, 1);
    }

    #[test]
    fn a_pose_whose_frame_the_hands_stage_skipped_leaves_at_once() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_millis(40), 8);
        j.push_pose(pose(1), 10, t0);
        j.push_pose(pose(2), 11, t0);
        assert!(j.ready(t0).is_empty(), "both wait for their hands");
        // The hands stage skipped frame 1 (busy) and delivered frame 2: no hands will come for 1.
        j.push_hands(hands(2), 12);
        let out = j.ready(t0);
        assert_eq!(out.iter().map(|f| f.pose.meta.frame_id).collect::<Vec<_>>(), vec![1, 2]);
        assert!(out[0].hands.is_none() && out[1].hands.is_some());
        // A restarted source (ids from 0 again) waits for its hands again.
        j.push_pose(pose(0), 20, t0);
        assert!(j.ready(t0).is_empty());
    }

    #[test]
    fn bounded_backlog_and_restarted_source() {
        let t0 = Instant::now();
        let mut j = Joiner::new(Duration::from_secs(10), 2);
        for id in 0..3 {
            j.push_pose(pose(id), 0, t0);
        }
        assert_eq!(j.ready(t0).len(), 1, "beyond max_pending the oldest leaves at once");
        let mut j = Joiner::new(Duration::ZERO, 2);
        j.push_pose(pose(5), 0, t0);
        assert_eq!(j.ready(t0).len(), 1);
        j.push_pose(pose(0), 0, t0); // source restarted at 0
        assert_eq!(j.ready(t0).len(), 1);
    }
}
