//! The export thread: the export loop's port on this host's subscribers and Zenoh publishers.

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use mimic_bridge::export::{ExportPort, ExportStage};
use mimic_bridge::header::{SampleType, SenderIdentity};
use mimic_bridge::wire::TopicSample;
use mimic_bridge::{BridgeConfig, BridgeSummary};
use mimic_common::config::PipelineConfig;
use mimic_common::{ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};
use mimic_transport::{
    shutdown_requested, FrameSubscriber, MetaSample, Pending, SampleSubscriber, Transport, Waiter, WaiterGuard, Wake,
};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

use super::zenoh_err;

/// The exported topics' subscribers (None: not exported).
#[derive(Default)]
struct Subscribers {
    frames: Option<FrameSubscriber>,
    pose: Option<SampleSubscriber<PoseLandmarks>>,
    hands: Option<SampleSubscriber<HandLandmarks>>,
    angles: Option<SampleSubscriber<ArmAngles>>,
    goals: Option<SampleSubscriber<MotorGoals>>,
    robot_state: Option<SampleSubscriber<RobotState>>,
}

fn take<T: MetaSample>(sub: &Option<SampleSubscriber<T>>) -> anyhow::Result<Option<T>> {
    Ok(match sub {
        Some(s) => s.receive()?,
        None => None,
    })
}

impl Subscribers {
    fn open(transport: &Transport, cfg: &BridgeConfig) -> anyhow::Result<Self> {
        let pipeline = transport.config();
        let topics = &pipeline.topics;
        // The recorder's depth: the bridge must not drop at pipeline rate either.
        let q = pipeline.ipc.recorder_sample_queue;
        let mut s = Self::default();
        for t in cfg.exports() {
            match t {
                SampleType::Frame => s.frames = Some(transport.frame_subscriber(pipeline.ipc.frame_queue)?),
                SampleType::Pose => s.pose = Some(transport.sample_subscriber(&topics.pose, q)?),
                SampleType::Hands => s.hands = Some(transport.sample_subscriber(&topics.hands, q)?),
                SampleType::Angles => s.angles = Some(transport.sample_subscriber(&topics.angles, q)?),
                SampleType::Goals => s.goals = Some(transport.sample_subscriber(&topics.goals, q)?),
                SampleType::RobotState => s.robot_state = Some(transport.sample_subscriber(&topics.robot_state, q)?),
            }
        }
        Ok(s)
    }

    fn pending(&self) -> Vec<&dyn Pending> {
        let mut out: Vec<&dyn Pending> = Vec::new();
        if let Some(s) = &self.frames {
            out.push(s);
        }
        let samples: [Option<&dyn Pending>; 5] = [
            self.pose.as_ref().map(|s| s as &dyn Pending),
            self.hands.as_ref().map(|s| s as &dyn Pending),
            self.angles.as_ref().map(|s| s as &dyn Pending),
            self.goals.as_ref().map(|s| s as &dyn Pending),
            self.robot_state.as_ref().map(|s| s as &dyn Pending),
        ];
        out.extend(samples.into_iter().flatten());
        out
    }

    fn attach<'w, 'a>(&'a self, waiter: &'w Waiter) -> anyhow::Result<Vec<WaiterGuard<'w, 'a>>> {
        let mut guards = Vec::new();
        if let Some(s) = &self.frames {
            guards.push(waiter.attach(s.listener())?);
        }
        macro_rules! attach {
            ($($sub:ident),*) => {$(
                if let Some(s) = &self.$sub {
                    guards.push(waiter.attach(s.listener())?);
                }
            )*};
        }
        attach!(pose, hands, angles, goals, robot_state);
        Ok(guards)
    }
}

/// Zenoh's treatment of a topic: goals, angles and state are small and urgent (sent at once,
/// never queued behind frames), landmarks next, frames last. Goals, angles and landmarks wait
/// for room in a full transmission queue (a busy CPU empties it within milliseconds; every goal
/// is to arrive, and `max_age_ms` keeps a stall from turning into a backlog); robot state (100 Hz,
/// each superseding the last) and frames are dropped instead.
fn declare_publisher(
    session: &zenoh::Session,
    key: String,
    t: SampleType,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    let (priority, express, congestion) = match t {
        SampleType::Goals | SampleType::Angles => (Priority::InteractiveHigh, true, CongestionControl::Block),
        SampleType::RobotState => (Priority::InteractiveHigh, true, CongestionControl::Drop),
        SampleType::Pose | SampleType::Hands => (Priority::Data, true, CongestionControl::Block),
        SampleType::Frame => (Priority::DataLow, false, CongestionControl::Drop),
    };
    session
        .declare_publisher(key.clone())
        .priority(priority)
        .express(express)
        .congestion_control(congestion)
        .wait()
        .map_err(|e| zenoh_err(format!("declaring the publisher of {key}"), e))
}

