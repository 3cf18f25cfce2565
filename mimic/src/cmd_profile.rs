//! `mimic profile`: per-stage and end-to-end latency of a recorded session, and a plot.

use std::path::PathBuf;

use anyhow::Context;
use mimic_recorder::reader::Recording;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (.mcap).
    session: PathBuf,
    /// Latency plot to write (SVG) [default: beside the recording, <name>.latency.svg].
    #[arg(long)]
    plot: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let rec = Recording::open(&args.session)?;
    let profile = mimic_recorder::profile::profile(&rec);
    print!("{}", profile.table());
    let plot = args.plot.unwrap_or_else(|| args.session.with_extension("latency.svg"));
    std::fs::write(&plot, profile.svg()).with_context(|| format!("writing {}", plot.display()))?;
    println!("latency plot: {}", plot.display());
    Ok(())
}
