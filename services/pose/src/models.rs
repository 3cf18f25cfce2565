//! Loading the configured models with `mimic_vision`'s runtime.

use mimic_vision::stage::{input_side, runner, ModelError, ModelFile, ModelRunner};
use mimic_vision::{Model, RuntimeOptions};

use crate::config::{PoseConfig, PoseModelChoice};
use mimic_common::config::resolve_in_repo as resolve;

/// Where the two models come from.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseModelFiles {
    pub detector: ModelFile,
    pub landmarks: ModelFile,
}

/// Inner model names of a `pose_landmarker_*.task` bundle.
pub const TASK_DETECTOR: &str = "pose_detector.tflite";
pub const TASK_LANDMARKS: &str = "pose_landmarks_detector.tflite";

impl PoseModelFiles {
    pub fn from_config(cfg: &PoseConfig) -> Result<Self, ModelError> {
        match (cfg.model, &cfg.task_file) {
            (PoseModelChoice::Task, Some(task)) => Ok(Self {
                detector: ModelFile::TaskEntry { task: resolve(task), inner: TASK_DETECTOR },
                landmarks: ModelFile::TaskEntry { task: resolve(task), inner: TASK_LANDMARKS },
            }),
            _ => Ok(Self {
                detector: ModelFile::from_catalog("pose", "pose_detection")?,
                landmarks: ModelFile::from_catalog("pose", "pose_landmark_full")?,
            }),
        }
    }
}

/// The configured landmark model's `.tflite` bytes (what its calibration file is keyed by).
pub fn landmark_model_bytes(cfg: &PoseConfig) -> Result<Vec<u8>, ModelError> {
    PoseModelFiles::from_config(cfg)?.landmarks.bytes("pose landmark")
}

/// The landmark model's outputs the pipeline reads (landmarks, presence flag, heatmap, world
/// landmarks): the segmentation mask (output 2) is never used and costs about half of the
/// model's time, so the session is built without it. (Defined next to the runtime so that
/// `mimic models bench` measures the same pruned graph.)
pub const LANDMARK_OUTPUTS_USED: [usize; 4] = mimic_vision::catalog::POSE_LANDMARK_PIPELINE_OUTPUTS;

/// Number of outputs of MediaPipe's pose landmark models.
const LANDMARK_OUTPUT_COUNT: usize = 5;

/// Like [`runner`] for a session built for some outputs only: the outputs come back at their
/// positions in the full model's order, those not computed as empty vectors.
pub fn runner_in_full_order(mut model: Model, full_count: usize) -> ModelRunner {
    let slots = model.output_indices().to_vec();
    Box::new(move |inputs: &[&[f32]]| {
        let outs = model.run(inputs)?;
        let mut full = vec![Vec::new(); full_count];
        for (slot, out) in slots.iter().zip(outs) {
            if let Some(s) = full.get_mut(*slot) {
                *s = out;
            }
        }
        Ok(full)
    })
}

/// Loads (detector, landmark model, landmark input side).
pub(crate) fn load(cfg: &PoseConfig) -> Result<(ModelRunner, ModelRunner, u32), ModelError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let landmark_opts = RuntimeOptions {
        outputs: Some(LANDMARK_OUTPUTS_USED.to_vec()),
        precision: cfg.landmark_precision.for_mode(cfg.mode == crate::RunMode::Video),
        ..opts.clone()
    };
    let files = PoseModelFiles::from_config(cfg)?;
    let detector = files.detector.load("pose detection", &opts)?;
    let landmarks = files.landmarks.load("pose landmark", &landmark_opts)?;
    let unsuitable = |what: &'static str, model: &Model, reason: String| ModelError::Unsuitable {
        what,
        path: model.label().into(),
        reason,
    };
    if input_side(&detector) != Some(crate::pipeline::DETECTOR_INPUT.width) {
        let reason = format!("input {:?} is not 1x224x224x3", detector.inputs());
        return Err(unsuitable("pose detection", &detector, reason));
    }
    let side = input_side(&landmarks).ok_or_else(|| {
        unsuitable("pose landmark", &landmarks, format!("input {:?} is not a square NHWC image", landmarks.inputs()))
    })?;
    // A model with fewer outputs fails the selection when loading; check the kept ones arrived.
    if landmarks.output_indices() != LANDMARK_OUTPUTS_USED {
        let reason = format!("outputs {:?}, expected {LANDMARK_OUTPUTS_USED:?}", landmarks.output_indices());
        return Err(unsuitable("pose landmark", &landmarks, reason));
    }
    Ok((runner(detector), runner_in_full_order(landmarks, LANDMARK_OUTPUT_COUNT), side))
}
