//! `mimic eval` as a library: read the manifests and their landmarks (or our inference, from the
//! caller), calibrate each body on its T-poses, evaluate the chosen method, and optionally the
//! ingredient ablation or the leave-one-body-out cross-validation. The command line only parses
//! its arguments into an [`EvalCommand`] and supplies our perception.

use mimic_common::config::Validate;
use mimic_reconstruct::{improved::Ingredients, LandmarkSource, Method, ReconstructOptions};
use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::ablation::{self, AblationSetup};
use crate::cross_validate::{self, CrossValidateBy};
use crate::filtered::{FilteredMethod, SignTrackedMethod};
use crate::manifest::ManifestRecord;
use crate::metrics::JOINTS;
use crate::variant::{self, Calibrations, ImprovedVariant};
use crate::{EvalError, EvalJob, LandmarkFile, Observation, ReconstructMethod, Reconstructor};

/// Where each body's T-pose calibration comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CalibrationSource {
    /// Each body's records that look like a frontal T-pose ([`variant::t_pose_calibrations`]).
    TPoses,
    /// Every body on this one record (its `image`), e.g. a sequence's first frame.
    Image(String),
    /// None: every body an uncalibrated stranger.
    Off,
}

/// One `mimic eval` run.
#[derive(Debug, Clone)]
pub struct EvalCommand {
    /// Dataset manifests, evaluated together (their bodies pooled).
    pub manifests: Vec<PathBuf>,
    /// One landmark file per manifest (joined by `source` = the manifest's `image`); empty: the
    /// caller's observer (our inference) sees every image.
    pub landmarks: Vec<PathBuf>,
    /// What the report calls the observer's landmarks when `landmarks` is empty.
    pub observer_label: String,
    pub method: Method,
    pub landmark_source: LandmarkSource,
    /// Substitute hand landmarks (the paper's set-up); off: pose only for every arm.
    pub use_hands: bool,
    /// Output folder (results.json, report.md, PNG figures, and the optional tables).
    pub out_dir: PathBuf,
    /// TrueType font for the figures' text.
    pub font: PathBuf,
    /// The camera's focal length for every record (pixels); `None`: each record's own with
    /// `manifest_focal`, else unknown.
    pub focal_px: Option<f64>,
    /// Each record's `camera.K[0][0]` where `focal_px` is `None`.
    pub manifest_focal: bool,
    pub calibration: CalibrationSource,
    /// The one-euro filter over the records as consecutive frames (`[filter]` of
    /// config/reconstruct.toml, enabled, these overrides applied); `None`: unfiltered.
    pub filter: Option<FilterOverrides>,
    /// Frame rate of a sequence (`filter`, `track_signs`).
    pub fps: f64,
    /// The records of one manifest are consecutive video frames: the improved method's temporal
    /// depth-sign consistency ([`SignTrackedMethod`]).
    pub track_signs: bool,
    /// Hands measured on every n-th frame of the sequence only, carried between, as the live
    /// hands stage does when the CPU is short ([`crate::strided::StridedHandsMethod`]).
    pub hands_every: Option<u32>,
    /// Also the ingredient ablation (ablation.md, ablation.json).
    pub ablation: bool,
    /// Leave-one-out cross-validation of the improved method's data-chosen settings instead of
    /// one evaluation ([`cross_validate`]).
    pub cross_validate: Option<CrossValidateBy>,
    pub show_progress: bool,
}

/// Overrides of the filter's config for sweeps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FilterOverrides {
    pub min_cutoff_hz: Option<f64>,
    pub beta: Option<f64>,
}

fn usage(message: impl Into<String>) -> EvalError {
    EvalError::Usage(message.into())
}

