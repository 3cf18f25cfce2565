//! `mimic angles`: joint angles and NICO goals from MediaPipe-style landmark records (JSON
//! lines); the logic is `mimic_reconstruct::cli`.

use anyhow::Context;
use mimic_reconstruct::cli::{run_angles, AnglesRequest, OutputFormat};
use mimic_reconstruct::Method;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Landmark records (the JSON-lines format of shared/tools/mediapipe_reference.py).
    #[arg(long)]
    landmarks: PathBuf,
    /// Reconstruction method [default: method of config/reconstruct.toml].
    #[arg(long)]
    method: Option<Method>,
    /// Use world landmarks (metres) instead of image landmarks.
    #[arg(long)]
    world: bool,
    /// The images are mirrored (selfie) views.
    #[arg(long)]
    mirrored: bool,
    /// Ignore hand landmarks (pose only).
    #[arg(long)]
    no_hands: bool,
    /// `json` (one line per record) or `table` (for people).
    #[arg(long, default_value = "json")]
    format: OutputFormat,
    /// NICO joint configuration [default: the user's calibrated nico.toml if it exists, else
    /// config/nico.toml].
    #[arg(long)]
    nico_config: Option<PathBuf>,
    /// Reconstruction configuration [default: config/reconstruct.toml].
    #[arg(long, alias = "config")]
    reconstruct_config: Option<PathBuf>,
    /// The records as one video stream, in order, as the reconstruct service takes frames
    /// (T-pose calibration, depth-sign tracking, the angle filter, hands carried to frames
    /// without their own): the angles the pipeline would command. Default: each record alone.
    #[arg(long)]
    stream: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let req = AnglesRequest {
        landmarks: args.landmarks,
        method: args.method,
        world: args.world,
        mirrored: args.mirrored,
        no_hands: args.no_hands,
        format: args.format,
        nico_config: Some(args.nico_config.unwrap_or_else(mimic_nico::NicoConfig::in_effect_path)),
        config: args.reconstruct_config,
        stream: args.stream,
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let summary = run_angles(&req, &mut out).with_context(|| format!("mimic angles on {}", req.landmarks.display()))?;
    std::io::Write::flush(&mut out).context("writing the output")?;
    if summary.records == 0 {
        anyhow::bail!(
            "{} holds no landmark record: nothing to compute (make one with `mimic landmarks IMAGES... -o FILE.jsonl`)",
            req.landmarks.display()
        );
    }
    tracing::info!(
        records = summary.records,
        with_person = summary.records_with_person,
        arms_with_hand = summary.arms_with_hand,
        "done"
    );
    Ok(())
}
