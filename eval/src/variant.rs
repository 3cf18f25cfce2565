//! The improved method as evaluation runs it: chosen ingredients, each body's T-pose calibration
//! (found in the body's own images, as a live stream finds it in the person's first frames) and
//! the camera's focal length.

use mimic_reconstruct::improved::{self, BodyCalibration, Ingredients};
use mimic_reconstruct::ReconstructOptions;
use std::collections::HashMap;

use crate::evaluate::{Observation, Reconstructor};
use crate::manifest::ManifestRecord;

/// The improved method with chosen ingredients, as a [`Reconstructor`]; with per-body T-pose
/// calibrations when given (bodies without one stay uncalibrated) and, with `manifest_focal`, each
/// record's camera focal length where the ingredients name none.
#[derive(Debug, Clone)]
pub struct ImprovedVariant {
    pub opts: ReconstructOptions,
    pub ingredients: Ingredients,
    pub calibration_by_body: HashMap<String, BodyCalibration>,
    pub manifest_focal: bool,
}

impl ImprovedVariant {
    /// The ingredients for one record: its body's calibration and its camera's focal length.
    pub fn ingredients_for(&self, record: &ManifestRecord) -> Ingredients {
        Ingredients {
            calibration: self.calibration_by_body.get(&record.body).copied().or(self.ingredients.calibration),
            focal_px: self.ingredients.focal_px.or(if self.manifest_focal { record.focal_px } else { None }),
            ..self.ingredients
        }
    }
}

impl Reconstructor for ImprovedVariant {
    fn reconstruct(
        &self,
        pose: &mimic_common::PoseLandmarks,
        hands: &mimic_common::HandLandmarks,
    ) -> mimic_common::ArmAngles {
        improved::reconstruct_with(pose, Some(hands), &self.opts, &self.ingredients)
    }

    fn reconstruct_record(
        &self,
        record: &ManifestRecord,
        pose: &mimic_common::PoseLandmarks,
        hands: &mimic_common::HandLandmarks,
    ) -> mimic_common::ArmAngles {
        improved::reconstruct_with(pose, Some(hands), &self.opts, &self.ingredients_for(record))
    }
}

/// Per-body calibrations and the images they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Calibrations {
    pub by_body: HashMap<String, BodyCalibration>,
    /// Sorted.
    pub images: Vec<String>,
}

/// Per-body calibration from each body's T-poses, found by the image alone: the mean of
/// [`BodyCalibration::from_t_pose`] over the body's detected records that pass
/// [`BodyCalibration::is_t_pose`] (arms straight out sideways, facing the camera); for a body seen
/// only turned, over its T-pose records nearest to facing the camera (world yaw within the most
/// frontal one's). Bodies without a T-pose, and records without a body label, stay uncalibrated.
/// `observations[i]` is `manifest[i]`'s.
pub fn t_pose_calibrations(manifest: &[ManifestRecord], observations: &[Observation]) -> Calibrations {
    // Every body's T-pose records at any yaw: (world yaw, image, calibration).
    let mut by_body: HashMap<String, Vec<(f64, String, BodyCalibration)>> = HashMap::new();
    // A calibration is one person's: records without a body label name nobody.
    for (rec, obs) in manifest.iter().zip(observations).filter(|(r, _)| r.body != crate::manifest::UNKNOWN) {
        let Observation::Detected { pose, .. } = obs else { continue };
        let Some(yaw) = BodyCalibration::t_pose_world_yaw_rad(pose) else { continue };
        if let Some(c) = BodyCalibration::from_t_pose(pose) {
            by_body.entry(rec.body.clone()).or_default().push((yaw, rec.image.clone(), c));
        }
    }
    let mut out = Calibrations::default();
    for (body, cands) in by_body {
        // The frontal ones; a body seen only turned, its most frontal ones (the far shoulder of a
        // turned body is partly hidden, so a turned T-pose measures it worse).
        let nearest = cands.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
        let limit = nearest.max(improved::T_POSE_MAX_WORLD_YAW_DEG.to_radians());
        let chosen: Vec<_> = cands.into_iter().filter(|c| c.0 <= limit).collect();
        if let Some(c) = BodyCalibration::mean(&chosen.iter().map(|c| c.2).collect::<Vec<_>>()) {
            out.by_body.insert(body, c);
            out.images.extend(chosen.into_iter().map(|c| c.1));
        }
    }
    out.images.sort();
    out
}

/// Every body of the manifest calibrated on the one record whose `image` is `image` (e.g. a
/// sequence's first frame, a T-pose), whatever it looks like; an error names why it cannot be.
pub fn calibration_from_image(
    manifest: &[ManifestRecord],
    observations: &[Observation],
    image: &str,
) -> Result<Calibrations, String> {
    let Some(Observation::Detected { pose, .. }) =
        manifest.iter().position(|r| r.image == image).map(|i| &observations[i])
    else {
        return Err(format!("{image:?} is not a detected record of the manifest"));
    };
    let Some(c) = BodyCalibration::from_t_pose(pose) else {
        return Err(format!(
            "{image:?} gives no calibration (its arms' landmarks are incomplete, or its shoulder offset exceeds {} of \
             the torso)",
            improved::MAX_SHOULDER_DROP_PER_TORSO
        ));
    };
    Ok(Calibrations {
        by_body: manifest.iter().map(|r| (r.body.clone(), c)).collect(),
        images: vec![image.to_string()],
    })
}