impl EvalCommand {
    fn check(&self) -> Result<(), EvalError> {
        if self.manifests.is_empty() {
            return Err(usage("no manifest"));
        }
        if !self.landmarks.is_empty() && self.landmarks.len() != self.manifests.len() {
            return Err(usage(format!(
                "{} landmark files for {} manifests: give one per manifest, in the same order",
                self.landmarks.len(),
                self.manifests.len()
            )));
        }
        if let Some(f) = self.focal_px.filter(|f| !(f.is_finite() && *f > 0.0)) {
            return Err(usage(format!("--focal-px must be a positive number of pixels, got {f}")));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(usage("--fps must be positive"));
        }
        let improved = self.method == Method::Improved;
        if (self.track_signs || self.focal_px.is_some() || self.ablation || self.cross_validate.is_some()) && !improved
        {
            return Err(usage("--track-signs, --focal-px, --ablation and --cross-validate apply to --method improved"));
        }
        if (self.track_signs || self.filter.is_some()) && self.manifests.len() > 1 {
            return Err(usage("--track-signs and --filter take the records of one manifest as a sequence"));
        }
        if self.hands_every.is_some_and(|n| !(1..=8).contains(&n)) {
            return Err(usage("--hands-every takes 1 to 8 (the hands stage's max_frame_stride range)"));
        }
        if self.hands_every.is_some() && self.manifests.len() > 1 {
            return Err(usage("--hands-every takes the records of one manifest as a sequence"));
        }
        if self.cross_validate.is_some() && (self.filter.is_some() || self.track_signs) {
            return Err(usage("--cross-validate evaluates single images (no --filter, --track-signs)"));
        }
        Ok(())
    }

    fn manifest_label(&self) -> String {
        self.manifests.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    }

    fn landmarks_label(&self) -> String {
        if self.landmarks.is_empty() {
            self.observer_label.clone()
        } else {
            self.landmarks.iter().map(|p| format!("`{}`", p.display())).collect::<Vec<_>>().join(", ")
        }
    }
}

/// The manifests' records in order and each one's observation.
pub fn load(
    cmd: &EvalCommand,
    mut observe: impl FnMut(&ManifestRecord, &Path) -> Observation,
) -> Result<(Vec<ManifestRecord>, Vec<Observation>), EvalError> {
    let (mut records, mut observations) = (Vec::new(), Vec::new());
    for (k, path) in cmd.manifests.iter().enumerate() {
        let manifest = crate::read_manifest(path)?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let obs = match cmd.landmarks.get(k) {
            Some(lm) => {
                let lm = LandmarkFile::read(lm)?;
                crate::observe_all(&dir, &manifest, |rec, image| lm.observe_at(rec, image), false)
            }
            None => crate::observe_all(&dir, &manifest, &mut observe, cmd.show_progress),
        };
        records.extend(manifest);
        observations.extend(obs);
    }
    Ok((records, observations))
}

/// An evaluation needs at least one observed person: otherwise it did none of its work, and the
/// error says why the records were missed (the reasons, most common first, with a record each)
/// instead of a table of dashes.
fn check_observed(
    cmd: &EvalCommand,
    manifest: &[ManifestRecord],
    observations: &[Observation],
) -> Result<(), EvalError> {
    let manifests = cmd.manifests.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    if manifest.is_empty() {
        return Err(EvalError::NothingObserved(format!("{manifests}: no record to evaluate")));
    }
    if observations.iter().any(|o| matches!(o, Observation::Detected { .. })) {
        return Ok(());
    }
    // Grouped by the reason's kind (the text before a file-specific detail).
    let mut reasons: Vec<(String, usize, String)> = Vec::new();
    for (rec, obs) in manifest.iter().zip(observations) {
        let reason = match obs {
            Observation::Miss { reason } => reason.clone(),
            _ => "not observed".to_string(),
        };
        let kind = reason.split(": ").next().unwrap_or(&reason).to_string();
        match reasons.iter_mut().find(|(k, _, _)| *k == kind) {
            Some((_, n, _)) => *n += 1,
            None => reasons.push((kind, 1, format!("{}: {reason}", rec.image))),
        }
    }
    reasons.sort_by_key(|r| std::cmp::Reverse(r.1));
    let listed: Vec<String> =
        reasons.iter().map(|(kind, n, example)| format!("{n} x {kind} (e.g. {example})")).collect();
    let fix = if cmd.landmarks.is_empty() {
        let dirs: Vec<String> = cmd
            .manifests
            .iter()
            .map(|p| p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new(".")).display().to_string())
            .collect();
        format!(
            "the manifest's `image` paths are read relative to its folder, {}; check that they exist there",
            dirs.join(", ")
        )
    } else {
        let files = cmd.landmarks.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
        format!("each record's `image` must match a `source` of {files} (or name the same file)")
    };
    Err(EvalError::NothingObserved(format!(
        "no person was observed in any of the {} records of {manifests}, so there is nothing to evaluate: {}; {fix}",
        manifest.len(),
        listed.join("; ")
    )))
}

