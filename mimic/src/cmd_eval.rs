//! `mimic eval`: the paper's experiment on datasets (logic in `mimic_eval::command`; this file
//! parses the arguments and supplies our perception).

use anyhow::Context;
use mimic_common::inputs::{InputError, InputPolicy, InputTally};
use mimic_eval::command::{CalibrationSource, EvalCommand, FilterOverrides};
use mimic_eval::cross_validate::CrossValidateBy;
use mimic_eval::Observation;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset manifest (JSON lines: `image`, `truth_deg`, optional `table_deg`, `body`, `pose`,
    /// `view_deg`, `camera`); repeat it to evaluate several sets together (their bodies pooled).
    #[arg(long, required = true)]
    pub manifest: Vec<PathBuf>,
    /// Landmark records (JSON lines, joined by `source` = the manifest's `image`), one per
    /// `--manifest` in the same order; without it our own inference (MediaPipe's models through
    /// mimic-pose and mimic-hands, static mode) runs on every image.
    #[arg(long)]
    pub landmarks: Vec<PathBuf>,
    /// Reconstruction method: improved (the default) or paper (the paper's formulas, exactly).
    #[arg(long, default_value = "improved")]
    pub method: String,
    /// Which landmarks feed the geometry: image (the paper's) or world.
    #[arg(long, default_value = "image")]
    pub landmark_source: String,
    /// Do not substitute hand landmarks (pose only for every arm).
    #[arg(long)]
    pub no_hands: bool,
    /// Our inference: no hands from the pose (MediaPipe Holistic's hand path for arms the palm
    /// detector missed, `[from_pose]` of config/hands.toml, on by default): the palm path alone.
    #[arg(long)]
    pub no_hands_from_pose: bool,
    /// Output folder (results.json, report.md, PNG figures).
    #[arg(long, alias = "out")]
    pub out_dir: PathBuf,
    /// TrueType font for the figures' text.
    #[arg(long, default_value = mimic_eval::plots::DEFAULT_FONT)]
    pub font: PathBuf,
    /// Camera focal length in pixels for `--method improved` (default: each record's
    /// `camera.K[0][0]`, when the manifest has it): shoulder pitch of calibrated bodies is lifted
    /// under perspective.
    #[arg(long)]
    pub focal_px: Option<f64>,
    /// Ignore the manifest's camera intrinsics (scaled orthographic unless `--focal-px`).
    #[arg(long)]
    pub no_manifest_focal: bool,
    /// Calibrate every body of the manifest on this one record (its `image`), e.g. a sequence's
    /// first frame, whatever it looks like (default: each body's records that look like a frontal
    /// T-pose, found without labels).
    #[arg(long)]
    pub calibrate_image: Option<String>,
    /// No T-pose calibration (every body as an uncalibrated stranger).
    #[arg(long, conflicts_with = "calibrate_image")]
    pub no_calibration: bool,
    /// Filter the angles over time (one-euro, `[filter]` of config/reconstruct.toml, enabled
    /// whatever the file says): the manifest's records in order are consecutive video frames.
    /// Writes the filter's measured lag to filter.json.
    #[arg(long)]
    pub filter: bool,
    /// Override the filter's `min_cutoff_hz` for `--filter`.
    #[arg(long)]
    pub filter_min_cutoff_hz: Option<f64>,
    /// Override the filter's `beta` (Hz per deg/s) for `--filter`.
    #[arg(long)]
    pub filter_beta: Option<f64>,
    /// Frame rate of the sequence for `--filter` and `--track-signs`.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// `--method improved` over a video: the manifest's records in order are consecutive frames
    /// (at `--fps`), and each frame's depth-sign choice also weighs the previous frame's limb
    /// directions (temporal depth-sign consistency).
    #[arg(long)]
    pub track_signs: bool,
    /// Over a sequence: hands measured on every N-th frame only, the frames between taking the
    /// last ones carried with the pose's wrists, as the live hands stage does when the CPU is
    /// short (hands.toml max_frame_stride); what that costs against every frame measured.
    #[arg(long, value_name = "N")]
    pub hands_every: Option<u32>,
    /// Also run the improved method's ingredient ablation (writes ablation.md / ablation.json).
    #[arg(long)]
    pub ablation: bool,
    /// Leave-one-out cross-validation (`body`): every data-chosen setting of the improved method
    /// chosen on the other bodies, the held-out body scored (writes cross_validation.md / .json,
    /// and the held-out predictions as results.json).
    #[arg(long)]
    pub cross_validate: Option<CrossValidateBy>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Our inference: stop at the first image that cannot be read instead of skipping it (as a
    /// missed detection) with a warning.
    #[arg(long)]
    pub strict: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cmd = EvalCommand {
        manifests: args.manifest,
        landmarks: args.landmarks,
        observer_label: format!(
            "our inference (mimic-pose + mimic-hands, static mode, config/pose.toml + config/hands.toml{})",
            if args.no_hands_from_pose { ", no hands from the pose" } else { "" }
        ),
        method: args.method.parse()?,
        landmark_source: args.landmark_source.parse()?,
        use_hands: !args.no_hands,
        out_dir: args.out_dir,
        font: args.font,
        focal_px: args.focal_px,
        manifest_focal: !args.no_manifest_focal,
        calibration: match (args.no_calibration, args.calibrate_image) {
            (true, _) => CalibrationSource::Off,
            (false, Some(image)) => CalibrationSource::Image(image),
            (false, None) => CalibrationSource::TPoses,
        },
        filter: args
            .filter
            .then_some(FilterOverrides { min_cutoff_hz: args.filter_min_cutoff_hz, beta: args.filter_beta }),
        fps: args.fps,
        track_signs: args.track_signs,
        hands_every: args.hands_every,
        ablation: args.ablation,
        cross_validate: args.cross_validate,
        show_progress: !args.quiet,
    };
    let mut inference = if cmd.landmarks.is_empty() {
        Some(Inference::new(!args.no_hands_from_pose).context("starting our inference (or pass --landmarks)")?)
    } else {
        None
    };
    // The input policy for our inference's images: skipped with a warning (a missed detection),
    // or under --strict the first stops the run.
    let mut tally = InputTally::new(InputPolicy { strict: args.strict });
    let mut stopped: Option<InputError> = None;
    let result = mimic_eval::command::run(&cmd, |_, image| match inference.as_mut() {
        _ if stopped.is_some() => Observation::Miss { reason: "not observed (stopped by --strict)".into() },
        Some(inf) => match inf.observe(image) {
            Ok(observation) => {
                tally.read_one();
                observation
            }
            Err(reason) => {
                if let Err(e) = tally.skip(image.display(), &reason) {
                    stopped = Some(e);
                }
                Observation::Miss { reason: format!("cannot read image: {reason}") }
            }
        },
        None => Observation::Miss { reason: "no landmark source".into() },
    });
    if let Some(e) = stopped {
        return Err(e.into());
    }
    let text = result.context("mimic eval")?;
    if tally.read() > 0 {
        // The count of skipped images, if any (a run that read none failed above, as nothing
        // was observed).
        tally.finish()?;
    }
    crate::terminal::print_stdout(&text)?;
    Ok(())
}

/// Our perception in static-image mode (as MediaPipe's reference runs: every image on its own).
struct Inference {
    pose: mimic_pose::PoseEstimator,
    hands: mimic_hands::HandEstimator,
    timestamp_ns: u64,
}

impl Inference {
    /// `hands_from_pose` false turns `[from_pose]` of config/hands.toml off.
    fn new(hands_from_pose: bool) -> anyhow::Result<Self> {
        let pose_cfg =
            mimic_pose::PoseConfig { mode: mimic_pose::RunMode::Static, ..mimic_pose::PoseConfig::load_default()? };
        let mut hands_cfg = mimic_hands::HandsConfig {
            mode: mimic_hands::RunMode::Static,
            ..mimic_hands::HandsConfig::load_default()?
        };
        hands_cfg.from_pose.enabled &= hands_from_pose;
        Ok(Self {
            pose: mimic_pose::PoseEstimator::new(&pose_cfg)
                .context("pose models (run the set-up: mimic models fetch)")?,
            hands: mimic_hands::HandEstimator::new(&hands_cfg)
                .context("hand models (run the set-up: mimic models fetch)")?,
            timestamp_ns: 0,
        })
    }

    /// The image's observation; one that cannot be processed is a miss with its reason (never
    /// dropped); `Err`: the image cannot be read (why), for the input policy.
    fn observe(&mut self, image: &Path) -> Result<Observation, String> {
        self.timestamp_ns += 33_333_000;
        let img = match mimic_vision::image_ops::decode_image_file(image) {
            Ok(img) => img,
            Err(e) => return Err(e.source.to_string()),
        };
        let pose = match self.pose.process(img.view(), self.timestamp_ns) {
            Ok(p) => p,
            Err(e) => return Ok(Observation::Miss { reason: format!("pose inference failed: {e}") }),
        };
        // The palm path, then hands from the pose for arms it missed (when enabled).
        let hands = match self.hands.process_with_pose(img.view(), &pose) {
            Ok(h) => h,
            Err(e) => return Ok(Observation::Miss { reason: format!("hand inference failed: {e}") }),
        };
        Ok(Observation::from_samples(pose, hands))
    }
}
