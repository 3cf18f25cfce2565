//! `mimic landmarks`: pose and hand landmarks for images or videos, in the JSON-lines schema of
//! `shared/tools/mediapipe_reference.py` (logic: `mimic_perception::landmarks`).

use std::path::PathBuf;

use anyhow::Context;
use mimic_hands::HandsConfig;
use mimic_perception::landmarks::{self, median_p95, RunOptions};
use mimic_pose::{PoseConfig, RunMode};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Mode {
    /// Detect on every frame (static_image_mode=True).
    Static,
    /// Track across frames and smooth (static_image_mode=False).
    Video,
}

#[derive(clap::Args)]
pub struct Args {
    /// Image files (JPEG, PNG) and/or video files (via ffmpeg), processed in order as one stream.
    /// An input that cannot be read is skipped with a warning (its record says `"error": "cannot
    /// read"`); the command fails when none can be read.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// How frames relate: `static` detects in every image on its own, `video` tracks across the
    /// inputs as consecutive frames.
    #[arg(long, value_enum, default_value = "static")]
    mode: Mode,
    /// The .jsonl file to write [default: stdout].
    #[arg(long, short, alias = "out")]
    output: Option<PathBuf>,
    /// Pose settings (models, thresholds, smoothing) [default: config/pose.toml].
    #[arg(long)]
    pose_config: Option<PathBuf>,
    /// Hands settings [default: config/hands.toml].
    #[arg(long)]
    hands_config: Option<PathBuf>,
    /// No pose model: records carry hands only.
    #[arg(long)]
    no_pose: bool,
    /// No hand models: records carry the pose only.
    #[arg(long)]
    no_hands: bool,
    /// Pose smooth_landmarks=False (video mode).
    #[arg(long)]
    no_smooth: bool,
    /// Most hands per frame, at least 1 [default: max_num_hands of config/hands.toml].
    #[arg(long)]
    max_num_hands: Option<usize>,
    /// Add "label_unmirrored" (Left <-> Right) to each hand.
    #[arg(long)]
    flip_for_handedness: bool,
    /// Also hands from the frame's pose (MediaPipe Holistic's hand path) for sides the palm
    /// detector missed, as `mimic eval` does; without it the output is MediaPipe's legacy Hands.
    #[arg(long, conflicts_with_all = ["no_pose", "no_hands"])]
    hands_from_pose: bool,
    /// Print per-frame latency figures (median, p95) of each stage at the end.
    #[arg(long)]
    bench: bool,
    /// Stop at the first input that cannot be read instead of skipping it with a warning.
    #[arg(long)]
    strict: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut pose = match &args.pose_config {
        Some(p) => PoseConfig::load(p),
        None => PoseConfig::load_default(),
    }
    .context("pose configuration")?;
    if args.no_smooth {
        pose.smooth_landmarks = false;
    }
    let mut hands = match &args.hands_config {
        Some(p) => HandsConfig::load(p),
        None => HandsConfig::load_default(),
    }
    .context("hands configuration")?;
    if let Some(n) = args.max_num_hands {
        anyhow::ensure!(n >= 1, "--max-num-hands must be at least 1");
        hands.max_num_hands = n;
    }
    let opts = RunOptions {
        inputs: args.inputs.clone(),
        mode: match args.mode {
            Mode::Static => RunMode::Static,
            Mode::Video => RunMode::Video,
        },
        pose: (!args.no_pose).then_some(pose),
        hands: (!args.no_hands).then_some(hands),
        flip_for_handedness: args.flip_for_handedness,
        hands_from_pose: args.hands_from_pose,
        policy: mimic_common::inputs::InputPolicy { strict: args.strict },
    };
    let summary = match &args.output {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = std::io::BufWriter::new(file);
            landmarks::run(&opts, &mut w)?
        }
        None => landmarks::run(&opts, &mut std::io::stdout().lock())?,
    };
    tracing::info!(
        "{} frames ({} unreadable); person detector ran on {}, palm detector on {}",
        summary.frames,
        summary.unreadable,
        summary.pose_detector_runs,
        summary.palm_detector_runs
    );
    if args.bench {
        for (name, v) in [("decode", &summary.decode_ms), ("pose", &summary.pose_ms), ("hands", &summary.hands_ms)] {
            if let Some((median, p95)) = median_p95(v) {
                crate::terminal::print_stdout(&format!(
                    "{name}: median {median:.2} ms, p95 {p95:.2} ms over {} frames\n",
                    v.len()
                ))?;
            }
        }
    }
    Ok(())
}
