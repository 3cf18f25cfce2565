//! The import threads: the import loop's port on Zenoh subscribers and this host's publishers.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use anyhow::anyhow;
use mimic_bridge::header::{boot_id, realtime_ns, SampleType};
use mimic_bridge::import::{ImportPort, ImportStage, Imported, Incoming, Received};
use mimic_bridge::wire::TopicSample;
use mimic_bridge::{BridgeConfig, BridgeSummary};
use mimic_common::clock::monotonic_ns;
use mimic_common::config::PipelineConfig;
use mimic_common::{ArmAngles, BridgeReceipt, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};
use mimic_transport::{shutdown_requested, FramePublisher, MetaSample, SamplePublisher, Transport};
use zenoh::Wait;

use super::zenoh_err;

/// Messages between the Zenoh callbacks and the import thread at most.
const IMPORT_QUEUE: usize = 1024;

/// The imported topics' publishers on this host (None: not imported here).
#[derive(Default)]
struct Publishers {
    frames: Option<FramePublisher>,
    pose: Option<SamplePublisher<PoseLandmarks>>,
    hands: Option<SamplePublisher<HandLandmarks>>,
    angles: Option<SamplePublisher<ArmAngles>>,
    goals: Option<SamplePublisher<MotorGoals>>,
    robot_state: Option<SamplePublisher<RobotState>>,
}

fn publish<T: MetaSample>(publisher: &Option<SamplePublisher<T>>, sample: &T, t: SampleType) -> anyhow::Result<()> {
    let publisher = publisher.as_ref().ok_or_else(|| anyhow!("{} is not imported", t.name()))?;
    publisher.publish(sample)?;
    Ok(())
}

/// The import loop's port.
struct ZenohImport {
    rx: mpsc::Receiver<Incoming>,
    /// Dropped when the loop stops receiving.
    subscribers: Option<Vec<zenoh::pubsub::Subscriber<()>>>,
    publishers: Publishers,
    receipts: SamplePublisher<BridgeReceipt>,
}

impl ImportPort for ZenohImport {
    type Error = anyhow::Error;
    fn receive(&mut self, timeout: Duration) -> anyhow::Result<Received> {
        let receiving = self.subscribers.is_some();
        if receiving && shutdown_requested() {
            return Ok(Received::Shutdown);
        }
        Ok(if timeout.is_zero() {
            match self.rx.try_recv() {
                Ok(m) => Received::Message(m),
                Err(mpsc::TryRecvError::Empty) if receiving => Received::Timeout,
                Err(_) => Received::Closed,
            }
        } else {
            match self.rx.recv_timeout(timeout) {
                Ok(m) => Received::Message(m),
                Err(mpsc::RecvTimeoutError::Timeout) => Received::Timeout,
                Err(mpsc::RecvTimeoutError::Disconnected) => Received::Closed,
            }
        })
    }
    fn stop_receiving(&mut self) {
        self.subscribers = None;
    }
    fn publish(&mut self, imported: Imported) -> anyhow::Result<()> {
        let p = &self.publishers;
        match imported {
            Imported::Frame { header, payload } => {
                let frames = p.frames.as_ref().ok_or_else(|| anyhow!("frames are not imported"))?;
                frames.publish_copy(header, &payload)?;
            }
            Imported::Sample(TopicSample::Pose(s)) => publish(&p.pose, &s, SampleType::Pose)?,
            Imported::Sample(TopicSample::Hands(s)) => publish(&p.hands, &s, SampleType::Hands)?,
            Imported::Sample(TopicSample::Angles(s)) => publish(&p.angles, &s, SampleType::Angles)?,
            Imported::Sample(TopicSample::Goals(s)) => publish(&p.goals, &s, SampleType::Goals)?,
            Imported::Sample(TopicSample::RobotState(s)) => publish(&p.robot_state, &s, SampleType::RobotState)?,
        }
        Ok(())
    }
    fn publish_receipt(&mut self, receipt: &BridgeReceipt) -> anyhow::Result<()> {
        self.receipts.publish(receipt)?;
        Ok(())
    }
}

/// Imports `types` (their keys under the config's prefix) on this thread, through its own node.
pub(super) fn run(
    cfg: &BridgeConfig,
    pipeline: &PipelineConfig,
    session: &zenoh::Session,
    types: &[SampleType],
    node: &str,
    ready: &mpsc::Sender<&'static str>,
) -> anyhow::Result<BridgeSummary> {
    let transport = Transport::open(pipeline, node)?;
    let topics = &pipeline.topics;
    let mut publishers = Publishers::default();
    for &t in types {
        match t {
            SampleType::Frame => publishers.frames = Some(transport.frame_publisher(pipeline.capture.max_frame_bytes)?),
            SampleType::Pose => publishers.pose = Some(transport.sample_publisher(&topics.pose)?),
            SampleType::Hands => publishers.hands = Some(transport.sample_publisher(&topics.hands)?),
            SampleType::Angles => publishers.angles = Some(transport.sample_publisher(&topics.angles)?),
            SampleType::Goals => publishers.goals = Some(transport.sample_publisher(&topics.goals)?),
            SampleType::RobotState => publishers.robot_state = Some(transport.sample_publisher(&topics.robot_state)?),
        }
    }
    let max_frame_bytes =
        publishers.frames.as_ref().map_or(pipeline.capture.max_frame_bytes, FramePublisher::max_frame_bytes);
    let receipts = transport.sample_publisher::<BridgeReceipt>(&topics.bridge)?;
    let (tx, rx) = mpsc::sync_channel::<Incoming>(IMPORT_QUEUE);
    let queue_full = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for &sample_type in types {
        let (tx, queue_full) = (tx.clone(), queue_full.clone());
        let key = cfg.key(sample_type);
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let incoming = Incoming {
                    sample_type,
                    received_ns: monotonic_ns(),
                    received_real_ns: realtime_ns(),
                    message: sample.payload().to_bytes().into_owned(),
                };
                if tx.try_send(incoming).is_err() {
                    queue_full.fetch_add(1, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| zenoh_err(format!("declaring the subscriber of {key}"), e))?;
        subscribers.push(sub);
    }
    drop(tx);
    let _ = ready.send("import");

    let mut port = ZenohImport { rx, subscribers: Some(subscribers), publishers, receipts };
    let mut summary = ImportStage::new(types, boot_id(), max_frame_bytes).run(&mut port)?;
    summary.import_queue_full = queue_full.load(Ordering::Relaxed);
    Ok(summary)
}
