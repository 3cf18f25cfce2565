//! `mimic-motors`: drives NICO's arm servos (a simulated bus by default, see config/motors.toml)
//! from the motor goals on the pipeline, and publishes the robot's state every control cycle.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::clock::monotonic_ns;
use mimic_common::{MotorGoals, RobotState, SampleMeta};
use mimic_motors::{MotorController, MotorsConfig};
use mimic_nico::NicoConfig;
use mimic_transport::service::PipelineArgs;
use mimic_transport::{EndOfStreamWatch, Stage, Transport, Waiter, Wake};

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
    /// NICO's joints, servo ids and bus.
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("nico.toml"))]
    nico_config: PathBuf,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let nico = NicoConfig::load(&args.nico_config)?;
    let motors_cfg = MotorsConfig::load(&args.motors_config)?;
    let mut motors = MotorController::open(&nico, &motors_cfg).context("opening the servo bus")?;
    let period_ns = motors.cycle_period_ns().max(1_000_000);

    let transport = Transport::open(&cfg, "motors").context("joining the pipeline")?;
    let goals_sub = transport.sample_subscriber::<MotorGoals>(&cfg.topics.goals, cfg.ipc.sample_queue)?;
    let state_pub = transport.sample_publisher::<RobotState>(&cfg.topics.robot_state)?;
    let eos = EndOfStreamWatch::new(
        &transport,
        Stage::Motors,
        Duration::from_nanos(period_ns * 3) + Duration::from_millis(300),
    )?;
    let waiter = Waiter::new()?;
    let _g = [waiter.attach(goals_sub.listener())?, waiter.attach(eos.listener())?];
    eos.send_ready()?;
    tracing::info!(port = motors.port(), cycle_hz = 1e9 / period_ns as f64, domain = %cfg.ipc.domain, "motors ready");

    // The goals the current state answers to (frame identity and timing for the profile).
    let mut last_goal_meta: Option<SampleMeta> = None;
    let mut pending_output: Option<u64> = None;
    let mut next_step_ns = monotonic_ns();
    let result = loop {
        let now = monotonic_ns();
        let wait = Duration::from_nanos(next_step_ns.saturating_sub(now));
        let wake = match waiter.wait_for(&[&goals_sub, &eos], wait) {
            Ok(w) => w,
            Err(e) => break Err(anyhow::Error::from(e)),
        };
        if wake == Wake::Shutdown {
            break Ok(());
        }
        if let Err(e) = eos.poll() {
            break Err(e.into());
        }
        let mut receive_error = None;
        loop {
            match goals_sub.receive() {
                Ok(Some(goals)) => {
                    let received_ns = monotonic_ns();
                    motors.submit_goals(&goals, received_ns);
                    last_goal_meta = Some(SampleMeta { received_ns, ..goals.meta });
                    pending_output = Some(goals.meta.frame_id);
                }
                Ok(None) => break,
                Err(e) => {
                    receive_error = Some(e);
                    break;
                }
            }
        }
        if let Some(e) = receive_error {
            break Err(e.into());
        }
        let now = monotonic_ns();
        if now < next_step_ns {
            continue;
        }
        next_step_ns = if now > next_step_ns + period_ns { now + period_ns } else { next_step_ns + period_ns };
        let mut state = match motors.step(now) {
            Ok(s) => s,
            // A signal can interrupt a bus transfer (poll() is never restarted): that is the stop.
            Err(_) if mimic_transport::shutdown_requested() => break Ok(()),
            Err(e) => break Err(anyhow::Error::from(e).context("servo bus failed")),
        };
        state.meta =
            last_goal_meta.unwrap_or(SampleMeta { received_ns: now, capture_ns: now, ..SampleMeta::default() });
        if let Err(e) = state_pub.publish(&state) {
            break Err(e.into());
        }
        if let Some(frame_id) = pending_output.take() {
            if let Err(e) = eos.after_output(frame_id) {
                break Err(e.into());
            }
        } else if let Err(e) = eos.on_idle() {
            break Err(e.into());
        }
    };
    // Torque off / hold as configured, whatever ended the loop.
    if let Err(e) = motors.shutdown() {
        tracing::error!("shutting the servos down: {e}");
    }
    tracing::info!("motors stopped");
    result
}
