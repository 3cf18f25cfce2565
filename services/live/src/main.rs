//! `mimic-live`: serves a running pipeline's topics to Foxglove over WebSocket until
//! SIGINT/SIGTERM. Started by `mimic launch --live` / `mimic replay --live`, or on its own beside
//! a pipeline (`mimic-live --domain D`); with no pipeline in the domain it waits and says so.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use mimic_live::LiveConfig;
use mimic_transport::service::PipelineArgs;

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
    /// The viewer's config (default: $MIMIC_LIVE_CONFIG, else config/live.toml; the variable
    /// reaches a viewer that `mimic launch --live` starts).
    #[arg(long)]
    live_config: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let pipeline = args.pipeline.load()?;
    let path = args
        .live_config
        .or_else(|| std::env::var_os(LIVE_CONFIG_ENV).map(PathBuf::from))
        .unwrap_or_else(LiveConfig::default_path);
    let live = LiveConfig::load(&path)?;
    let addr = mimic_live::parse_addr(args.addr.as_deref().unwrap_or(&live.addr))?;
    mimic_live::service::run(&pipeline, &live, addr)
}
