//! `mimic-reconstruct`: joins pose and hand samples by frame id (waiting a bounded time for
//! hands), computes the arm angles and NICO's motor goals, publishes both. The loop is
//! `mimic_reconstruct::stage`; this binary parses the flags, opens the transport and implements
//! the stage's port with it.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::{ArmAngles, HandLandmarks, MotorGoals, PoseLandmarks};
use mimic_nico::NicoConfig;
use mimic_reconstruct::improved::CalibrationEvent;
use mimic_reconstruct::stage::{ReconstructPort, ReconstructStage};
use mimic_reconstruct::ReconstructConfig;
use mimic_transport::service::PipelineArgs;
use mimic_transport::{
    EndOfStreamWatch, SamplePublisher, SampleSubscriber, Stage, StageEventKind, Transport, TransportError, Waiter, Wake,
};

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
    /// NICO's joints and their mapping [default: the user's calibrated nico.toml,
    /// $XDG_CONFIG_HOME/nico-mimic/nico.toml, if it exists, else config/nico.toml].
    #[arg(long, default_value_os_t = mimic_nico::NicoConfig::in_effect_path())]
    nico_config: PathBuf,
    /// How long a pose waits for its hands, in ms (overrides join.hands_wait_ms of the
    /// reconstruction settings).
    #[arg(long)]
    hands_wait_ms: Option<u64>,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

/// The stage's port on the pipeline's topics.
struct Pipeline<'a> {
    pose: &'a SampleSubscriber<PoseLandmarks>,
    hands: &'a SampleSubscriber<HandLandmarks>,
    angles: &'a SamplePublisher<ArmAngles>,
    goals: &'a SamplePublisher<MotorGoals>,
    eos: &'a EndOfStreamWatch,
    waiter: &'a Waiter,
}

impl ReconstructPort for Pipeline<'_> {
    type Error = TransportError;
    fn wait(&mut self, timeout: Duration) -> Result<Wake, TransportError> {
        let wake = self.waiter.wait_for(&[self.pose, self.hands, self.eos], timeout)?;
        if wake != Wake::Shutdown {
            self.eos.poll()?;
        }
        Ok(wake)
    }
    fn next_hands(&mut self) -> Result<Option<HandLandmarks>, TransportError> {
        self.hands.receive()
    }
    fn next_pose(&mut self) -> Result<Option<PoseLandmarks>, TransportError> {
        self.pose.receive()
    }
    fn publish_angles(&mut self, angles: &ArmAngles) -> Result<u64, TransportError> {
        self.angles.publish(angles)
    }
    fn publish_goals(&mut self, goals: &MotorGoals) -> Result<(), TransportError> {
        self.goals.publish(goals).map(|_| ())
    }
    /// On the control topic: the live viewer shows the calibration state, recordings keep it.
    fn calibration(&mut self, frame_id: u64, event: &CalibrationEvent) -> Result<(), TransportError> {
        let kind = match event {
            CalibrationEvent::Calibrated(_) => StageEventKind::Calibrated,
            CalibrationEvent::Forgotten => StageEventKind::CalibrationCleared,
        };
        self.eos.send(kind, frame_id)
    }
    fn frame_done(&mut self, frame_id: u64) -> Result<(), TransportError> {
        self.eos.after_output(frame_id)
    }
    fn idle(&mut self) -> Result<(), TransportError> {
        self.eos.on_idle()
    }
}

/// Poses that may wait for their hands with `ipc.every_frame`: the frame queue bounds how far
/// the pose stage can run ahead of the hands stage, far below this.
const EVERY_FRAME_MAX_PENDING: usize = 1024;

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let reconstruct_cfg = ReconstructConfig::load(&args.reconstruct_config)?;
    let nico = NicoConfig::load(&args.nico_config)?;
    let join = &reconstruct_cfg.join;
    // Every frame: a pose waits for its frame's hands as long as a publisher waits for a
    // subscriber (the hands stage publishes a sample for every frame then), and poses may
    // queue while the hands stage catches up.
    let (wait, max_pending) = match cfg.ipc.every_frame {
        true => (mimic_transport::EVERY_FRAME_STALL_TIMEOUT, EVERY_FRAME_MAX_PENDING),
        false => (Duration::from_millis(args.hands_wait_ms.unwrap_or(join.hands_wait_ms)), join.max_pending_frames),
    };
    let mut stage = ReconstructStage::new(&reconstruct_cfg, &nico, wait, max_pending).context("nico config")?;

    let transport = Transport::open(&cfg, "reconstruct").context("joining the pipeline")?;
    let q = cfg.ipc.sample_queue;
    let pose = transport.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, q)?;
    let hands = transport.sample_subscriber::<HandLandmarks>(&cfg.topics.hands, q)?;
    let angles = transport.sample_publisher::<ArmAngles>(&cfg.topics.angles)?;
    let goals = transport.sample_publisher::<MotorGoals>(&cfg.topics.goals)?;
    // After the source's end the last frame's pose and hands come within the live wait.
    let grace = Duration::from_millis(join.hands_wait_ms) + Duration::from_millis(200);
    let eos = EndOfStreamWatch::new(&transport, Stage::Reconstruct, grace)?;
    let waiter = Waiter::new()?;
    let _g = [waiter.attach(pose.listener())?, waiter.attach(hands.listener())?, waiter.attach(eos.listener())?];
    eos.send_ready()?;
    tracing::info!(domain = %cfg.ipc.domain, every_frame = cfg.ipc.every_frame, hands_wait_ms = wait.as_millis() as u64, method = reconstruct_cfg.method.name(), focal_px = reconstruct_cfg.focal_px, t_pose_frames = reconstruct_cfg.calibration.t_pose_frames, "reconstruct ready");

    let mut port = Pipeline { pose: &pose, hands: &hands, angles: &angles, goals: &goals, eos: &eos, waiter: &waiter };
    let summary = stage.run(&mut port)?;
    let hd = summary.hand_data;
    tracing::info!(
        frames = summary.frames,
        late_hands = summary.late_hands,
        hands_fresh = hd.fresh,
        hands_tracked = hd.tracked,
        hands_none = hd.none,
        "reconstruct stopped"
    );
    Ok(())
}
