//! The single-frame steps of MediaPipe's legacy Hands graph (`hand_landmark_tracking_cpu`) as
//! pure functions over model tensors: palm decoding, palm -> hand ROI, landmark decoding and
//! projection, handedness, landmarks -> next ROI, and the association of palm ROIs with
//! tracked ROIs.

use mimic_vision::image_ops::{
    normalize_radians, project_from_crop, rect_iou, rotation_from_points, BorderMode, NormRect, Padding, RectTransform,
    TensorSpec,
};
use mimic_vision::ssd::{self, Anchor, DecodeOptions, Detection};

pub const HAND_LANDMARK_COUNT: usize = 21;

/// Palm detector input: whole image letterboxed to 192x192, [0, 1], zero border.
pub const PALM_INPUT: TensorSpec =
    TensorSpec { width: 192, height: 192, value_min: 0.0, value_max: 1.0, border: BorderMode::Zero };
/// Hand landmark model input: rotated ROI crop 224x224, [0, 1], replicated border.
pub const LANDMARK_INPUT: TensorSpec =
    TensorSpec { width: 224, height: 224, value_min: 0.0, value_max: 1.0, border: BorderMode::Replicate };
pub const NMS_MIN_SUPPRESSION_THRESHOLD: f32 = 0.3;
/// `AssociationNormRectCalculator.min_similarity_threshold`.
pub const ASSOCIATION_IOU_THRESHOLD: f32 = 0.5;
/// `TensorsToLandmarks.normalize_z` of the hand landmark model.
pub const NORMALIZE_Z: f32 = 0.4;

/// Palm box -> hand ROI: shift half a box height toward the fingers, square, x2.6.
pub const PALM_ROI_TRANSFORM: RectTransform =
    RectTransform { scale_x: 2.6, scale_y: 2.6, shift_x: 0.0, shift_y: -0.5, square_long: true };
/// Landmarks -> next-frame ROI.
pub const LANDMARKS_ROI_TRANSFORM: RectTransform =
    RectTransform { scale_x: 2.0, scale_y: 2.0, shift_x: 0.0, shift_y: -0.1, square_long: true };

pub use mimic_vision::stage::DecodeError;

/// The model name in this stage's decode errors.
pub(crate) const MODEL: &str = "hand";

/// Palm detector outputs -> up to `max_hands` palms after weighted NMS, best first, in image
/// coordinates.
pub fn decode_palms(
    raw_boxes: &[f32],
    raw_scores: &[f32],
    anchors: &[Anchor],
    min_score: f32,
    letterbox: &Padding,
    max_hands: usize,
) -> Result<Vec<Detection>, DecodeError> {
    let dets = ssd::decode(raw_boxes, raw_scores, anchors, &DecodeOptions::palm_detection(min_score))?;
    Ok(ssd::weighted_nms(dets, NMS_MIN_SUPPRESSION_THRESHOLD)
        .into_iter()
        .take(max_hands)
        .map(|d| ssd::remove_letterbox(&d, letterbox))
        .collect())
}

/// Palm detection -> hand ROI (box centre and size, rotation wrist kp0 -> middle MCP kp2).
pub fn roi_from_palm(d: &Detection, image_width: u32, image_height: u32) -> NormRect {
    let r = NormRect {
        x_center: d.xmin + d.width / 2.0,
        y_center: d.ymin + d.height / 2.0,
        width: d.width,
        height: d.height,
        rotation: rotation_from_points(d.keypoints[0], d.keypoints[2], image_width, image_height),
    };
    PALM_ROI_TRANSFORM.apply(&r, image_width, image_height)
}

/// Decoded hand landmark model output for one ROI.
#[derive(Debug, Clone, PartialEq)]
pub struct HandLandmarkResult {
    /// Hand presence flag (already a probability).
    pub flag: f32,
    /// Raw handedness output s: MediaPipe labels "Left" when s > 0.5 (mirrored-image convention).
    pub handedness_raw: f32,
    /// 21 landmarks projected to the image (x, y normalised, z on x's scale).
    pub landmarks: [[f32; 3]; HAND_LANDMARK_COUNT],
    /// 21 world landmarks (metres) rotated by the ROI's rotation.
    pub world: [[f32; 3]; HAND_LANDMARK_COUNT],
}

impl HandLandmarkResult {
    /// MediaPipe's top-1 binary classification: ("Left", s) or ("Right", 1 - s).
    pub fn is_left(&self) -> bool {
        self.handedness_raw > 0.5
    }
    pub fn handedness_score(&self) -> f32 {
        self.handedness_raw.max(1.0 - self.handedness_raw)
    }
}

fn check_len(index: usize, v: &[f32], expected: usize) -> Result<(), DecodeError> {
    mimic_vision::stage::check_len(MODEL, index, v, expected)
}

