//! `mimic-bridge`: chosen topics of this host's pipeline to and from another host, over Zenoh
//! (see config/bridge.toml). The loops are `mimic_bridge::export` and `mimic_bridge::import`;
//! this binary parses the flags, opens the transport and the Zenoh session and implements the
//! loops' ports with them (the binary's own modules under `service/`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use mimic_bridge::BridgeConfig;
use mimic_transport::service::PipelineArgs;

mod service;

#[derive(Parser)]
#[command(
    name = "mimic-bridge",
    version,
    about = "Bridge stage: chosen pipeline topics to and from another host over Eclipse Zenoh"
)]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// What to export and import, and how to reach the peer.
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("bridge.toml"))]
    bridge_config: PathBuf,
    /// Only check the bridge config (as at start, before any socket) and exit: 0 when valid.
    #[arg(long)]
    check: bool,
}

/// Log filter unless RUST_LOG says otherwise: ours at info, Zenoh's from warn (its info lines are
/// per-session chatter), without its warning that gossip is off (the bridge turns it off on
/// purpose: it talks only to the endpoints its file names, so no data crosses another peer).
const DEFAULT_LOG: &str = "info,zenoh=warn,zenoh::net::routing::hat::peer=error";

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG)),
        )
        .with_ansi(mimic_transport::service::stderr_colour())
        .with_writer(std::io::stderr)
        .init();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let pipeline = args.pipeline.load()?;
    // Validated (endpoints, authentication) before any socket is opened.
    let cfg: BridgeConfig = mimic_common::config::load_toml(&args.bridge_config)?;
    if args.check {
        println!("{}: valid", args.bridge_config.display());
        return Ok(());
    }
    let summary = service::run(&cfg, &pipeline).context("bridge")?;
    tracing::info!(
        exported = ?summary.exported,
        imported = ?summary.imported,
        refused = ?summary.refused,
        lost = ?summary.lost,
        import_queue_full = summary.import_queue_full,
        too_old = ?summary.too_old,
        "bridge stopped"
    );
    Ok(())
}
