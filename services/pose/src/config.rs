//! `config/pose.toml`.

use mimic_common::config::{load_toml, ConfigError, FieldError, Validate};
use mimic_vision::image_ops::FlipAverage;
use mimic_vision::LandmarkPrecision;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use mimic_vision::stage::RunMode;

/// Which models run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseModelChoice {
    /// `pose_detection` + `pose_landmark_full` of config/models.toml (MediaPipe's legacy
    /// `model_complexity=1`, what the paper ran).
    Full,
    /// A user's `pose_landmarker_{lite,full,heavy}.task` (`task_file`): its
    /// `pose_detector.tflite` and `pose_landmarks_detector.tflite`, with the legacy pipeline.
    Task,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseConfig {
    pub mode: RunMode,
    pub model: PoseModelChoice,
    /// The `.task` file when `model = "task"` (relative paths: to the repository root).
    pub task_file: Option<PathBuf>,
    /// Person detector score threshold (`min_detection_confidence`).
    pub min_detection_confidence: f32,
    /// Pose presence threshold, in both modes (`min_tracking_confidence`).
    pub min_tracking_confidence: f32,
    /// Video mode: MediaPipe's one-euro/low-pass landmark smoothing (`smooth_landmarks`).
    pub smooth_landmarks: bool,
    /// Heatmap refinement window (9 = what the legacy 0.10.14 solution runs; 0 = off).
    pub heatmap_kernel: usize,
    /// Inference threads (1 = one core).
    pub intra_threads: usize,
    /// The landmark model also on the mirror image of its crop, the two averaged
    /// ([`FlipAverage`]); `off` (the default here) is MediaPipe's graph.
    pub flip_average: FlipAverage,
    /// The landmark model's arithmetic by mode: float32 (MediaPipe's, the default), int8 from
    /// calibrated ranges (`mimic models calibrate`), or `auto` (chosen from the CPU, see
    /// [`LandmarkPrecision::Auto`]). The person detector stays float32.
    pub landmark_precision: LandmarkPrecision,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            mode: RunMode::Video,
            model: PoseModelChoice::Full,
            task_file: None,
            min_detection_confidence: 0.5,
            min_tracking_confidence: 0.5,
            smooth_landmarks: true,
            heatmap_kernel: crate::pipeline::HEATMAP_KERNEL,
            intra_threads: 1,
            flip_average: FlipAverage::Off,
            landmark_precision: LandmarkPrecision::Float32,
        }
    }
}

fn unit_interval(field: &str, v: f32) -> Result<(), FieldError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("must be within [0, 1], got {v}")))
    }
}

impl Validate for PoseConfig {
    fn validate(&self) -> Result<(), FieldError> {
        unit_interval("min_detection_confidence", self.min_detection_confidence)?;
        unit_interval("min_tracking_confidence", self.min_tracking_confidence)?;
        if self.model == PoseModelChoice::Task && self.task_file.is_none() {
            return Err(FieldError::new("task_file", "required when model = \"task\""));
        }
        if self.heatmap_kernel != 0 && self.heatmap_kernel & 1 == 0 {
            return Err(FieldError::new(
                "heatmap_kernel",
                format!("must be odd (or 0 = off), got {}", self.heatmap_kernel),
            ));
        }
        if self.intra_threads == 0 {
            return Err(FieldError::new("intra_threads", "must be at least 1"));
        }
        Ok(())
    }
}

impl PoseConfig {
    /// Reads `path` (e.g. `config/pose.toml`).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }
    /// `config/pose.toml` of this checkout.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&mimic_common::config::config_dir().join("pose.toml"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    #[test]
    fn repository_config_parses_and_validates() {
        let path = mimic_common::config::config_dir().join("pose.toml");
        let cfg = PoseConfig::load(&path).expect("config/pose.toml is valid");
        assert!(cfg.min_detection_confidence > 0.0);
    }

    #[test]
    fn errors_name_the_field() {
        let e =
            parse_toml::<PoseConfig>("min_tracking_confidence = 1.5", Path::new("pose.toml")).unwrap_err().to_string();
        assert!(e.contains("min_tracking_confidence"), "{e}");
        let e = parse_toml::<PoseConfig>("model = \"task\"", Path::new("pose.toml")).unwrap_err().to_string();
        assert!(e.contains("task_file"), "{e}");
        let e = parse_toml::<PoseConfig>("smoothing = true", Path::new("pose.toml")).unwrap_err().to_string();
        assert!(e.contains("smoothing"), "{e}");
        let e =
            parse_toml::<PoseConfig>("landmark_precision = \"fp16\"", Path::new("pose.toml")).unwrap_err().to_string();
        assert!(e.contains("landmark_precision") && e.contains("float32"), "{e}");
        let cfg = parse_toml::<PoseConfig>("landmark_precision = \"int8_in_video\"", Path::new("pose.toml")).unwrap();
        assert_eq!(cfg.landmark_precision, LandmarkPrecision::Int8InVideo);
    }
}
