//! `mimic-recorder`: records every topic of a pipeline into one MCAP file per session, until
//! SIGINT/SIGTERM, then finalises the file.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use mimic_transport::service::PipelineArgs;

#[derive(Parser)]
#[command(name = "mimic-recorder", version, about = "Recorder stage: every topic -> one MCAP file per session")]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Session file [default: <recorder.output_dir>/session-<unix time>.mcap].
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Record frames losslessly as foxglove.RawImage (overrides recorder.image_encoding).
    #[arg(long)]
    raw_images: bool,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let mut cfg = args.pipeline.load()?;
    if args.raw_images {
        cfg.recorder.image_encoding = mimic_common::config::ImageEncoding::Raw;
    }
    // The path is in the log line that starts the recording (`mimic record` and `mimic launch`
    // name it again when they end).
    mimic_recorder::record::run(&cfg, &args.pipeline.config, args.output)?;
    Ok(())
}
