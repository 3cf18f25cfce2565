//! The single-frame steps of MediaPipe's legacy Pose graph, as pure functions over model
//! tensors (no model, no state): detector decoding, detection -> ROI, landmark decoding with
//! heatmap refinement, projection to the image, world landmarks, aux landmarks -> next ROI.

use mimic_vision::image_ops::{
    alignment_points_rect, project_from_crop, BorderMode, NormRect, Padding, RectTransform, TensorSpec,
};
use mimic_vision::ssd::{self, Anchor, DecodeOptions, Detection};

/// Landmark pairs that swap under a horizontal mirror image (the subject's left and right).
pub use mimic_common::samples::POSE_MIRROR_PAIRS as MIRROR_PAIRS;

/// Landmarks the model outputs: 33 body + 2 auxiliary (ROI) + 4 unused.
pub const MODEL_LANDMARK_COUNT: usize = 39;
pub const BODY_LANDMARK_COUNT: usize = 33;
/// Auxiliary landmarks: 33 = centre point, 34 = size/rotation point.
pub const AUX_CENTER: usize = 33;
pub const AUX_SCALE: usize = 34;

/// Detector input: whole image letterboxed to 224x224, values in [-1, 1], zero border.
pub const DETECTOR_INPUT: TensorSpec =
    TensorSpec { width: 224, height: 224, value_min: -1.0, value_max: 1.0, border: BorderMode::Zero };
/// Landmark model input: rotated ROI crop 256x256, values in [0, 1], replicated border.
pub const LANDMARK_INPUT: TensorSpec =
    TensorSpec { width: 256, height: 256, value_min: 0.0, value_max: 1.0, border: BorderMode::Replicate };
/// Heatmap refinement window: the 0.10.14 legacy solution behaves like the proto default 9
/// (the graph text's 7 is not what runs; see mediapipe-pipeline.md 4.4).
pub const HEATMAP_KERNEL: usize = 9;
/// `min_confidence_to_refine` (proto default).
pub const HEATMAP_MIN_CONFIDENCE: f32 = 0.5;
/// NMS overlap above which detections are merged (legacy graph).
pub const NMS_MIN_SUPPRESSION_THRESHOLD: f32 = 0.3;

/// ROI expansion around the alignment rect, both for detections and for tracking.
pub const ROI_TRANSFORM: RectTransform =
    RectTransform { scale_x: 1.25, scale_y: 1.25, shift_x: 0.0, shift_y: 0.0, square_long: true };

pub use mimic_vision::stage::DecodeError;

/// The model name in this stage's decode errors.
const MODEL: &str = "pose";

fn check_len(index: usize, v: &[f32], expected: usize) -> Result<(), DecodeError> {
    mimic_vision::stage::check_len(MODEL, index, v, expected)
}

/// Detector outputs (boxes, score logits) -> the best person detection after weighted NMS, in
/// image coordinates, or None.
pub fn decode_person_detection(
    raw_boxes: &[f32],
    raw_scores: &[f32],
    anchors: &[Anchor],
    min_score: f32,
    letterbox: &Padding,
) -> Result<Option<Detection>, DecodeError> {
    let dets = ssd::decode(raw_boxes, raw_scores, anchors, &DecodeOptions::pose_detection(min_score))?;
    let best = ssd::weighted_nms(dets, NMS_MIN_SUPPRESSION_THRESHOLD).into_iter().next();
    Ok(best.map(|d| ssd::remove_letterbox(&d, letterbox)))
}

/// Detection -> landmark-model ROI: centre at the mid-hip keypoint 0, side twice the distance
/// to keypoint 1, rotation kp0 -> kp1 up, then x1.25 and squared.
pub fn roi_from_detection(d: &Detection, image_width: u32, image_height: u32) -> NormRect {
    let r = alignment_points_rect(d.keypoints[0], d.keypoints[1], image_width, image_height);
    ROI_TRANSFORM.apply(&r, image_width, image_height)
}

/// One landmark: x, y normalised to the image (or crop), z on x's scale.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PoseLandmark {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub visibility: f32,
    pub presence: f32,
}

