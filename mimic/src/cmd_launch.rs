//! `mimic launch`: starts the pipeline's processes (all that the source needs by default).

use std::path::PathBuf;

use anyhow::Context;

use crate::launch::{default_bin_dir, launch, LaunchOptions};
use mimic_common::config::PipelineConfig;
use mimic_transport::Stage;

/// The stages `--only` takes.
const LAUNCHABLE: [Stage; 6] =
    [Stage::Capture, Stage::Pose, Stage::Hands, Stage::Reconstruct, Stage::Motors, Stage::Recorder];

fn parse_stage(name: &str) -> Result<Stage, String> {
    match Stage::from_name(name) {
        Some(Stage::Bridge) => Err("the bridge is started with --bridge FILE.toml".into()),
        Some(Stage::Live) => Err("the live viewer is started with --live (or --live-addr HOST:PORT)".into()),
        Some(s) if LAUNCHABLE.contains(&s) => Ok(s),
        _ => Err(format!("no stage {name:?}; the stages: {}", LAUNCHABLE.map(Stage::name).join(", "))),
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Pipeline config (topics, domain, per-service settings).
    #[arg(long, default_value_os_t = PipelineConfig::default_path())]
    config: PathBuf,
    /// `camera:N`, a video file, an image folder or glob, or a landmark .jsonl (published in
    /// place of pose and hands) [default: capture.source of the pipeline config].
    #[arg(long)]
    source: Option<String>,
    /// Record the session into this MCAP file (starts the recorder).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Record frames losslessly (foxglove.RawImage) for exact replay.
    #[arg(long)]
    raw_images: bool,
    /// Start only these stages, a comma-separated list of capture, pose, hands, reconstruct,
    /// motors, recorder [default: every stage the source needs].
    #[arg(long, value_delimiter = ',', value_parser = parse_stage, value_name = "STAGE,...")]
    only: Option<Vec<Stage>>,
    /// Also start mimic-bridge with this bridge config: topics to and from another host over
    /// Zenoh (config/bridge-perception.toml, config/bridge-robot.toml).
    #[arg(long, value_name = "FILE.toml")]
    bridge: Option<PathBuf>,
    /// Capture rate for file sources in frames per second, 0 = as fast as the pipeline takes
    /// them [default: capture.rate_fps of the pipeline config].
    #[arg(long, allow_negative_numbers = true, value_parser = mimic_transport::service::non_negative_f64)]
    rate_fps: Option<f64>,
    /// Every frame of a file source through every stage and into the recording, nothing
    /// dropped: capture waits for the slowest stage, however slow the machine, and two runs give
    /// the same angles bit for bit (sets ipc.every_frame). Refused for a camera.
    #[arg(long)]
    every_frame: bool,
    /// Plays of a file source, 0 = forever [default: capture.loop_count of the pipeline config].
    #[arg(long)]
    loop_count: Option<u32>,
    /// Stop at the first unreadable image or frame instead of skipping it with a warning.
    #[arg(long)]
    strict: bool,
    /// iceoryx2 domain: pipelines in different domains never see each other [default: $MIMIC_DOMAIN,
    /// else ipc.domain of the pipeline config].
    #[arg(long)]
    domain: Option<String>,
    /// Folder of the service binaries [default: beside this executable].
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Drive the real NICO on this serial port (e.g. /dev/ttyUSB0) instead of the simulated one.
    #[arg(long, value_name = "PORT")]
    robot: Option<PathBuf>,
    /// Dynamixel protocol of the robot's servos [default: bus.protocol of the NICO config].
    #[arg(long, requires = "robot", value_parser = ["1.0", "2.0"])]
    protocol: Option<String>,
    /// NICO config for the motors and reconstruct stages [default: the user's calibrated
    /// nico.toml, $XDG_CONFIG_HOME/nico-mimic/nico.toml, if it exists, else config/nico.toml].
    #[arg(long)]
    nico_config: Option<PathBuf>,
    /// Motors config [default: config/motors.toml].
    #[arg(long)]
    motors_config: Option<PathBuf>,
    /// After the run, print the recording's latency profile (as `mimic profile`): with a file
    /// source and `--rate-fps 0` this measures throughput and capture -> goal latency.
    #[arg(long, requires = "record")]
    profile: bool,
    /// Serve the topics live to Foxglove (WebSocket, `foxglove.websocket.v1`) on 127.0.0.1:8765
    /// (starts `mimic-live`; see config/live.toml).
    #[arg(long)]
    live: bool,
    /// Serve live on this HOST:PORT instead (implies --live); an address other than loopback
    /// exposes the camera image to the network.
    #[arg(long, value_name = "HOST:PORT")]
    live_addr: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = PipelineConfig::load_with_overrides(Some(&args.config), args.domain.as_deref())?;
    cfg.ipc.every_frame |= args.every_frame;
    let mut capture_args = Vec::new();
    // `--flag=value`: a value is never taken for a flag of its own.
    if let Some(fps) = args.rate_fps {
        capture_args.push(format!("--rate-fps={fps}"));
    }
    if let Some(n) = args.loop_count {
        capture_args.push(format!("--loop-count={n}"));
    }
    if args.strict {
        capture_args.push("--strict".into());
    }
    let (motors_args, reconstruct_args) = robot_args(&args)?;
    let record = match (args.record, &args.only) {
        (None, Some(o)) if o.contains(&Stage::Recorder) => Some(mimic_recorder::record::default_session_path(&cfg)),
        (r, _) => r,
    };
    let opts = LaunchOptions {
        config_path: args.config,
        cfg,
        source: args.source,
        record: record.clone(),
        only: args.only,
        bin_dir: match args.bin_dir {
            Some(d) => d,
            None => default_bin_dir()?,
        },
        capture_args,
        motors_args,
        reconstruct_args,
        raw_images: args.raw_images,
        live: crate::launch::live_addr(args.live, args.live_addr.as_deref())?,
        bridge: args.bridge,
        strict: args.strict,
    };
    let outcome = launch(&opts)?;
    eprintln!("summary: {}", outcome.summary);
    eprintln!("stopped: {}", outcome.describe());
    if let (Some(path), true) = (record, args.profile) {
        let rec = mimic_recorder::reader::Recording::open(&path)?;
        let profile = mimic_recorder::profile::profile(&rec);
        crate::terminal::print_stdout(&profile.table())?;
        // The same plot as `mimic profile` writes.
        let plot = path.with_extension("latency.svg");
        std::fs::write(&plot, profile.svg()).with_context(|| format!("writing {}", plot.display()))?;
        crate::terminal::print_stdout(&format!("latency plot: {}\n", plot.display()))?;
    }
    Ok(())
}

/// The motors and reconstruct stages' flags for `--robot`, `--protocol`, `--nico-config` and
/// `--motors-config`, checked before anything starts (the files load, the port exists).
fn robot_args(args: &Args) -> anyhow::Result<(Vec<String>, Vec<String>)> {
    let mut motors = Vec::new();
    let mut reconstruct = Vec::new();
    let nico_path = args.nico_config.clone().unwrap_or_else(mimic_nico::NicoConfig::in_effect_path);
    mimic_nico::NicoConfig::load(&nico_path)?;
    if let Some(path) = &args.nico_config {
        for list in [&mut motors, &mut reconstruct] {
            list.extend(["--nico-config".to_string(), path.display().to_string()]);
        }
    }
    if let Some(path) = &args.motors_config {
        mimic_motors::MotorsConfig::load(path)?;
        motors.extend(["--motors-config".to_string(), path.display().to_string()]);
    }
    if let Some(port) = &args.robot {
        anyhow::ensure!(
            port.exists(),
            "--robot {}: no such serial port; {} (`mimic doctor` checks the ports and whether you may open them)",
            port.display(),
            crate::launch::serial_ports_found()
        );
        motors.extend(["--port".to_string(), port.display().to_string()]);
        tracing::info!(port = %port.display(), nico_config = %nico_path.display(), "driving the real NICO");
    }
    if let Some(protocol) = &args.protocol {
        motors.extend(["--protocol".to_string(), protocol.clone()]);
    }
    Ok((motors, reconstruct))
}
