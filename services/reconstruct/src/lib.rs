//! The reconstruct stage of NICO Mimic as a pure library: MediaPipe pose (+ hand) landmarks ->
//! the paper's six angles per arm ([`reconstruct`]) -> NICO motor goals ([`mapping::GoalMapper`]).
//!
//! Layout, so that other methods can reuse the parts:
//! - [`prepare`]: landmark source selection, mirrored views, hand matching and substitution,
//!   torso-yaw compensation, the per-arm points ([`prepare::ArmPoints`]) in the left-arm frame;
//! - [`paper`]: the paper's formulas, one public function per angle;
//! - [`forward`]: the forward model (target angles -> synthetic landmarks) used by the tests;
//! - [`mapping`]: angle -> NICO degrees -> servo ticks;
//! - [`config`]: `config/reconstruct.toml`; [`cli`]: `mimic angles`;
//! - [`join`], [`stage`]: the reconstruct service's loop behind a port (poses and hands in, angles
//!   and goals out), which the `mimic-reconstruct` binary wires to the transport.
//!
//! A new method adds a [`Method`] variant and one arm in the `match` of [`reconstruct`].

pub mod cli;
pub mod config;
pub mod filter;
pub mod forward;
pub mod geom;
pub mod hand_carry;
pub mod improved;
pub mod join;
pub mod mapping;
pub mod paper;
pub mod prepare;
pub mod stage;

use mimic_common::samples::{ArmAngles, HandLandmarks, PoseLandmarks, SampleMeta};
use mimic_common::Arm;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

pub use config::ReconstructConfig;
pub use mapping::GoalMapper;
pub use prepare::{ArmPoints, PreparedBody};

/// Which reconstruction turns landmarks into angles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's formulas, exactly ([`paper`]).
    Paper,
    /// Depth lifted from the 2D landmarks and limb lengths, the hand model's 3D for the palm, and
    /// the paper's branch switches widened where the evidence cannot decide them ([`improved`]).
    /// The default: about a third lower error than the paper's on the development set.
    #[default]
    Improved,
}

impl Method {
    pub const ALL: [Method; 2] = [Method::Paper, Method::Improved];

    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Improved => "improved",
        }
    }
}

/// Which MediaPipe landmarks feed the geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkSource {
    /// Image landmarks as (x W, y H, z W): the paper's input.
    #[default]
    Image,
    /// World landmarks (metres, origin between the hips); hands use their world landmarks.
    World,
}

/// How hands are assigned to arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandMatching {
    /// Nearest wrist in image pixels, each hand at most once, within the match radius.
    #[default]
    NearestWrist,
    /// The same, and the handedness label must name the arm (legacy MediaPipe labels, read
    /// through [`ReconstructOptions::image_mirrored`]).
    NearestWristSameLabel,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} {value:?} (expected one of {expected})")]
pub struct ParseNameError {
    pub what: &'static str,
    pub value: String,
    pub expected: &'static str,
}

impl FromStr for Method {
    type Err = ParseNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| ParseNameError {
            what: "method",
            value: s.to_string(),
            expected: "paper, improved",
        })
    }
}

impl FromStr for LandmarkSource {
    type Err = ParseNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "image" => Ok(Self::Image),
            "world" => Ok(Self::World),
            _ => Err(ParseNameError { what: "landmark source", value: s.to_string(), expected: "image, world" }),
        }
    }
}

/// Options of [`reconstruct`]. `Default` is the paper's set-up with the default method
/// ([`Method::Improved`]); [`ReconstructOptions::paper`] is the paper's set-up exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconstructOptions {
    pub method: Method,
    pub landmark_source: LandmarkSource,
    /// The image is a mirrored (selfie) view.
    pub image_mirrored: bool,
    /// Substitute matched hands' wrist and knuckles (the paper does whenever a hand is found).
    pub use_hands: bool,
    pub hand_matching: HandMatching,
    /// Largest wrist distance for a hand match, as a fraction of the larger image side.
    pub hand_match_radius: f64,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        Self {
            method: Method::default(),
            landmark_source: LandmarkSource::Image,
            image_mirrored: false,
            use_hands: true,
            hand_matching: HandMatching::NearestWrist,
            hand_match_radius: 0.15,
        }
    }
}

