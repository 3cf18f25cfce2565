//! `mimic`: the NICO Mimic command line. Each subcommand is a thin module over a library crate.

mod cmd_angles;
mod cmd_bench;
mod cmd_doctor;
mod cmd_eval;
mod cmd_landmarks;
mod cmd_launch;
mod cmd_models;
mod cmd_profile;
mod cmd_record;
mod cmd_render;
mod cmd_replay;
mod cmd_servo;
mod cmd_servo_sim;
mod launch;
mod watch;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "mimic", version, about = "NICO Mimic: NICO imitates a person's arm gestures from one RGB camera")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Joint angles and motor goals from MediaPipe-style landmark records (JSON lines).
    Angles(cmd_angles::Args),
    /// This machine's speed: CPU, precision chosen, stage CPU per frame against MediaPipe
    /// 0.10.14 alternating, pipeline capacity and latency at 30 fps against their targets.
    Bench(cmd_bench::Args),
    /// What is wrong with this machine: models, ONNX Runtime, CPU, shared memory, cameras, serial
    /// ports, config files (and, with --port, the servos), one line per check.
    Doctor(cmd_doctor::Args),
    /// The paper's experiment: reconstruct every image of a dataset and compare with ground truth.
    Eval(cmd_eval::Args),
    /// Pose and hand landmarks for images or a video, in the MediaPipe reference JSON-lines schema.
    Landmarks(cmd_landmarks::Args),
    /// Start the pipeline's processes (all by default).
    Launch(cmd_launch::Args),
    /// Fetch, convert, inspect and run the MediaPipe models.
    Models(cmd_models::Args),
    /// Per-stage and end-to-end latency from a recording.
    Profile(cmd_profile::Args),
    /// Record every topic of a running pipeline to MCAP.
    Record(cmd_record::Args),
    /// Draw the human skeleton beside NICO's arm pose for one frame (PNG).
    Render(cmd_render::Args),
    /// Publish a recorded session's topics back onto the pipeline.
    Replay(cmd_replay::Args),
    /// NICO's servos by hand: scan the bus, calibrate the joints, move, neutral, park.
    Servo(cmd_servo::Args),
    /// Simulated NICO servo bus on a pseudo-terminal.
    ServoSim(cmd_servo_sim::Args),
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Angles(a) => cmd_angles::run(a),
        Command::Bench(a) => cmd_bench::run(a),
        Command::Doctor(a) => cmd_doctor::run(a),
        Command::Eval(a) => cmd_eval::run(a),
        Command::Landmarks(a) => cmd_landmarks::run(a),
        Command::Launch(a) => cmd_launch::run(a),
        Command::Models(a) => cmd_models::run(a),
        Command::Profile(a) => cmd_profile::run(a),
        Command::Record(a) => cmd_record::run(a),
        Command::Render(a) => cmd_render::run(a),
        Command::Replay(a) => cmd_replay::run(a),
        Command::Servo(a) => cmd_servo::run(a),
        Command::ServoSim(a) => cmd_servo_sim::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", mimic_transport::service::error_report(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}
