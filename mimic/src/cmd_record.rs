//! `mimic record`: records every topic of a running pipeline into one MCAP file, until Ctrl-C.

use std::path::PathBuf;

use mimic_common::config::{ImageEncoding, PipelineConfig};

#[derive(clap::Args)]
pub struct Args {
    /// Session file [default: <recorder.output_dir>/session-<unix time>.mcap].
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Pipeline config (topics, domain, recorder settings).
    #[arg(long, default_value_os_t = PipelineConfig::default_path())]
    config: PathBuf,
    /// iceoryx2 domain: pipelines in different domains never see each other [default: $MIMIC_DOMAIN,
    /// else ipc.domain of the pipeline config].
    #[arg(long)]
    domain: Option<String>,
    /// Record frames losslessly as foxglove.RawImage (exact replay).
    #[arg(long)]
    raw_images: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = PipelineConfig::load_with_overrides(Some(&args.config), args.domain.as_deref())?;
    if args.raw_images {
        cfg.recorder.image_encoding = ImageEncoding::Raw;
    }
    let summary = mimic_recorder::record::run(&cfg, &args.config, args.output)?;
    // A recording of nothing (the control topic carries the recorder's own events): the
    // pipeline runs elsewhere, or not at all.
    if summary.received.iter().all(|(topic, n)| *n == 0 || topic == "control") {
        anyhow::bail!(
            "{} holds nothing: no sample arrived in domain {:?} while it recorded; start the pipeline first \
             (`mimic launch`), or pass the running pipeline's --domain",
            summary.path.display(),
            cfg.ipc.domain
        );
    }
    println!("{}", summary.path.display());
    Ok(())
}