/// Decoded landmark-model output for one ROI.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseLandmarkResult {
    /// Pose presence flag (already a probability).
    pub flag: f32,
    /// All 39 model landmarks projected to the image.
    pub landmarks: [PoseLandmark; MODEL_LANDMARK_COUNT],
    /// 33 world landmarks (metres), rotated by the ROI's rotation; visibility/presence copied.
    pub world: [PoseLandmark; BODY_LANDMARK_COUNT],
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `RefineLandmarksFromHeatmapCalculator`: heatmap is `h x w x MODEL_LANDMARK_COUNT` logits.
/// Keeps MediaPipe's quirks: the column is truncated toward zero (so slightly negative x still
/// refines), and only the column is checked against the upper bound.
pub fn refine_from_heatmap(
    lms: &mut [PoseLandmark],
    heatmap: &[f32],
    hm_height: usize,
    hm_width: usize,
    kernel: usize,
    min_confidence: f32,
) {
    let channels = lms.len();
    let offset = (kernel as i64 - 1) / 2;
    for (i, lm) in lms.iter_mut().enumerate() {
        let center_col = (lm.x * hm_width as f32) as i64;
        let center_row = (lm.y * hm_height as f32) as i64;
        if center_col < 0 || center_col >= hm_width as i64 || center_row < 0 || center_col >= hm_height as i64 {
            continue;
        }
        let begin_col = (center_col - offset).max(0);
        let end_col = (center_col + offset + 1).min(hm_width as i64);
        let begin_row = (center_row - offset).max(0);
        let end_row = (center_row + offset + 1).min(hm_height as i64);
        let (mut sum, mut wcol, mut wrow, mut max_conf) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for row in begin_row..end_row {
            for col in begin_col..end_col {
                let idx = (row as usize * hm_width + col as usize) * channels + i;
                let c = sigmoid(heatmap[idx]);
                sum += c;
                max_conf = max_conf.max(c);
                wcol += col as f32 * c;
                wrow += row as f32 * c;
            }
        }
        if max_conf >= min_confidence && sum > 0.0 {
            lm.x = wcol / hm_width as f32 / sum;
            lm.y = wrow / hm_height as f32 / sum;
        }
    }
}

/// Landmark-model outputs in MediaPipe's order: landmarks (39x5), flag, segmentation (unused),
/// heatmap (64x64x39), world (39x3).
pub struct PoseModelOutputs<'a> {
    pub landmarks: &'a [f32],
    pub flag: &'a [f32],
    pub heatmap: &'a [f32],
    pub world: &'a [f32],
}

impl<'a> PoseModelOutputs<'a> {
    /// From the model's outputs in interpreter order.
    pub fn from_outputs(outputs: &'a [Vec<f32>]) -> Result<Self, DecodeError> {
        if outputs.len() < 5 {
            return Err(DecodeError::OutputSize { model: MODEL, index: outputs.len(), len: 0, expected: 5 });
        }
        Ok(Self { landmarks: &outputs[0], flag: &outputs[1], heatmap: &outputs[3], world: &outputs[4] })
    }
}

/// The landmark model's outputs decoded in its input crop, before projection to the image:
/// landmarks in tensor-normalised coordinates (heatmap-refined), world landmarks in the crop's
/// frame (before the ROI's rotation).
#[derive(Debug, Clone, PartialEq)]
pub struct CropLandmarks {
    pub flag: f32,
    pub landmarks: [PoseLandmark; MODEL_LANDMARK_COUNT],
    pub world: [[f32; 3]; BODY_LANDMARK_COUNT],
}

impl CropLandmarks {
    /// What the model said about the mirror image of its crop, mapped back to the crop: x
    /// mirrored (tensor x -> 1 - x, world x -> -x) and the left/right landmarks swapped
    /// ([`MIRROR_PAIRS`]). The input of [`Self::average`] for the flip average.
    pub fn unmirrored(&self) -> Self {
        let mut out = self.clone();
        for lm in out.landmarks.iter_mut() {
            lm.x = 1.0 - lm.x;
        }
        for w in out.world.iter_mut() {
            w[0] = -w[0];
        }
        for &(a, b) in &MIRROR_PAIRS {
            out.landmarks.swap(a, b);
            out.world.swap(a, b);
        }
        out
    }

    /// The mean of two decodings of the same crop (flag, coordinates, visibility, presence).
    pub fn average(&self, other: &Self) -> Self {
        let mean = |a: f32, b: f32| 0.5 * (a + b);
        let mut out = self.clone();
        out.flag = mean(self.flag, other.flag);
        for (o, b) in out.landmarks.iter_mut().zip(&other.landmarks) {
            *o = PoseLandmark {
                x: mean(o.x, b.x),
                y: mean(o.y, b.y),
                z: mean(o.z, b.z),
                visibility: mean(o.visibility, b.visibility),
                presence: mean(o.presence, b.presence),
            };
        }
        for (o, b) in out.world.iter_mut().zip(&other.world) {
            *o = [mean(o[0], b[0]), mean(o[1], b[1]), mean(o[2], b[2])];
        }
        out
    }

    /// Projected to the image through the crop of `roi` (made with `padding`); world landmarks
    /// rotated by the ROI's rotation, with the landmarks' visibility and presence.
    pub fn project(&self, roi: &NormRect, padding: &Padding) -> PoseLandmarkResult {
        let (sin, cos) = roi.rotation.sin_cos();
        let mut world = [PoseLandmark::default(); BODY_LANDMARK_COUNT];
        for (i, w) in world.iter_mut().enumerate() {
            let [x, y, z] = self.world[i];
            *w = PoseLandmark {
                x: cos * x - sin * y,
                y: sin * x + cos * y,
                z,
                visibility: self.landmarks[i].visibility,
                presence: self.landmarks[i].presence,
            };
        }
        let mut lms = self.landmarks;
        for lm in lms.iter_mut() {
            let [x, y, z] = project_from_crop(lm.x, lm.y, lm.z, padding, roi);
            lm.x = x;
            lm.y = y;
            lm.z = z;
        }
        PoseLandmarkResult { flag: self.flag, landmarks: lms, world }
    }
}