/// The export loop's port.
struct ZenohExport<'a> {
    subs: &'a Subscribers,
    pending: Vec<&'a dyn Pending>,
    waiter: &'a Waiter,
    publishers: &'a BTreeMap<SampleType, zenoh::pubsub::Publisher<'static>>,
}

impl ExportPort for ZenohExport<'_> {
    type Error = anyhow::Error;
    fn wait(&mut self, timeout: Duration) -> anyhow::Result<Wake> {
        Ok(self.waiter.wait_for(&self.pending, timeout)?)
    }
    fn next_sample(&mut self, t: SampleType) -> anyhow::Result<Option<TopicSample>> {
        let s = self.subs;
        Ok(match t {
            SampleType::Frame => None,
            SampleType::Pose => take(&s.pose)?.map(TopicSample::Pose),
            SampleType::Hands => take(&s.hands)?.map(TopicSample::Hands),
            SampleType::Angles => take(&s.angles)?.map(TopicSample::Angles),
            SampleType::Goals => take(&s.goals)?.map(TopicSample::Goals),
            SampleType::RobotState => take(&s.robot_state)?.map(TopicSample::RobotState),
        })
    }
    fn latest_frame<R>(&mut self, f: impl FnOnce(&FrameHeader, &[u8]) -> R) -> anyhow::Result<Option<R>> {
        let Some(sub) = &self.subs.frames else { return Ok(None) };
        let Some((frame, _skipped)) = sub.receive_latest()? else { return Ok(None) };
        Ok(Some(f(frame.user_header(), frame.payload())))
    }
    fn send(&mut self, t: SampleType, message: Vec<u8>) -> anyhow::Result<()> {
        let publisher = self.publishers.get(&t).ok_or_else(|| anyhow!("{} is not exported", t.name()))?;
        publisher.put(message).wait().map_err(|e| zenoh_err(format!("put on {}", publisher.key_expr()), e))
    }
}

/// Waits (up to `timeout`, 0 = not at all) until a peer subscribes to one of the exported keys:
/// the peer's declarations arrive together, so from then on every key it imports is matched.
fn wait_for_peer(
    publishers: &BTreeMap<SampleType, zenoh::pubsub::Publisher<'static>>,
    timeout: Duration,
) -> anyhow::Result<()> {
    if timeout.is_zero() {
        return Ok(());
    }
    let deadline = Instant::now() + timeout;
    loop {
        for publisher in publishers.values() {
            let status = publisher.matching_status().wait().map_err(|err| zenoh_err("matching status", err))?;
            if status.matching() {
                tracing::info!(key = %publisher.key_expr(), "a peer subscribes to the exports");
                return Ok(());
            }
        }
        if Instant::now() >= deadline || shutdown_requested() {
            tracing::warn!(waited_ms = timeout.as_millis() as u64, "no peer subscribes to the exports yet; going on");
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Exports what `cfg` names on this thread, through its own node.
pub(super) fn run(
    cfg: &BridgeConfig,
    pipeline: &PipelineConfig,
    session: &zenoh::Session,
    identity: SenderIdentity,
    ready: &mpsc::Sender<&'static str>,
) -> anyhow::Result<BridgeSummary> {
    let transport = Transport::open(pipeline, "bridge-export")?;
    let subs = Subscribers::open(&transport, cfg)?;
    let mut publishers = BTreeMap::new();
    for t in cfg.exports() {
        publishers.insert(t, declare_publisher(session, cfg.key(t), t)?);
    }
    wait_for_peer(&publishers, Duration::from_millis(cfg.zenoh.wait_for_peer_ms))?;
    let waiter = Waiter::new()?;
    let _guards = subs.attach(&waiter)?;
    let _ = ready.send("export");
    let mut port = ZenohExport { subs: &subs, pending: subs.pending(), waiter: &waiter, publishers: &publishers };
    ExportStage::from_config(cfg, identity).run(&mut port)
}
