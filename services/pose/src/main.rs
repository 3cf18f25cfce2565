//! `mimic-pose`: MediaPipe Pose on every frame of the pipeline (the newest when busy), publishing
//! PoseLandmarks. Runs beside `mimic-hands` on the same frames.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_pose::{ImageView, PoseConfig, PoseEstimator};
use mimic_transport::service::PipelineArgs;
use mimic_transport::{serve_frames, Stage, Transport};

#[derive(Parser)]
#[command(name = "mimic-pose", version, about = "Pose stage: frames -> MediaPipe Pose landmarks")]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Pose model settings.
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("pose.toml"))]
    pose_config: PathBuf,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let pose_cfg = PoseConfig::load(&args.pose_config)?;
    let mut estimator =
        PoseEstimator::new(&pose_cfg).context("loading the pose models (run the set-up: scripts/setup.sh)")?;
    let transport = Transport::open(&cfg, "pose").context("joining the pipeline")?;
    tracing::info!(
        domain = %cfg.ipc.domain,
        landmark_precision = %pose_cfg.landmark_precision.describe(pose_cfg.mode == mimic_pose::RunMode::Video),
        cpu = %mimic_vision::cpu::host().summary(),
        "pose ready"
    );
    let stats = serve_frames(
        &transport,
        Stage::Pose,
        &cfg.topics.pose,
        |header, pixels| {
            let view = ImageView::new(pixels, header.width, header.height, header.stride as usize)?;
            estimator.process(view, header.media_ns).map(Some)
        },
        |header, e| tracing::warn!(frame = header.frame_id, "pose failed: {e}"),
    )?;
    tracing::info!(processed = stats.processed, skipped = stats.skipped, failed = stats.failed, "pose stopped");
    Ok(())
}