/// Decodes the landmark model's outputs in its crop, from an input of `input_size` pixels.
/// Heatmap refinement uses `kernel` (None = no refinement).
pub fn decode_in_crop(
    out: &PoseModelOutputs<'_>,
    input_size: u32,
    kernel: Option<usize>,
) -> Result<CropLandmarks, DecodeError> {
    check_len(0, out.landmarks, MODEL_LANDMARK_COUNT * 5)?;
    check_len(1, out.flag, 1)?;
    check_len(4, out.world, MODEL_LANDMARK_COUNT * 3)?;
    let hm_cells = out.heatmap.len() / MODEL_LANDMARK_COUNT;
    let hm_side = (hm_cells as f64).sqrt() as usize;
    check_len(3, out.heatmap, hm_side * hm_side * MODEL_LANDMARK_COUNT)?;
    let s = input_size as f32;
    let mut lms = [PoseLandmark::default(); MODEL_LANDMARK_COUNT];
    for (i, lm) in lms.iter_mut().enumerate() {
        let r = &out.landmarks[i * 5..i * 5 + 5];
        *lm =
            PoseLandmark { x: r[0] / s, y: r[1] / s, z: r[2] / s, visibility: sigmoid(r[3]), presence: sigmoid(r[4]) };
    }
    if let Some(k) = kernel {
        refine_from_heatmap(&mut lms, out.heatmap, hm_side, hm_side, k, HEATMAP_MIN_CONFIDENCE);
    }
    let mut world = [[0.0f32; 3]; BODY_LANDMARK_COUNT];
    for (i, w) in world.iter_mut().enumerate() {
        *w = [out.world[i * 3], out.world[i * 3 + 1], out.world[i * 3 + 2]];
    }
    Ok(CropLandmarks { flag: out.flag[0], landmarks: lms, world })
}

/// Decodes the landmark model's outputs for the crop of `roi` (made with `padding`) from an
/// input of `input_size` pixels. Heatmap refinement uses `kernel` (None = no refinement).
pub fn decode_pose_landmarks(
    out: &PoseModelOutputs<'_>,
    input_size: u32,
    roi: &NormRect,
    padding: &Padding,
    kernel: Option<usize>,
) -> Result<PoseLandmarkResult, DecodeError> {
    Ok(decode_in_crop(out, input_size, kernel)?.project(roi, padding))
}

/// The AlignmentPointsRects rect of the aux landmarks (no scaling): the next ROI before x1.25,
/// and the object-scale ROI of the smoothing filters.
pub fn aux_alignment_rect(
    center: &PoseLandmark,
    scale: &PoseLandmark,
    image_width: u32,
    image_height: u32,
) -> NormRect {
    alignment_points_rect([center.x, center.y], [scale.x, scale.y], image_width, image_height)
}

/// Next frame's ROI from (smoothed) aux landmarks.
pub fn roi_from_aux(center: &PoseLandmark, scale: &PoseLandmark, image_width: u32, image_height: u32) -> NormRect {
    ROI_TRANSFORM.apply(&aux_alignment_rect(center, scale, image_width, image_height), image_width, image_height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heatmap_refinement_takes_the_weighted_window_mean() {
        // 8x8 map, 1 channel: a single hot cell at (row 3, col 5).
        let mut hm = vec![-50.0f32; 64];
        hm[3 * 8 + 5] = 50.0;
        let mut lm = [PoseLandmark { x: 4.5 / 8.0, y: 3.2 / 8.0, ..Default::default() }];
        refine_from_heatmap(&mut lm, &hm, 8, 8, 3, 0.5);
        assert!((lm[0].x - 5.0 / 8.0).abs() < 1e-4 && (lm[0].y - 3.0 / 8.0).abs() < 1e-4, "{lm:?}");
        // No confident cell in the window: unchanged.
        let mut far = [PoseLandmark { x: 0.05, y: 0.9, ..Default::default() }];
        refine_from_heatmap(&mut far, &hm, 8, 8, 3, 0.5);
        assert_eq!(far[0].x, 0.05);
        // Slightly negative x truncates to column 0 and still refines (MediaPipe's quirk).
        let mut hm2 = vec![-50.0f32; 64];
        hm2[0] = 50.0;
        let mut neg = [PoseLandmark { x: -0.01, y: 0.01, ..Default::default() }];
        refine_from_heatmap(&mut neg, &hm2, 8, 8, 3, 0.5);
        assert!(neg[0].x.abs() < 1e-4 && neg[0].y.abs() < 1e-4);
    }
}
