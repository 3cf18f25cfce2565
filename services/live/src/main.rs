//! `mimic-live`: serves a running pipeline's topics to Foxglove over WebSocket until
//! SIGINT/SIGTERM. Started by `mimic launch --live` / `mimic replay --live`, or on its own beside
//! a pipeline (`mimic-live --domain D`); with no pipeline in the domain it waits and says so.
//! The loop is `mimic_live::stage`; this binary parses the flags, starts the server, opens the
//! transport and implements the stage's port with it.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::{ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};
use mimic_live::stage::{self, LivePort};
use mimic_live::LiveConfig;
use mimic_recorder::AnySample;
use mimic_transport::service::PipelineArgs;
use mimic_transport::{
    ControlPublisher, FrameSubscriber, SampleSubscriber, Stage, StageEvent, StageEventKind, Transport, TransportError,
    Waiter, Wake,
};

/// The environment variable naming the viewer's config file.
const LIVE_CONFIG_ENV: &str = "MIMIC_LIVE_CONFIG";

#[derive(Parser)]
#[command(name = "mimic-live", version, about = "Live view: the pipeline's topics served to Foxglove (WebSocket)")]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// HOST:PORT to listen on (overrides live.toml's addr). Anything but a loopback address
    /// serves the camera image to the network.
    #[arg(long, value_name = "HOST:PORT")]
    addr: Option<String>,
    /// The viewer's config [default: $MIMIC_LIVE_CONFIG, else config/live.toml; the variable
    /// reaches a viewer that `mimic launch --live` starts].
    #[arg(long)]
    live_config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

/// The viewer's port on the pipeline's topics: one subscriber per topic.
struct Pipeline<'a> {
    frames: &'a FrameSubscriber,
    pose: &'a SampleSubscriber<PoseLandmarks>,
    hands: &'a SampleSubscriber<HandLandmarks>,
    angles: &'a SampleSubscriber<ArmAngles>,
    goals: &'a SampleSubscriber<MotorGoals>,
    state: &'a SampleSubscriber<RobotState>,
    /// Life-cycle events: the reconstruct stage's calibration state.
    control: &'a SampleSubscriber<StageEvent>,
    control_pub: ControlPublisher,
    waiter: &'a Waiter,
}

impl LivePort for Pipeline<'_> {
    type Error = TransportError;
    fn wait(&mut self, timeout: Duration) -> Result<Wake, TransportError> {
        let inputs: [&dyn mimic_transport::Pending; 7] =
            [self.frames, self.pose, self.hands, self.angles, self.goals, self.state, self.control];
        self.waiter.wait_for(&inputs, timeout)
    }
    fn next_frame<R>(&mut self, take: impl FnOnce(&FrameHeader, &[u8]) -> R) -> Result<Option<R>, TransportError> {
        // The sample (and so its slot) is dropped when `take` has returned.
        Ok(self.frames.receive()?.map(|frame| take(frame.user_header(), frame.payload())))
    }
    fn next_sample(&mut self) -> Result<Option<AnySample>, TransportError> {
        if let Some(s) = self.pose.receive()? {
            return Ok(Some(AnySample::Pose(s)));
        }
        if let Some(s) = self.hands.receive()? {
            return Ok(Some(AnySample::Hands(s)));
        }
        if let Some(s) = self.angles.receive()? {
            return Ok(Some(AnySample::Angles(s)));
        }
        if let Some(s) = self.goals.receive()? {
            return Ok(Some(AnySample::Goals(s)));
        }
        if let Some(s) = self.state.receive()? {
            return Ok(Some(AnySample::RobotState(s)));
        }
        Ok(self.control.receive()?.map(AnySample::Control))
    }
    fn ready(&mut self) -> Result<(), TransportError> {
        self.control_pub.send(StageEventKind::Ready, 0)
    }
    fn stop_requested(&self) -> bool {
        mimic_transport::shutdown_requested()
    }
}

fn run(args: Args) -> Result<()> {
    let pipeline = args.pipeline.load()?;
    let path = args
        .live_config
        .or_else(|| std::env::var_os(LIVE_CONFIG_ENV).map(PathBuf::from))
        .unwrap_or_else(LiveConfig::default_path);
    let live = LiveConfig::load(&path)?;
    let addr = mimic_live::parse_addr(args.addr.as_deref().unwrap_or(&live.addr))?;
    let domain = pipeline.ipc.domain.clone();
    let (hub, server) = stage::start_server(&live, addr, &domain)?;

    let transport = Transport::open(&pipeline, "live").context("joining the pipeline")?;
    let q = pipeline.ipc.recorder_sample_queue;
    let topics = &pipeline.topics;
    let frames = transport.frame_subscriber(pipeline.ipc.recorder_frame_queue)?;
    let pose = transport.sample_subscriber(&topics.pose, q)?;
    let hands = transport.sample_subscriber(&topics.hands, q)?;
    let angles = transport.sample_subscriber(&topics.angles, q)?;
    let goals = transport.sample_subscriber(&topics.goals, q)?;
    let state = transport.sample_subscriber(&topics.robot_state, q)?;
    let control = transport.control_subscriber()?;
    let waiter = Waiter::new()?;
    let _guards = [
        waiter.attach(frames.listener())?,
        waiter.attach(pose.listener())?,
        waiter.attach(hands.listener())?,
        waiter.attach(angles.listener())?,
        waiter.attach(goals.listener())?,
        waiter.attach(state.listener())?,
        waiter.attach(control.listener())?,
    ];
    let mut port = Pipeline {
        frames: &frames,
        pose: &pose,
        hands: &hands,
        angles: &angles,
        goals: &goals,
        state: &state,
        control: &control,
        control_pub: transport.control_publisher(Stage::Live)?,
        waiter: &waiter,
    };
    let totals = stage::run(&mut port, hub, &live, &domain)?;
    server.shutdown_after(stage::SHUTDOWN_GRACE);
    tracing::info!(sent = totals.sent, dropped = totals.dropped, bytes = totals.sent_bytes, "live view stopped");
    Ok(())
}
