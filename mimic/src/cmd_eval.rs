//! `mimic eval`: the paper's experiment on a dataset (logic in the `mimic-eval` crate).

use anyhow::{bail, Context};
use mimic_eval::{EvalJob, LandmarkFile, Observation, ReconstructMethod};
use mimic_reconstruct::{LandmarkSource, Method, ReconstructOptions};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset manifest (JSON lines: `image`, `truth_deg`, optional `table_deg`, `body`, `pose`, `view_deg`).
    #[arg(long)]
    pub manifest: PathBuf,
    /// Landmark records (JSON lines, joined by `source` = the manifest's `image`); without it our
    /// own inference (MediaPipe's models through mimic-pose and mimic-hands, static mode) runs on
    /// every image.
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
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
    #[arg(long)]
    pub out: PathBuf,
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
    /// With a focal length: every angle from the perspective lift, calibrated or not (without it
    /// only calibrated bodies' shoulder pitch).
    #[arg(long)]
    pub perspective_all_angles: bool,
    /// Calibrate each body on its record with this pose label nearest to a frontal view (a T-pose
    /// facing the camera; `1` on the development set) instead of the default: every record of
    /// the body that looks like a frontal T-pose (`BodyCalibration::is_t_pose`), found without labels.
    #[arg(long)]
    pub calibrate_pose: Option<String>,
    /// Calibrate every body of the manifest on this one record (its `image`), e.g. a sequence's
    /// first frame, whatever it looks like.
    #[arg(long, conflicts_with = "calibrate_pose")]
    pub calibrate_image: Option<String>,
    /// No T-pose calibration (every body as an uncalibrated stranger).
    #[arg(long, conflicts_with_all = ["calibrate_pose", "calibrate_image"])]
    pub no_calibration: bool,
    /// The calibration also replaces the world landmarks' limb lengths by the T-pose's.
    #[arg(long)]
    pub calibrated_lengths: bool,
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
    /// Frame rate of the sequence for `--filter`.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// `--method improved` over a video: the manifest's records in order are consecutive frames
    /// (at `--fps`), and each frame's depth-sign choice also weighs the previous frame's limb
    /// directions (temporal depth-sign consistency).
    #[arg(long)]
    pub track_signs: bool,
    /// Also run the improved method's ingredient ablation (writes ablation.md / ablation.json).
    #[arg(long)]
    pub ablation: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let method: Method = args.method.parse()?;
    let landmark_source: LandmarkSource = args.landmark_source.parse()?;
    let opts =
        ReconstructOptions { method, landmark_source, use_hands: !args.no_hands, ..ReconstructOptions::default() };
    let landmarks = match &args.landmarks {
        Some(path) => Some(LandmarkFile::read(path).context("reading landmarks")?),
        None => None,
    };
    let mut inference = match &landmarks {
        Some(_) => None,
        None => Some(Inference::new(!args.no_hands_from_pose).context("starting our inference (or pass --landmarks)")?),
    };
    let manifest = mimic_eval::read_manifest(&args.manifest)?;
    let observations = mimic_eval::observe_all(
        &args.manifest,
        &manifest,
        |rec, image| match (&landmarks, inference.as_mut()) {
            (Some(lm), _) => lm.observe_at(rec, image),
            (None, Some(inf)) => inf.observe(image),
            (None, None) => Observation::Miss { reason: "no landmark source".into() },
        },
        !args.quiet,
    );
    let (calibration_by_body, calibration_images) = if args.no_calibration {
        (HashMap::new(), Vec::new())
    } else if let Some(label) = &args.calibrate_pose {
        let c = mimic_eval::ablation::calibrations(&manifest, &observations, label);
        if c.1.is_empty() {
            bail!("--calibrate-pose: no detected record with that pose label");
        }
        c
    } else if let Some(image) = &args.calibrate_image {
        let Some(Observation::Detected { pose, .. }) = observations.get(image) else {
            bail!("--calibrate-image: {image:?} is not a detected record of the manifest");
        };
        let Some(c) = mimic_reconstruct::improved::BodyCalibration::from_t_pose(pose) else {
            bail!(
                "--calibrate-image: {image:?} gives no calibration (its arms' landmarks are incomplete, or its \
                 shoulder offset exceeds {} of the torso)",
                mimic_reconstruct::improved::lift::MAX_SHOULDER_DROP_PER_TORSO
            );
        };
        let bodies = manifest.iter().map(|r| (r.body.clone(), c)).collect();
        (bodies, vec![image.clone()])
    } else {
        mimic_eval::ablation::t_pose_calibrations(&manifest, &observations)
    };
    if method == Method::Improved && !args.no_calibration {
        let bodies: std::collections::BTreeSet<&str> = manifest.iter().map(|r| r.body.as_str()).collect();
        println!(
            "T-pose calibration: {} of {} bodies{}",
            calibration_by_body.len(),
            bodies.len(),
            if calibration_images.is_empty() {
                String::new()
            } else {
                format!(" on {}", calibration_images.join(", "))
            }
        );
    }
    let focal_px = args.focal_px;
    if let Some(f) = focal_px.filter(|f| !(f.is_finite() && *f > 0.0)) {
        bail!("--focal-px must be a positive number of pixels, got {f}");
    }
    let manifest_focal = !args.no_manifest_focal && focal_px.is_none();
    let improved = mimic_eval::ablation::ImprovedVariant {
        opts,
        ingredients: mimic_reconstruct::improved::Ingredients {
            focal_px,
            perspective_all_angles: args.perspective_all_angles,
            calibrated_lengths: args.calibrated_lengths,
            ..Default::default()
        },
        calibration_by_body: calibration_by_body.clone(),
        manifest_focal,
    };
    let paper_like = ReconstructMethod(opts);
    if args.track_signs && method != Method::Improved {
        bail!("--track-signs applies to --method improved");
    }
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!("--fps must be positive");
    }
    let tracked = mimic_eval::filtered::SignTrackedMethod::new(improved.clone(), args.fps);
    let reconstructor: &dyn mimic_eval::Reconstructor = match method {
        Method::Improved if args.track_signs => &tracked,
        Method::Improved => &improved,
        _ => {
            if args.focal_px.is_some() || args.perspective_all_angles || args.calibrated_lengths {
                bail!("--focal-px, --perspective-all-angles and --calibrated-lengths only apply to --method improved");
            }
            &paper_like
        }
    };
    let mut filter_config =
        mimic_reconstruct::ReconstructConfig::load_default().context("config/reconstruct.toml")?.filter;
    filter_config.min_cutoff_hz = args.filter_min_cutoff_hz.unwrap_or(filter_config.min_cutoff_hz);
    filter_config.beta = args.filter_beta.unwrap_or(filter_config.beta);
    {
        use mimic_common::config::Validate;
        filter_config.validate().map_err(|e| anyhow::anyhow!("{}: {}", e.field, e.reason))?;
    }
    let filtered = mimic_eval::filtered::FilteredMethod::new(reconstructor, filter_config, args.fps);
    let reconstructor: &dyn mimic_eval::Reconstructor = if args.filter { &filtered } else { reconstructor };
    let mut method_name = method.name().to_string();
    if args.track_signs {
        method_name.push_str(&format!(" (depth signs tracked over frames at {} fps)", args.fps));
    }
    if args.filter {
        method_name.push_str(&format!(
            " (one-euro filter at {} fps: min cutoff {} Hz, beta {}, d cutoff {} Hz)",
            args.fps, filter_config.min_cutoff_hz, filter_config.beta, filter_config.d_cutoff_hz
        ));
    }
    if landmark_source == LandmarkSource::World {
        method_name.push_str(" (world landmarks)");
    }
    if method == Method::Improved {
        let focal = match (focal_px, manifest_focal && manifest.iter().any(|r| r.focal_px.is_some())) {
            (Some(f), _) => Some(format!("f = {f} px")),
            (None, true) => Some("f from the manifest's camera".to_string()),
            (None, false) => None,
        };
        match (focal, args.perspective_all_angles) {
            (Some(f), true) => method_name.push_str(&format!(" (perspective, every angle, {f})")),
            (Some(f), false) => method_name.push_str(&format!(" (perspective shoulder pitch when calibrated, {f})")),
            (None, _) => {}
        }
    }
    if args.no_hands {
        method_name.push_str(" (no hands)");
    }
    if method == Method::Improved && !calibration_by_body.is_empty() {
        method_name.push_str(&format!(
            " (T-pose calibration{}: {})",
            if args.calibrated_lengths { " with its limb lengths" } else { "" },
            calibration_images.join(", ")
        ));
    }
    let landmarks_label = match &args.landmarks {
        Some(p) => format!("`{}`", p.display()),
        None => format!(
            "our inference (mimic-pose + mimic-hands, static mode, config/pose.toml + config/hands.toml{})",
            if args.no_hands_from_pose { ", no hands from the pose" } else { "" }
        ),
    };
    let job = EvalJob {
        manifest_path: args.manifest.clone(),
        landmarks_label,
        method_name,
        method: reconstructor,
        out_dir: args.out.clone(),
        font: args.font.clone(),
        show_progress: !args.quiet,
    };
    let out = mimic_eval::run(&job, |rec, _| {
        observations.get(&rec.image).cloned().unwrap_or(Observation::Miss { reason: "not observed".into() })
    })
    .context("evaluation")?;
    if let Some(e) = &out.figure_error {
        tracing::warn!("figures not drawn: {e} (install fonts-dejavu-core or pass --font)");
    }
    if args.filter {
        print!("{}", filtered.write_lag_report(&args.out).context("writing filter.json")?);
    }
    let o = &out.summary.overall;
    println!("method {} on {} images", out.summary.method, o.arms / 2);
    println!("{:<18} {:>8} {:>8}", "MAE (deg)", "truth", "table");
    for (k, j) in mimic_eval::metrics::JOINTS.iter().enumerate() {
        let f = |x: Option<f64>| x.map(|v| format!("{v:8.1}")).unwrap_or_else(|| format!("{:>8}", "-"));
        println!("{:<18} {} {}", j.name(), f(o.vs_truth.mae_deg(k)), f(o.vs_table.mae_deg(k)));
    }
    let f = |x: Option<f64>| x.map(|v| format!("{v:8.1}")).unwrap_or_else(|| format!("{:>8}", "-"));
    println!("{:<18} {} {}", "mean", f(o.vs_truth.mean_of_joints_deg()), f(o.vs_table.mean_of_joints_deg()));
    println!(
        "detected {:.0}%, hand landmarks used {:.0}% of detected arms",
        o.detected_share().unwrap_or(0.0) * 100.0,
        o.hand_used_share().unwrap_or(0.0) * 100.0
    );
    println!("wrote {} and {}", out.results_json.display(), out.report_md.display());
    if args.ablation {
        // An explicit focal length is every variant's camera (only calibrated ones use it).
        let variants: Vec<_> = mimic_eval::ablation::variants(focal_px)
            .into_iter()
            .map(|(n, i)| (n, mimic_reconstruct::improved::Ingredients { focal_px: i.focal_px.or(focal_px), ..i }))
            .collect();
        let rows = mimic_eval::ablation::run(
            &manifest,
            |rec| observations.get(&rec.image).cloned().unwrap_or(Observation::Miss { reason: "not observed".into() }),
            &opts,
            &variants,
            &calibration_by_body,
            manifest_focal,
        );
        let table = mimic_eval::ablation::markdown(&rows);
        let path = args.out.join("ablation.md");
        std::fs::write(&path, format!("# Ablation (MAE vs truth, degrees)\n\n{table}"))
            .with_context(|| format!("writing {}", path.display()))?;
        let path = args.out.join("ablation.json");
        std::fs::write(&path, mimic_eval::ablation::json(&rows))
            .with_context(|| format!("writing {}", path.display()))?;
        println!("{table}");
    }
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

    /// An image that cannot be read or processed is a miss with its reason (never dropped).
    fn observe(&mut self, image: &Path) -> Observation {
        self.timestamp_ns += 33_333_000;
        let img = match mimic_vision::image_ops::decode_image_file(image) {
            Ok(img) => img,
            Err(e) => return Observation::Miss { reason: format!("cannot read image: {e}") },
        };
        let pose = match self.pose.process(img.view(), self.timestamp_ns) {
            Ok(p) => p,
            Err(e) => return Observation::Miss { reason: format!("pose inference failed: {e}") },
        };
        // The palm path, then hands from the pose for arms it missed (when enabled).
        let hands = match self.hands.process_with_pose(img.view(), &pose) {
            Ok(h) => h,
            Err(e) => return Observation::Miss { reason: format!("hand inference failed: {e}") },
        };
        Observation::from_samples(pose, hands)
    }
}