/// The landmark model's outputs on the mirror image of its crop (landmarks 63 in input pixels,
/// flag, handedness, world 63), mapped back to the crop: x -> `input_size` - x, world x -> -x,
/// and the handedness reversed (a mirrored left hand looks like a right hand). Lengths are
/// checked by [`decode_hand_landmarks`].
pub fn unmirror_outputs(outputs: &[Vec<f32>], input_size: u32) -> Vec<Vec<f32>> {
    let mut out = outputs.to_vec();
    if out.len() >= 4 {
        for p in out[0].chunks_exact_mut(3) {
            p[0] = input_size as f32 - p[0];
        }
        for h in out[2].iter_mut() {
            *h = 1.0 - *h;
        }
        for p in out[3].chunks_exact_mut(3) {
            p[0] = -p[0];
        }
    }
    out
}

/// The element-wise mean of two runs' outputs on the same crop (the flip average).
pub fn average_outputs(a: &[Vec<f32>], b: &[Vec<f32>]) -> Vec<Vec<f32>> {
    a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| 0.5 * (p + q)).collect()).collect()
}

/// Decodes the landmark model outputs (landmarks 63, flag, handedness, world 63) for the crop of
/// `roi` made with `padding` from an input of `input_size` pixels.
pub fn decode_hand_landmarks(
    outputs: &[Vec<f32>],
    input_size: u32,
    roi: &NormRect,
    padding: &Padding,
) -> Result<HandLandmarkResult, DecodeError> {
    if outputs.len() < 4 {
        return Err(DecodeError::OutputSize { model: MODEL, index: outputs.len(), len: 0, expected: 4 });
    }
    check_len(0, &outputs[0], HAND_LANDMARK_COUNT * 3)?;
    check_len(1, &outputs[1], 1)?;
    check_len(2, &outputs[2], 1)?;
    check_len(3, &outputs[3], HAND_LANDMARK_COUNT * 3)?;
    let s = input_size as f32;
    let (sin, cos) = roi.rotation.sin_cos();
    let mut landmarks = [[0.0f32; 3]; HAND_LANDMARK_COUNT];
    let mut world = [[0.0f32; 3]; HAND_LANDMARK_COUNT];
    for i in 0..HAND_LANDMARK_COUNT {
        let r = &outputs[0][i * 3..i * 3 + 3];
        landmarks[i] = project_from_crop(r[0] / s, r[1] / s, r[2] / s / NORMALIZE_Z, padding, roi);
        let wr = &outputs[3][i * 3..i * 3 + 3];
        world[i] = [cos * wr[0] - sin * wr[1], sin * wr[0] + cos * wr[1], wr[2]];
    }
    Ok(HandLandmarkResult { flag: outputs[1][0], handedness_raw: outputs[2][0], landmarks, world })
}

/// The 12 landmarks `HandLandmarksToRectCalculator` uses (wrist, thumb base, finger bases).
const ROI_LANDMARKS: [usize; 12] = [0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18];

/// `HandLandmarksToRectCalculator` + RectTransformation (x2, shift -0.1, square): next ROI.
pub fn roi_from_landmarks(lms: &[[f32; 3]; HAND_LANDMARK_COUNT], image_width: u32, image_height: u32) -> NormRect {
    let (w, h) = (image_width as f32, image_height as f32);
    let pts: Vec<[f32; 2]> = ROI_LANDMARKS.iter().map(|&i| [lms[i][0], lms[i][1]]).collect();
    // Rotation: wrist -> mean of (mean of index and ring MCP) and middle MCP, in pixels.
    let (x0, y0) = (pts[0][0] * w, pts[0][1] * h);
    let x1 = ((pts[4][0] + pts[8][0]) / 2.0 + pts[6][0]) / 2.0 * w;
    let y1 = ((pts[4][1] + pts[8][1]) / 2.0 + pts[6][1]) / 2.0 * h;
    let rotation = normalize_radians(std::f32::consts::FRAC_PI_2 - (-(y1 - y0)).atan2(x1 - x0));
    let reverse = normalize_radians(-rotation);
    // MediaPipe starts the max accumulators at FLT_MIN (the smallest positive float).
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (f32::MAX, f32::MAX, f32::MIN_POSITIVE, f32::MIN_POSITIVE);
    for p in &pts {
        min_x = min_x.min(p[0]);
        max_x = max_x.max(p[0]);
        min_y = min_y.min(p[1]);
        max_y = max_y.max(p[1]);
    }
    let (cx, cy) = ((max_x + min_x) / 2.0, (max_y + min_y) / 2.0);
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (f32::MAX, f32::MAX, f32::MIN_POSITIVE, f32::MIN_POSITIVE);
    let (rs, rc) = reverse.sin_cos();
    for p in &pts {
        let (ox, oy) = ((p[0] - cx) * w, (p[1] - cy) * h);
        let (px, py) = (ox * rc - oy * rs, ox * rs + oy * rc);
        min_x = min_x.min(px);
        max_x = max_x.max(px);
        min_y = min_y.min(py);
        max_y = max_y.max(py);
    }
    let (pcx, pcy) = ((max_x + min_x) / 2.0, (max_y + min_y) / 2.0);
    let (s, c) = rotation.sin_cos();
    let center_x = pcx * c - pcy * s + w * cx;
    let center_y = pcx * s + pcy * c + h * cy;
    let r = NormRect {
        x_center: center_x / w,
        y_center: center_y / h,
        width: (max_x - min_x) / w,
        height: (max_y - min_y) / h,
        rotation,
    };
    LANDMARKS_ROI_TRANSFORM.apply(&r, image_width, image_height)
}