impl ReconstructOptions {
    /// The paper's method and set-up, exactly.
    pub fn paper() -> Self {
        Self { method: Method::Paper, ..Self::default() }
    }
}

/// Both arms' angles for one frame. Invalid angles (missing person, NaN, degenerate geometry)
/// carry the invalid flag; the sample's meta keeps the pose's frame id and capture stamp (the
/// service fills in its own received/published stamps).
pub fn reconstruct(pose: &PoseLandmarks, hands: Option<&HandLandmarks>, opts: &ReconstructOptions) -> ArmAngles {
    let meta = SampleMeta { received_ns: 0, published_ns: 0, ..pose.meta };
    let mut out = ArmAngles { meta, ..Default::default() };
    match opts.method {
        Method::Paper => {
            if let Ok(body) = prepare::prepare(pose, hands, opts) {
                for arm in Arm::BOTH {
                    let points = body.arm(arm);
                    *out.arm_mut(arm) = paper::arm_angles(points).to_sample(points.source);
                }
            }
        }
        Method::Improved => return improved::reconstruct(pose, hands, opts),
    }
    out
}

/// [`reconstruct`] over a video stream, frame after frame: the improved method's depth-sign
/// choice also weighs the previous frame's limb directions (temporal depth-sign consistency,
/// [`improved::anatomy::SignTracker`], timed by each pose's `meta.media_ns`; a gap over
/// [`improved::anatomy::TEMPORAL_PRIOR_MAX_GAP_S`] starts afresh), and the person's T-pose
/// calibration is taken from the stream ([`improved::TPoseCalibrator`]) and applied from then on,
/// with the camera's focal length when known ([`improved::Ingredients::focal_px`]). The paper's
/// method is stateless. For consecutive frames of one camera only.
#[derive(Debug, Clone)]
pub struct StreamReconstructor {
    tracker: improved::anatomy::SignTracker,
    calibrator: improved::TPoseCalibrator,
    focal_px: Option<f64>,
}

impl Default for StreamReconstructor {
    fn default() -> Self {
        Self::with_calibration(&config::CalibrationConfig::default(), None)
    }
}

impl StreamReconstructor {
    /// The default calibration settings, focal length unknown.
    pub fn new() -> Self {
        Self::default()
    }

    /// As `config/reconstruct.toml` says ([`config::ReconstructConfig::focal_px`], `[calibration]`).
    pub fn from_config(cfg: &config::ReconstructConfig) -> Self {
        Self::with_calibration(&cfg.calibration, (cfg.focal_px > 0.0).then_some(cfg.focal_px))
    }

    pub fn with_calibration(cal: &config::CalibrationConfig, focal_px: Option<f64>) -> Self {
        Self {
            tracker: improved::anatomy::SignTracker::new(),
            calibrator: improved::TPoseCalibrator::new(
                cal.t_pose_frames as usize,
                (cal.forget_after_s * 1e9).round() as u64,
            ),
            focal_px,
        }
    }

    /// The person's calibration, once the stream has shown their T-pose.
    pub fn calibration(&self) -> Option<improved::BodyCalibration> {
        self.calibrator.calibration()
    }

    /// The frame's angles, and what the frame did to the calibration (improved method only).
    pub fn reconstruct_with_events(
        &mut self,
        pose: &PoseLandmarks,
        hands: Option<&HandLandmarks>,
        opts: &ReconstructOptions,
    ) -> (ArmAngles, Option<improved::CalibrationEvent>) {
        match opts.method {
            Method::Improved => {
                let event = self.calibrator.observe(pose, pose.meta.media_ns);
                let ing = improved::Ingredients {
                    calibration: self.calibrator.calibration(),
                    focal_px: self.focal_px,
                    ..improved::Ingredients::default()
                };
                (self.tracker.reconstruct(pose, hands, opts, &ing, pose.meta.media_ns), event)
            }
            Method::Paper => (reconstruct(pose, hands, opts), None),
        }
    }

    pub fn reconstruct(
        &mut self,
        pose: &PoseLandmarks,
        hands: Option<&HandLandmarks>,
        opts: &ReconstructOptions,
    ) -> ArmAngles {
        self.reconstruct_with_events(pose, hands, opts).0
    }
}
