//! `config/reconstruct.toml`: which method and landmarks the reconstruction uses and how hands are
//! matched to arms.

use mimic_common::config::{config_dir, load_toml, ConfigError, FieldError, Validate};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::{HandMatching, LandmarkSource, Method, ReconstructOptions};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReconstructConfig {
    pub method: Method,
    pub landmark_source: LandmarkSource,
    pub image_mirrored: bool,
    pub use_hands: bool,
    #[serde(default)]
    pub hand_matching: HandMatching,
    /// Fraction of the larger image side.
    pub hand_match_radius: f64,
    /// The camera's focal length in pixels; 0 (or absent) = unknown (scaled orthographic).
    #[serde(default)]
    pub focal_px: f64,
    /// Temporal filtering of the angles (video); off when absent.
    #[serde(default)]
    pub filter: crate::filter::FilterConfig,
    /// The per-person T-pose calibration of a stream; the defaults when absent.
    #[serde(default)]
    pub calibration: CalibrationConfig,
    /// How the service joins a frame's pose with its hands; the defaults when absent.
    #[serde(default)]
    pub join: JoinConfig,
}

/// `[join]`: how the reconstruct service joins each frame's pose with its hands
/// ([`crate::join::Joiner`]); the library's reconstruction does not use it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JoinConfig {
    /// How long a pose waits for the hand sample of its frame before angles are computed from
    /// the pose alone (hands may be missing or late; never wait forever).
    pub hands_wait_ms: u64,
    /// Poses waiting for hands at most; beyond it the oldest is computed at once.
    pub max_pending_frames: usize,
    /// A frame without hands of its own (the hands stage shed it, or they came too late) takes
    /// the last measured hands moved with the pose's wrists ([`crate::hand_carry`]) if they are
    /// at most this old in media time; 0 = never carry.
    #[serde(default = "default_max_carried_hands_age_ms")]
    pub max_carried_hands_age_ms: u64,
}

fn default_max_carried_hands_age_ms() -> u64 {
    JoinConfig::default().max_carried_hands_age_ms
}

impl Default for JoinConfig {
    fn default() -> Self {
        Self { hands_wait_ms: 40, max_pending_frames: 8, max_carried_hands_age_ms: 150 }
    }
}

/// `[calibration]`: how a stream calibrates on the person's T-pose ([`crate::StreamReconstructor`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    /// T-pose frames averaged into the calibration; 0 = never calibrate.
    pub t_pose_frames: u32,
    /// A person absent this long is forgotten (calibration starts again).
    pub forget_after_s: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self { t_pose_frames: 10, forget_after_s: 3.0 }
    }
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        let o = ReconstructOptions::default();
        Self {
            method: o.method,
            landmark_source: o.landmark_source,
            image_mirrored: o.image_mirrored,
            use_hands: o.use_hands,
            hand_matching: o.hand_matching,
            hand_match_radius: o.hand_match_radius,
            focal_px: 0.0,
            filter: crate::filter::FilterConfig::default(),
            calibration: CalibrationConfig::default(),
            join: JoinConfig::default(),
        }
    }
}

impl Validate for ReconstructConfig {
    fn validate(&self) -> Result<(), FieldError> {
        if !(self.hand_match_radius.is_finite() && self.hand_match_radius > 0.0 && self.hand_match_radius <= 1.0) {
            return Err(FieldError::new(
                "hand_match_radius",
                format!("must be a fraction of the larger image side in (0, 1], got {}", self.hand_match_radius),
            ));
        }
        if !(self.focal_px.is_finite() && self.focal_px >= 0.0) {
            return Err(FieldError::new(
                "focal_px",
                format!("must be the focal length in pixels, or 0 when unknown, got {}", self.focal_px),
            ));
        }
        if !(self.calibration.forget_after_s.is_finite() && self.calibration.forget_after_s > 0.0) {
            return Err(FieldError::new(
                "calibration.forget_after_s",
                format!("must be a positive number of seconds, got {}", self.calibration.forget_after_s),
            ));
        }
        if self.join.hands_wait_ms > 10_000 {
            return Err(FieldError::new("join.hands_wait_ms", "at most 10000 ms"));
        }
        // Beyond a third of a second the arm has moved on from the carried hand's orientation.
        if self.join.max_carried_hands_age_ms > 333 {
            return Err(FieldError::new(
                "join.max_carried_hands_age_ms",
                format!("at most 333 ms (0: never carry), got {}", self.join.max_carried_hands_age_ms),
            ));
        }
        if self.join.max_pending_frames == 0 {
            return Err(FieldError::new("join.max_pending_frames", "must be at least 1"));
        }
        self.filter.validate()
    }
}

impl ReconstructConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// `config/reconstruct.toml` of this repository.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&config_dir().join("reconstruct.toml"))
    }

    pub fn options(&self) -> ReconstructOptions {
        ReconstructOptions {
            method: self.method,
            landmark_source: self.landmark_source,
            image_mirrored: self.image_mirrored,
            use_hands: self.use_hands,
            hand_matching: self.hand_matching,
            hand_match_radius: self.hand_match_radius,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    fn repo_text() -> String {
        std::fs::read_to_string(config_dir().join("reconstruct.toml")).unwrap()
    }

    #[test]
    fn repository_file_is_the_paper_set_up() {
        let cfg = ReconstructConfig::load_default().unwrap();
        assert_eq!(cfg, ReconstructConfig::default());
        assert_eq!(cfg.options(), ReconstructOptions::default());
    }

    #[test]
    fn errors_name_the_field() {
        let p = Path::new("reconstruct.toml");
        let bad = repo_text().replace("hand_match_radius = 0.15", "hand_match_radius = 1.5");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("hand_match_radius"), "{err}");
        let bad = repo_text().replace("method = \"improved\"", "method = \"magic\"");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("method") || err.contains("magic"), "{err}");
        let bad = repo_text().replace("landmark_source = \"image\"", "landmark_source = \"depth\"");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("landmark_source") || err.contains("depth"), "{err}");
        let bad = format!("{}\nbogus_field = 1\n", repo_text());
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("bogus_field"), "{err}");
        let bad = repo_text().replace("focal_px = 0.0", "focal_px = -700.0");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("focal_px"), "{err}");
        let bad = repo_text().replace("forget_after_s = 3.0", "forget_after_s = 0.0");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("calibration.forget_after_s"), "{err}");
        let bad = repo_text().replace("use_hands = true", "");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("use_hands"), "{err}");
        let bad = repo_text().replace("hands_wait_ms = 40", "hands_wait_ms = 20000");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("join.hands_wait_ms"), "{err}");
        let bad = repo_text().replace("max_pending_frames = 8", "max_pending_frames = 0");
        let err = parse_toml::<ReconstructConfig>(&bad, p).unwrap_err().to_string();
        assert!(err.contains("join.max_pending_frames"), "{err}");
    }
}