/// Runs the command; returns what it has to say (the table, what it wrote).
pub fn run(cmd: &EvalCommand, observe: impl FnMut(&ManifestRecord, &Path) -> Observation) -> Result<String, EvalError> {
    cmd.check()?;
    let (manifest, observations) = load(cmd, observe)?;
    check_observed(cmd, &manifest, &observations)?;
    let mut text = String::new();
    let improved = cmd.method == Method::Improved;
    let calibrations = match &cmd.calibration {
        CalibrationSource::Off => Calibrations::default(),
        CalibrationSource::TPoses => variant::t_pose_calibrations(&manifest, &observations),
        CalibrationSource::Image(image) => variant::calibration_from_image(&manifest, &observations, image)
            .map_err(|e| usage(format!("--calibrate-image: {e}")))?,
    };
    if improved && cmd.calibration != CalibrationSource::Off {
        let bodies: std::collections::BTreeSet<&str> = manifest.iter().map(|r| r.body.as_str()).collect();
        let _ = writeln!(
            text,
            "T-pose calibration: {} of {} bodies{}",
            calibrations.by_body.len(),
            bodies.len(),
            if calibrations.images.is_empty() {
                String::new()
            } else {
                format!(" on {}", calibrations.images.join(", "))
            }
        );
    }
    let opts = ReconstructOptions {
        method: cmd.method,
        landmark_source: cmd.landmark_source,
        use_hands: cmd.use_hands,
        ..ReconstructOptions::default()
    };
    let manifest_focal = cmd.manifest_focal && cmd.focal_px.is_none();
    let setup = AblationSetup {
        opts,
        calibration_by_body: calibrations.by_body.clone(),
        manifest_focal,
        focal_px: cmd.focal_px,
        track_signs_fps: cmd.track_signs.then_some(cmd.fps),
    };
    if let Some(by) = cmd.cross_validate {
        let cv = cross_validate::run(&manifest, &observations, &cross_validate::candidates(), &setup, by);
        let job = EvalJob {
            manifest_label: cmd.manifest_label(),
            landmarks_label: cmd.landmarks_label(),
            method_name: cv.method_name(),
            method: &ReconstructMethod(opts),
            out_dir: cmd.out_dir.clone(),
            font: cmd.font.clone(),
        };
        let out = crate::write_outcomes(&job, cv.held_out_outcomes())?;
        warn_figures(&out);
        let table = cv.markdown();
        let md = cmd.out_dir.join("cross_validation.md");
        crate::write_file(&md, &format!("# Leave-one-{by}-out cross-validation (MAE vs truth, degrees)\n\n{table}"))?;
        let json = cmd.out_dir.join("cross_validation.json");
        crate::write_file(&json, &cv.json())?;
        let _ = write!(text, "{table}");
        let _ = writeln!(text, "wrote {}, {} and {}", md.display(), json.display(), out.results_json.display());
        return Ok(text);
    }

    let improved_variant = ImprovedVariant {
        opts,
        ingredients: Ingredients { focal_px: cmd.focal_px, ..Default::default() },
        calibration_by_body: calibrations.by_body.clone(),
        manifest_focal,
    };
    let paper_like = ReconstructMethod(opts);
    let tracked = SignTrackedMethod::new(improved_variant.clone(), cmd.fps);
    let reconstructor: &dyn Reconstructor = match cmd.method {
        Method::Improved if cmd.track_signs => &tracked,
        Method::Improved => &improved_variant,
        Method::Paper => &paper_like,
    };
    let mut filter_config = mimic_reconstruct::ReconstructConfig::load_default()?.filter;
    if let Some(o) = cmd.filter {
        filter_config.min_cutoff_hz = o.min_cutoff_hz.unwrap_or(filter_config.min_cutoff_hz);
        filter_config.beta = o.beta.unwrap_or(filter_config.beta);
        filter_config.validate().map_err(|e| usage(format!("filter: {}: {}", e.field, e.reason)))?;
    }
    let join = mimic_reconstruct::ReconstructConfig::load_default()?.join;
    let strided = cmd
        .hands_every
        .map(|n| crate::strided::StridedHandsMethod::new(reconstructor, n, cmd.fps, join.max_carried_hands_age_ms));
    let reconstructor: &dyn Reconstructor = match &strided {
        Some(s) => s,
        None => reconstructor,
    };
    let filtered = FilteredMethod::new(reconstructor, filter_config, cmd.fps);
    let reconstructor: &dyn Reconstructor = if cmd.filter.is_some() { &filtered } else { reconstructor };

    let mut method_name = cmd.method.name().to_string();
    if cmd.track_signs {
        let _ = write!(method_name, " (depth signs tracked over frames at {} fps)", cmd.fps);
    }
    if let Some(n) = cmd.hands_every {
        let _ = write!(method_name, " (hands measured on one frame in {n}, carried with the pose between)");
    }
    if cmd.filter.is_some() {
        let _ = write!(
            method_name,
            " (one-euro filter at {} fps: min cutoff {} Hz, beta {}, d cutoff {} Hz)",
            cmd.fps, filter_config.min_cutoff_hz, filter_config.beta, filter_config.d_cutoff_hz
        );
    }
    if cmd.landmark_source == LandmarkSource::World {
        method_name.push_str(" (world landmarks)");
    }
    if improved {
        match (cmd.focal_px, manifest_focal && manifest.iter().any(|r| r.focal_px.is_some())) {
            (Some(f), _) => {
                let _ = write!(method_name, " (perspective shoulder pitch when calibrated, f = {f} px)");
            }
            (None, true) => {
                method_name.push_str(" (perspective shoulder pitch when calibrated, f from the manifest's camera)")
            }
            (None, false) => {}
        }
    }
    if !cmd.use_hands {
        method_name.push_str(" (no hands)");
    }
    if improved && !calibrations.by_body.is_empty() {
        let _ = write!(method_name, " (T-pose calibration: {})", calibrations.images.join(", "));
    }
    let job = EvalJob {
        manifest_label: cmd.manifest_label(),
        landmarks_label: cmd.landmarks_label(),
        method_name,
        method: reconstructor,
        out_dir: cmd.out_dir.clone(),
        font: cmd.font.clone(),
    };
    let out = crate::run(&job, &manifest, &observations)?;
    warn_figures(&out);
    if cmd.filter.is_some() {
        text.push_str(&filtered.write_lag_report(&cmd.out_dir)?);
    }
    let o = &out.summary.overall;
    let _ = writeln!(text, "method {} on {} images", out.summary.method, o.arms / 2);
    let _ = writeln!(text, "{:<18} {:>8} {:>8}", "MAE (deg)", "truth", "table");
    let f = |x: Option<f64>| x.map(|v| format!("{v:8.1}")).unwrap_or_else(|| format!("{:>8}", "-"));
    for (k, j) in JOINTS.iter().enumerate() {
        let _ = writeln!(text, "{:<18} {} {}", j.name(), f(o.vs_truth.mae_deg(k)), f(o.vs_table.mae_deg(k)));
    }
    let _ =
        writeln!(text, "{:<18} {} {}", "mean", f(o.vs_truth.mean_of_joints_deg()), f(o.vs_table.mean_of_joints_deg()));
    let _ = writeln!(
        text,
        "detected {:.0}%, hand landmarks used {:.0}% of detected arms",
        o.detected_share().unwrap_or(0.0) * 100.0,
        o.hand_used_share().unwrap_or(0.0) * 100.0
    );
    let _ = writeln!(text, "wrote {} and {}", out.results_json.display(), out.report_md.display());
    if cmd.ablation {
        let rows = ablation::run(&manifest, &observations, &ablation::variants(cmd.track_signs), &setup);
        let table = ablation::markdown(&rows);
        crate::write_file(&cmd.out_dir.join("ablation.md"), &format!("# Ablation (MAE vs truth, degrees)\n\n{table}"))?;
        crate::write_file(&cmd.out_dir.join("ablation.json"), &ablation::json(&rows))?;
        text.push_str(&table);
    }
    Ok(text)
}

fn warn_figures(out: &crate::EvalOutput) {
    if let Some(e) = &out.figure_error {
        tracing::warn!("figures not drawn: {e} (install fonts-dejavu-core or pass --font)");
    }
}
