//! Hands from the pose: MediaPipe 0.10.14 Holistic's hand path (`HandLandmarksLeftAndRightCpu`
//! -> `HandLandmarksFromPoseCpu`), which needs no palm detection. For each side the pose's wrist,
//! pinky and index landmarks (15/17/19 left, 16/18/20 right) give a hand ROI, the `hand_recrop`
//! model refines it, and the hand landmark model runs in the refined ROI.
//!
//! The single steps as pure functions (constants from the graph configs, cited per item):
//! visibility gate -> [`roi_from_pose`] -> 256x256 crop -> `hand_recrop` -> [`decode_recrop`]
//! -> the landmark model ([`crate::HandEstimator::landmarks_in_roi`]). The estimator runs them
//! in [`crate::HandEstimator::hands_from_pose`]. In static mode the landmark model's ROI is the
//! re-crop ROI (Holistic's `HandTracking` only prefers a previous frame's ROI, which a fresh image
//! has not); tools/holistic_hands_reference.py reproduces `mp.solutions.holistic` to 0 px.

use mimic_common::samples::{Landmark, PoseLandmarks};
use mimic_common::Arm;
use mimic_vision::image_ops::{
    normalize_radians, project_from_crop, rotation_from_points, BorderMode, NormRect, Padding, RectTransform,
    TensorSpec,
};

use crate::pipeline::DecodeError;

/// `HandVisibilityFromHandLandmarksFromPose`: hands are predicted only where the pose wrist's
/// visibility exceeds this (`ThresholdingCalculator.threshold: 0.1`).
pub const MIN_WRIST_VISIBILITY: f32 = 0.1;

/// `HandLandmarksFromPoseToRecropRoi`: `RectTransformationCalculator` after
/// `HandDetectionsFromPoseToRectsCalculator` (scale 2.7, shift_y -0.1, square_long).
pub const POSE_ROI_TRANSFORM: RectTransform =
    RectTransform { scale_x: 2.7, scale_y: 2.7, shift_x: 0.0, shift_y: -0.1, square_long: true };

/// `HandRecropByRoiCpu`'s `ImageToTensorCalculator`: 256x256, keep aspect ratio, [0, 1]
/// (border mode unset: the calculator's default, replicate).
pub const RECROP_INPUT: TensorSpec =
    TensorSpec { width: 256, height: 256, value_min: 0.0, value_max: 1.0, border: BorderMode::Replicate };

/// `HandRecropByRoiCpu`'s `AlignmentPointsRectsCalculator`:
/// `rotation_vector_target_angle_degrees: -90` (keypoint 0 -> 1).
pub const RECROP_TARGET_ANGLE_RAD: f32 = -std::f32::consts::FRAC_PI_2;

/// `HandRecropByRoiCpu`'s final `RectTransformationCalculator` (scale 1, shift_y -0.1,
/// square_long): moves the crop from the wrist toward the fingertips.
pub const RECROP_ROI_TRANSFORM: RectTransform =
    RectTransform { scale_x: 1.0, scale_y: 1.0, shift_x: 0.0, shift_y: -0.1, square_long: true };

/// `hand_recrop.tflite`'s output: two 2D points (`TensorsToLandmarksCalculator.num_landmarks: 2`).
pub const RECROP_OUTPUT_LEN: usize = 4;

/// Pose landmark indices (wrist, pinky, index) of one side, the order of
/// `HandLandmarksLeftAndRightCpu`'s `SplitNormalizedLandmarkListCalculator` ranges. "Left" is the
/// pose's left: the subject's left arm in a non-mirrored image.
pub fn pose_palm_indices(arm: Arm) -> [usize; 3] {
    match arm {
        Arm::Left => [15, 17, 19],
        Arm::Right => [16, 18, 20],
    }
}

/// The side's (wrist, pinky, index) pose landmarks when the pose holds a person and the wrist
/// passes [`MIN_WRIST_VISIBILITY`] (`GateCalculator` on the visibility flag), `None` otherwise.
pub fn pose_palm(pose: &PoseLandmarks, arm: Arm) -> Option<[Landmark; 3]> {
    if !pose.is_present() {
        return None;
    }
    let [w, p, i] = pose_palm_indices(arm).map(|k| pose.landmarks[k]);
    let finite = [w, p, i].iter().all(|l| l.x.is_finite() && l.y.is_finite());
    (finite && w.visibility > MIN_WRIST_VISIBILITY).then_some([w, p, i])
}

/// `HandDetectionsFromPoseToRectsCalculator` + [`POSE_ROI_TRANSFORM`]: the ROI the re-crop model
/// searches. Centre on the estimated middle finger (2 index + pinky) / 3, side twice the
/// wrist -> middle distance (pixels), rotation wrist -> middle upright (target 90 degrees).
pub fn roi_from_pose(palm: &[Landmark; 3], image_width: u32, image_height: u32) -> NormRect {
    let (w, h) = (image_width as f32, image_height as f32);
    let [wrist, pinky, index] = palm;
    let (xw, yw) = (wrist.x * w, wrist.y * h);
    let (xi, yi) = (index.x * w, index.y * h);
    let (xp, yp) = (pinky.x * w, pinky.y * h);
    let (xm, ym) = ((2.0 * xi + xp) / 3.0, (2.0 * yi + yp) / 3.0);
    let box_size = ((xm - xw) * (xm - xw) + (ym - yw) * (ym - yw)).sqrt() * 2.0;
    let r = NormRect {
        x_center: xm / w,
        y_center: ym / h,
        width: box_size / w,
        height: box_size / h,
        rotation: rotation_from_points([xw / w, yw / h], [xm / w, ym / h], image_width, image_height),
    };
    POSE_ROI_TRANSFORM.apply(&r, image_width, image_height)
}

