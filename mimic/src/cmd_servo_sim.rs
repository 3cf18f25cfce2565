//! `mimic servo-sim`: a simulated NICO servo bus on a pseudo-terminal, as its own process.
//! Creates a pty, symlinks it at `--link`, serves every servo of the config until SIGINT or
//! SIGTERM, then removes the link. Logic: `mimic_motors::emulator`.

use std::path::PathBuf;

use anyhow::Context;
use mimic_motors::emulator::{Emulator, EmulatorConfig, Fault};
use mimic_nico::{NicoConfig, Protocol};

#[derive(clap::Args)]
pub struct Args {
    /// Protocol the servos speak (default: bus.protocol of the config).
    #[arg(long, value_parser = ["1.0", "2.0"])]
    protocol: Option<String>,
    /// Baud rate the servos listen at (default: bus.baud of the config); clients at another rate get no answer.
    #[arg(long)]
    baud: Option<u32>,
    /// NICO config with the servos to emulate (default: config/nico.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where to symlink the pseudo-terminal (point bus.port of the driver's config here).
    #[arg(long)]
    link: PathBuf,
    /// Delay each answer by its time on a real wire at the baud rate.
    #[arg(long)]
    wire_time: bool,
    /// Inject a fault: ID=no-reply | ID=checksum | ID=hw:BITS (combine kinds with commas); repeatable.
    #[arg(long = "fault")]
    faults: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let path = args.config.unwrap_or_else(|| mimic_common::config::config_dir().join("nico.toml"));
    let nico = NicoConfig::load(&path)?;
    let mut cfg = EmulatorConfig::from_nico(&nico);
    if let Some(p) = args.protocol.as_deref() {
        cfg.protocol = if p == "1.0" { Protocol::V1 } else { Protocol::V2 };
    }
    if let Some(b) = args.baud {
        cfg.baud = b;
    }
    cfg.model_wire_time = args.wire_time;
    let faults = args
        .faults
        .iter()
        .map(|f| Fault::parse_spec(f).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (tx, rx) = std::sync::mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .context("installing the SIGINT/SIGTERM handler")?;
    let (protocol, baud, count) = (cfg.protocol, cfg.baud, cfg.servos.len());
    let emulator = Emulator::start_with_link(cfg, &args.link)?;
    for (id, fault) in faults {
        anyhow::ensure!(emulator.set_fault(id, fault), "--fault: no servo with id {id} in {}", path.display());
        tracing::warn!(id, ?fault, "servo-sim: fault injected");
    }
    tracing::info!(
        servos = count,
        protocol = mimic_motors::controller::protocol_name(protocol),
        baud,
        pty = %emulator.slave_path().display(),
        link = %args.link.display(),
        "servo-sim: serving until SIGINT/SIGTERM"
    );
    // Wait for the signal; a closed channel (handler gone) also ends the run.
    let _ = rx.recv();
    let stats = emulator.stats();
    emulator.stop();
    tracing::info!(
        packets = stats.packets,
        rejected = stats.rejected,
        replies = stats.replies,
        "servo-sim: stopped, link removed"
    );
    Ok(())
}
