//! `mimic`: the NICO Mimic command line. Each subcommand is a thin module over a library crate.
//!
//! # Conventions (every option follows them; `docs/cli.md` says the same for users)
//!
//! - `--config FILE` is the pipeline config (`config/pipeline.toml`: topics, domain, queues,
//!   capture / recorder / launch settings) in every command that takes one, as in the service
//!   binaries. Every other config is `--<name>-config FILE`: `--pose-config`, `--hands-config`,
//!   `--reconstruct-config`, `--nico-config`, `--motors-config`.
//! - `-o, --output FILE` is the file a command exists to write; `--out-dir DIR` the folder it
//!   writes into. A file written beside the command's main work keeps the noun of what it is
//!   (`launch --record FILE.mcap`, `profile --plot FILE.svg`).
//! - `--domain NAME` is the iceoryx2 domain; `--strict` stops at the first unreadable image or
//!   frame instead of skipping it (the one input policy, `mimic_common::inputs`).
//! - Every option and argument has help text. A default clap knows shows as `[default: X]`; one
//!   taken from a config file or the environment is written in the same form in the help text,
//!   e.g. `[default: capture.rate_fps of the pipeline config]`.
//! - A list is comma-separated and its help says so (`--only pose,hands`).
//! - A renamed option keeps its old spelling as a hidden alias for a release.
//! - stdout carries the command's data and results, stderr its logs (coloured only on a
//!   terminal, never with `NO_COLOR`). An error says what is wrong and what to do, and a command
//!   that did none of its work exits non-zero. A data command whose reader goes away (`| head`)
//!   ends quietly (`terminal`).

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
mod terminal;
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

impl Command {
    /// Whether the command owns processes, a recording or the servos, which it must always
    /// stop, finalise or leave safe, whatever happens to its stdout.
    fn owns_processes(&self) -> bool {
        matches!(
            self,
            Command::Launch(_)
                | Command::Record(_)
                | Command::Replay(_)
                | Command::Servo(_)
                | Command::ServoSim(_)
                | Command::Bench(_)
        )
    }
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    let cli = Cli::parse();
    if !cli.command.owns_processes() {
        terminal::end_quietly_on_broken_pipe();
    }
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
        Err(e) if terminal::is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", mimic_transport::service::error_report(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every option and argument of every subcommand, with the subcommand's path.
    fn every_arg(cmd: &clap::Command, path: &str, out: &mut Vec<(String, clap::Arg)>) {
        for arg in cmd.get_arguments() {
            out.push((path.to_string(), arg.clone()));
        }
        for sub in cmd.get_subcommands() {
            every_arg(sub, &format!("{path} {}", sub.get_name()), out);
        }
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn every_option_and_argument_has_help_text() {
        let mut args = Vec::new();
        every_arg(&Cli::command(), "mimic", &mut args);
        assert!(args.len() > 80, "{} arguments", args.len());
        let undocumented: Vec<String> = args
            .iter()
            .filter(|(_, a)| !a.is_hide_set() && !matches!(a.get_id().as_str(), "help" | "version"))
            .filter(|(_, a)| a.get_help().is_none_or(|h| h.to_string().trim().is_empty()))
            .map(|(path, a)| format!("{path} {}", a.get_id()))
            .collect();
        assert!(undocumented.is_empty(), "options without help text: {undocumented:?}");
    }

    /// `--config` is the pipeline config wherever it appears; outputs are `--output`/`-o` or
    /// `--out-dir`; the old spellings still parse.
    #[test]
    fn one_vocabulary_and_the_old_spellings_still_parse() {
        let mut args = Vec::new();
        every_arg(&Cli::command(), "mimic", &mut args);
        for (path, a) in &args {
            let long = a.get_long().unwrap_or_default();
            if long == "config" {
                let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
                assert!(help.starts_with("Pipeline config"), "{path} --config is not the pipeline config: {help}");
            }
            assert!(
                !matches!(long, "out" | "output-dir" | "outdir"),
                "{path} --{long}: outputs are --output/-o (a file) or --out-dir (a folder)"
            );
        }
        for old in [
            vec!["mimic", "landmarks", "a.jpg", "--out", "x.jsonl"],
            vec!["mimic", "render", "--landmarks", "l.jsonl", "--frame", "0", "--out", "x.png"],
            vec!["mimic", "eval", "--manifest", "m.jsonl", "--out", "d"],
            vec!["mimic", "angles", "--landmarks", "l.jsonl", "--config", "r.toml"],
            vec!["mimic", "servo-sim", "--config", "n.toml", "--link", "/tmp/x"],
            vec!["mimic", "models", "run", "m", "--input", "a.npy", "--output-dir", "d"],
        ] {
            if let Err(e) = Cli::try_parse_from(&old) {
                panic!("{old:?}: {e}");
            }
        }
    }
}
