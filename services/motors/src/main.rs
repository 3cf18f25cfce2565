//! `mimic-motors`: drives NICO's arm servos (a simulated bus by default, see config/motors.toml)
//! from the motor goals on the pipeline, and publishes the robot's state every control cycle.
//! The loop is `mimic_motors::stage`; this binary parses the flags, opens the servo bus and the
//! transport and implements the stage's port with the transport.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::{MotorGoals, RobotState};
use mimic_motors::stage::{self, MotorsPort};
use mimic_motors::{MotorController, MotorsConfig};
use mimic_nico::{NicoConfig, Protocol};
use mimic_transport::service::PipelineArgs;
use mimic_transport::{
    EndOfStreamWatch, SamplePublisher, SampleSubscriber, Stage, Transport, TransportError, Waiter, Wake,
};

#[derive(Parser)]
#[command(
    name = "mimic-motors",
    version,
    about = "Motors stage: motor goals -> NICO's servos (simulated by default) -> robot state"
)]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Motor driver settings (simulate, cycle rate, watchdog, exit behaviour).
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("motors.toml"))]
    motors_config: PathBuf,
    /// NICO's joints, servo ids and bus [default: the user's calibrated nico.toml,
    /// $XDG_CONFIG_HOME/nico-mimic/nico.toml, if it exists, else config/nico.toml].
    #[arg(long, default_value_os_t = mimic_nico::NicoConfig::in_effect_path())]
    nico_config: PathBuf,
    /// Drive the real servos on this serial port (e.g. /dev/ttyUSB0): overrides bus.port of the
    /// NICO config and `simulate` of the motors config.
    #[arg(long)]
    port: Option<PathBuf>,
    /// Dynamixel protocol of the servos (overrides bus.protocol).
    #[arg(long, value_parser = ["1.0", "2.0"])]
    protocol: Option<String>,
    /// Baud rate of the bus (overrides bus.baud).
    #[arg(long)]
    baud: Option<u32>,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

/// The stage's port on the pipeline's topics.
struct Pipeline<'a> {
    goals: &'a SampleSubscriber<MotorGoals>,
    state: &'a SamplePublisher<RobotState>,
    eos: &'a EndOfStreamWatch,
    waiter: &'a Waiter,
}

impl MotorsPort for Pipeline<'_> {
    type Error = TransportError;
    fn wait(&mut self, timeout: Duration) -> Result<Wake, TransportError> {
        let wake = self.waiter.wait_for(&[self.goals, self.eos], timeout)?;
        if wake != Wake::Shutdown {
            self.eos.poll()?;
        }
        Ok(wake)
    }
    fn next_goals(&mut self) -> Result<Option<MotorGoals>, TransportError> {
        self.goals.receive()
    }
    fn publish_state(&mut self, state: &RobotState) -> Result<(), TransportError> {
        self.state.publish(state).map(|_| ())
    }
    fn frame_done(&mut self, frame_id: u64) -> Result<(), TransportError> {
        self.eos.after_output(frame_id)
    }
    fn idle(&mut self) -> Result<(), TransportError> {
        self.eos.on_idle()
    }
    fn stop_requested(&self) -> bool {
        mimic_transport::shutdown_requested()
    }
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let mut nico = NicoConfig::load(&args.nico_config)?;
    let mut motors_cfg = MotorsConfig::load(&args.motors_config)?;
    if let Some(port) = &args.port {
        nico.bus.port = port.display().to_string();
        motors_cfg.simulate = false;
    }
    if let Some(p) = args.protocol.as_deref() {
        nico.bus.protocol = if p == "1.0" { Protocol::V1 } else { Protocol::V2 };
    }
    if let Some(baud) = args.baud {
        nico.bus.baud = baud;
    }
    tracing::info!(
        nico_config = %args.nico_config.display(),
        motors_config = %args.motors_config.display(),
        bus = if motors_cfg.simulate { "simulated".to_string() } else { nico.bus.port.clone() },
        "motors: configuration"
    );
    let mut motors = MotorController::open(&nico, &motors_cfg).context("opening the servo bus")?;
    let period_ns = stage::cycle_period_ns(&motors);

    let transport = Transport::open(&cfg, "motors").context("joining the pipeline")?;
    let goals = transport.sample_subscriber::<MotorGoals>(&cfg.topics.goals, cfg.ipc.sample_queue)?;
    let state = transport.sample_publisher::<RobotState>(&cfg.topics.robot_state)?;
    let eos = EndOfStreamWatch::new(
        &transport,
        Stage::Motors,
        Duration::from_nanos(period_ns * 3) + Duration::from_millis(300),
    )?;
    let waiter = Waiter::new()?;
    let _g = [waiter.attach(goals.listener())?, waiter.attach(eos.listener())?];
    eos.send_ready()?;
    tracing::info!(port = motors.port(), cycle_hz = 1e9 / period_ns as f64, domain = %cfg.ipc.domain, "motors ready");

    // Torque off / hold as configured, whatever ended the loop (stage::run sees to it).
    let result = stage::run(&mut motors, &mut Pipeline { goals: &goals, state: &state, eos: &eos, waiter: &waiter });
    tracing::info!("motors stopped");
    Ok(result?)
}
