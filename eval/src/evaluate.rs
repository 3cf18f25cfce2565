//! Runs a reconstruction over a dataset and compares every arm with its reference angles.

use mimic_common::{AngleSource, Arm, ArmAngles, HandLandmarks, PoseLandmarks};

use crate::manifest::{ArmReference, ManifestRecord};
use crate::metrics::{angle_error_deg, JOINTS};

/// What perception gave for one image.
#[derive(Debug, Clone)]
// Detections are the common case and are moved a few times per image: not worth boxing.
#[allow(clippy::large_enum_variant)]
pub enum Observation {
    Detected {
        pose: PoseLandmarks,
        hands: HandLandmarks,
    },
    /// No usable person: counted as a miss for both arms (never silently dropped).
    Miss {
        reason: String,
    },
}

impl Observation {
    /// A detection when the pose sample holds a person, a miss otherwise.
    pub fn from_samples(pose: PoseLandmarks, hands: HandLandmarks) -> Self {
        if pose.is_present() {
            Observation::Detected { pose, hands }
        } else {
            Observation::Miss { reason: "no person detected".to_string() }
        }
    }
}

/// Turns landmarks into both arms' angles (the reconstruction method under test).
pub trait Reconstructor {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles;

    /// The same for a given dataset record (a method with per-person calibration looks it up by
    /// the record's body); by default the record is not used.
    fn reconstruct_record(&self, _record: &ManifestRecord, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        self.reconstruct(pose, hands)
    }
}

impl<F: Fn(&PoseLandmarks, &HandLandmarks) -> ArmAngles> Reconstructor for F {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
        self(pose, hands)
    }
}

/// Which reference the errors are taken against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reference {
    /// Angles computed with the paper's formulas on the body's true 3D joints.
    Truth,
    /// The paper's table (not reachable for some poses).
    Table,
}

/// Which run's predictions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Run {
    /// Hand landmarks substituted where a hand was matched to the arm (the system's output).
    WithHands,
    /// The same pose with the hands withheld (the paper's "pose landmarks only" ablation).
    PoseOnly,
}

/// The outcome for one arm of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmOutcome {
    pub image: String,
    pub body: String,
    pub pose: String,
    pub view: String,
    pub arm: Arm,
    /// `None` when detected; why not otherwise.
    pub miss_reason: Option<String>,
    /// The reconstruction substituted hand landmarks for this arm.
    pub hand_used: bool,
    /// Degrees, [`JOINTS`] order; `None` for a miss or an angle the method flagged invalid.
    pub predicted_deg: ArmReference,
    pub pose_only_deg: ArmReference,
    pub truth_deg: ArmReference,
    pub table_deg: Option<ArmReference>,
}

impl ArmOutcome {
    pub fn detected(&self) -> bool {
        self.miss_reason.is_none()
    }

    /// Per-joint absolute (circular for forearm rotation) error; `None` where either side is unknown.
    pub fn errors_deg(&self, reference: Reference, run: Run) -> ArmReference {
        let refs = match reference {
            Reference::Truth => Some(self.truth_deg),
            Reference::Table => self.table_deg,
        };
        let pred = match run {
            Run::WithHands => &self.predicted_deg,
            Run::PoseOnly => &self.pose_only_deg,
        };
        let mut out = [None; 5];
        if let Some(refs) = refs {
            for (k, joint) in JOINTS.iter().enumerate() {
                if let (Some(p), Some(r)) = (pred[k], refs[k]) {
                    out[k] = Some(angle_error_deg(*joint, p, r));
                }
            }
        }
        out
    }
}

fn degrees(angles: &ArmAngles, arm: Arm) -> ArmReference {
    let set = angles.arm(arm);
    let mut out = [None; 5];
    for (k, joint) in JOINTS.iter().enumerate() {
        out[k] = set.get_deg(*joint);
    }
    out
}

/// Evaluates every manifest record with its observation (`observations[i]` for `manifest[i]`):
/// `method` reconstructs it twice (with the hands, and with the hands withheld for the ablation).
pub fn evaluate(
    manifest: &[ManifestRecord],
    observations: &[Observation],
    method: &dyn Reconstructor,
) -> Vec<ArmOutcome> {
    let mut out = Vec::with_capacity(manifest.len() * 2);
    for (rec, obs) in manifest.iter().zip(observations) {
        let (angles, pose_only, miss) = match obs {
            Observation::Detected { pose, hands } => {
                let no_hands = HandLandmarks {
                    image_width: hands.image_width,
                    image_height: hands.image_height,
                    ..HandLandmarks::default()
                };
                (
                    Some(method.reconstruct_record(rec, pose, hands)),
                    Some(method.reconstruct_record(rec, pose, &no_hands)),
                    None,
                )
            }
            Observation::Miss { reason } => (None, None, Some(reason.clone())),
        };
        for arm in Arm::BOTH {
            out.push(ArmOutcome {
                image: rec.image.clone(),
                body: rec.body.clone(),
                pose: rec.pose.clone(),
                view: rec.view_label(),
                arm,
                miss_reason: miss.clone(),
                hand_used: angles.as_ref().is_some_and(|a| a.arm(arm).source() == AngleSource::HandSubstituted),
                predicted_deg: angles.as_ref().map(|a| degrees(a, arm)).unwrap_or([None; 5]),
                pose_only_deg: pose_only.as_ref().map(|a| degrees(a, arm)).unwrap_or([None; 5]),
                truth_deg: rec.truth_deg[arm.index()],
                table_deg: rec.table_deg.map(|t| t[arm.index()]),
            });
        }
    }
    out
}