/// `AssociationNormRectCalculator`: the first non-empty list seeds the result; every later
/// element removes the existing elements it overlaps (IoU > threshold, rotation ignored) and is
/// appended. Lists in priority order: this frame's palm ROIs, then the tracked ROIs.
pub fn associate(lists: &[&[NormRect]], threshold: f32) -> Vec<NormRect> {
    let mut result: Vec<NormRect> = Vec::new();
    let mut seeded = false;
    for list in lists {
        for (k, r) in list.iter().enumerate() {
            if !seeded && k == 0 {
                result.push(*r);
                continue;
            }
            result.retain(|e| rect_iou(r, e) <= threshold);
            result.push(*r);
        }
        seeded |= !list.is_empty();
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unmirrored_outputs_mirror_x_and_handedness_and_twice_is_identity() {
        let lm: Vec<f32> = (0..HAND_LANDMARK_COUNT * 3).map(|i| i as f32).collect();
        let world: Vec<f32> = (0..HAND_LANDMARK_COUNT * 3).map(|i| 0.01 * i as f32 - 0.2).collect();
        let outputs = vec![lm.clone(), vec![0.9], vec![0.8], world.clone()];
        let u = unmirror_outputs(&outputs, 224);
        assert_eq!((u[0][0], u[0][1], u[0][2]), (224.0, 1.0, 2.0));
        assert_eq!((u[0][3], u[0][4]), (221.0, 4.0));
        assert_eq!(u[1], vec![0.9]);
        assert!((u[2][0] - 0.2).abs() < 1e-6, "a mirrored left hand is a right hand: {:?}", u[2]);
        assert_eq!((u[3][0], u[3][1], u[3][2]), (0.2, world[1], world[2]));
        assert_eq!(unmirror_outputs(&u, 224), outputs);
        // The mean of a run and its own mirror image's run, mapped back: x at the crop's centre
        // line between them, handedness undecided.
        let a = average_outputs(&outputs, &u);
        assert_eq!(a[0][0], 112.0);
        assert!((a[2][0] - 0.5).abs() < 1e-6);
        assert!(a[3].chunks(3).all(|p| p[0].abs() < 1e-6));
    }

    fn rect(x: f32, y: f32, s: f32) -> NormRect {
        NormRect { x_center: x, y_center: y, width: s, height: s, rotation: 0.3 }
    }

    #[test]
    fn association_replaces_overlapping_palm_rois_with_tracked_ones() {
        let palms = [rect(0.2, 0.5, 0.2), rect(0.8, 0.5, 0.2)];
        let tracked = [rect(0.21, 0.5, 0.2)];
        let out = associate(&[&palms, &tracked], 0.5);
        assert_eq!(out, vec![palms[1], tracked[0]]);
        // Nothing tracked: the palms as they are; nothing detected: the tracked ones.
        assert_eq!(associate(&[&palms, &[]], 0.5), palms.to_vec());
        assert_eq!(associate(&[&[], &tracked], 0.5), tracked.to_vec());
        // A non-overlapping tracked hand is added: more ROIs than max hands can result.
        let far = [rect(0.5, 0.1, 0.1)];
        assert_eq!(associate(&[&palms, &far], 0.5).len(), 3);
    }

    #[test]
    fn landmarks_roi_is_upright_for_a_vertical_hand() {
        // A hand pointing straight up: wrist at the bottom, finger bases above it.
        let mut lms = [[0.0f32; 3]; HAND_LANDMARK_COUNT];
        for (i, l) in lms.iter_mut().enumerate() {
            let col = (i % 5) as f32;
            *l = [0.45 + 0.025 * col, 0.6 - 0.02 * (i / 5) as f32, 0.0];
        }
        lms[0] = [0.5, 0.7, 0.0];
        lms[9] = [0.5, 0.5, 0.0];
        lms[5] = [0.47, 0.52, 0.0];
        lms[13] = [0.53, 0.52, 0.0];
        let r = roi_from_landmarks(&lms, 100, 100);
        assert!(r.rotation.abs() < 1e-5, "{r:?}");
        assert!((r.width - r.height).abs() < 1e-6 && r.width > 0.2);
    }
}