/// `hand_recrop` output for the crop of `roi` (made with `padding`) -> the refined hand ROI:
/// `TensorsToLandmarks` (/256), letterbox removal, projection through `roi`,
/// `AlignmentPointsRectsCalculator` (centre point 0, side 2 |p1 - p0| in pixels, rotation
/// p0 -> p1 with target -90 degrees), then [`RECROP_ROI_TRANSFORM`].
pub fn decode_recrop(
    output: &[f32],
    roi: &NormRect,
    padding: &Padding,
    image_width: u32,
    image_height: u32,
) -> Result<NormRect, DecodeError> {
    if output.len() != RECROP_OUTPUT_LEN {
        return Err(DecodeError::OutputSize {
            model: crate::pipeline::MODEL,
            index: 0,
            len: output.len(),
            expected: RECROP_OUTPUT_LEN,
        });
    }
    let s = RECROP_INPUT.width as f32;
    let p0 = project_from_crop(output[0] / s, output[1] / s, 0.0, padding, roi);
    let p1 = project_from_crop(output[2] / s, output[3] / s, 0.0, padding, roi);
    let (w, h) = (image_width as f32, image_height as f32);
    let (x0, y0) = (p0[0] * w, p0[1] * h);
    let (x1, y1) = (p1[0] * w, p1[1] * h);
    let box_size = ((x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0)).sqrt() * 2.0;
    let r = NormRect {
        x_center: x0 / w,
        y_center: y0 / h,
        width: box_size / w,
        height: box_size / h,
        rotation: normalize_radians(RECROP_TARGET_ANGLE_RAD - (-(y1 - y0)).atan2(x1 - x0)),
    };
    Ok(RECROP_ROI_TRANSFORM.apply(&r, image_width, image_height))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lm(x: f32, y: f32, visibility: f32) -> Landmark {
        Landmark { x, y, z: 0.0, visibility, presence: 1.0 }
    }

    #[test]
    fn pose_roi_of_an_upright_hand_is_centred_on_the_fingers_and_scaled() {
        // Wrist below the middle finger on a square image: no rotation; side 2 x 2.7 x distance.
        let palm = [lm(0.5, 0.6, 1.0), lm(0.47, 0.5, 1.0), lm(0.515, 0.5, 1.0)];
        let r = roi_from_pose(&palm, 100, 100);
        assert!(r.rotation.abs() < 1e-6, "{r:?}");
        let d = 0.1f32;
        assert!((r.width - 2.0 * d * 2.7).abs() < 1e-5 && (r.height - r.width).abs() < 1e-6, "{r:?}");
        // Middle at x = (2 * 0.515 + 0.47) / 3 = 0.5, y 0.5; shifted upward by 0.1 of the height
        // before scaling (2 d), as RectTransformationCalculator shifts first.
        assert!((r.x_center - 0.5).abs() < 1e-6 && (r.y_center - (0.5 - 0.1 * 2.0 * d)).abs() < 1e-6, "{r:?}");
        // A hand pointing right (fingers at +x) is rotated by +90 degrees.
        let palm = [lm(0.4, 0.5, 1.0), lm(0.5, 0.53, 1.0), lm(0.5, 0.485, 1.0)];
        let r = roi_from_pose(&palm, 100, 100);
        assert!((r.rotation - std::f32::consts::FRAC_PI_2).abs() < 1e-5, "{r:?}");
    }

    #[test]
    fn invisible_wrist_or_absent_person_gives_no_palm() {
        let mut pose = PoseLandmarks { person_present: 1, image_width: 10, image_height: 10, ..Default::default() };
        for k in [15, 17, 19] {
            pose.landmarks[k] = lm(0.5, 0.5, 0.9);
        }
        pose.landmarks[15].visibility = 0.05;
        assert!(pose_palm(&pose, Arm::Left).is_none());
        pose.landmarks[15].visibility = 0.2;
        assert!(pose_palm(&pose, Arm::Left).is_some());
        pose.person_present = 0;
        assert!(pose_palm(&pose, Arm::Left).is_none());
    }

    #[test]
    fn recrop_points_map_to_a_square_roi_pointing_from_p0_to_p1() {
        // Identity ROI over a square image: p0 at the centre, p1 straight above it.
        let roi = NormRect { x_center: 0.5, y_center: 0.5, width: 1.0, height: 1.0, rotation: 0.0 };
        let pad = Padding::default();
        let out = [128.0, 128.0, 128.0, 64.0];
        let r = decode_recrop(&out, &roi, &pad, 256, 256).unwrap();
        // Up (p1 above p0) with target -90 degrees: rotation -90 - 90 = -180 -> pi after normalising.
        assert!((r.rotation.abs() - std::f32::consts::PI).abs() < 1e-5, "{r:?}");
        assert!((r.width - 0.5).abs() < 1e-6 && (r.height - 0.5).abs() < 1e-6, "{r:?}");
        assert!(decode_recrop(&out[..3], &roi, &pad, 256, 256).is_err());
    }
}
