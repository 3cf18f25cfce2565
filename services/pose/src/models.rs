//! Loading the configured models with `mimic_vision`'s runtime.

use std::path::PathBuf;

use mimic_vision::{Model, ModelCatalog, RuntimeOptions};

use crate::config::{PoseConfig, PoseModelChoice};
use crate::estimator::{ModelRunner, PoseError};
use mimic_common::config::resolve_in_repo as resolve;

/// Where the two models come from.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseModelFiles {
    Bundled { detector: PathBuf, landmarks: PathBuf },
    Task { task: PathBuf },
}

/// Inner model names of a `pose_landmarker_*.task` bundle.
pub const TASK_DETECTOR: &str = "pose_detector.tflite";
pub const TASK_LANDMARKS: &str = "pose_landmarks_detector.tflite";

impl PoseModelFiles {
    pub fn from_config(cfg: &PoseConfig) -> Result<Self, PoseError> {
        match (cfg.model, &cfg.task_file) {
            (PoseModelChoice::Task, Some(task)) => Ok(Self::Task { task: resolve(task) }),
            _ => {
                let err = |e: &dyn std::fmt::Display| PoseError::ModelLoad {
                    what: "pose",
                    path: "config/models.toml".into(),
                    message: e.to_string(),
                };
                let catalog = ModelCatalog::load_default().map_err(|e| err(&e))?;
                Ok(Self::Bundled {
                    detector: catalog.path("pose_detection").map_err(|e| err(&e))?,
                    landmarks: catalog.path("pose_landmark_full").map_err(|e| err(&e))?,
                })
            }
        }
    }
}

/// The configured landmark model's `.tflite` bytes (what its calibration file is keyed by).
pub fn landmark_model_bytes(cfg: &PoseConfig) -> Result<Vec<u8>, PoseError> {
    let err = |path: &dyn std::fmt::Display, e: &dyn std::fmt::Display| PoseError::ModelLoad {
        what: "pose landmark",
        path: path.to_string(),
        message: e.to_string(),
    };
    match PoseModelFiles::from_config(cfg)? {
        PoseModelFiles::Bundled { landmarks, .. } => {
            std::fs::read(&landmarks).map_err(|e| err(&landmarks.display(), &e))
        }
        PoseModelFiles::Task { task } => mimic_vision::runtime::read_task_entry(&task, TASK_LANDMARKS)
            .map(|(_, bytes)| bytes)
            .map_err(|e| err(&task.display(), &e)),
    }
}

/// Wraps a runtime model as a pipeline model runner.
pub fn runner(mut model: Model) -> ModelRunner {
    Box::new(move |inputs: &[&[f32]]| model.run(inputs).map_err(|e| e.to_string()))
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
        let outs = model.run(inputs).map_err(|e| e.to_string())?;
        let mut full = vec![Vec::new(); full_count];
        for (slot, out) in slots.iter().zip(outs) {
            if let Some(s) = full.get_mut(*slot) {
                *s = out;
            }
        }
        Ok(full)
    })
}

/// Square input side of a loaded model (NHWC input 0).
fn input_side(model: &Model) -> Option<u32> {
    let shape = &model.inputs().first()?.shape;
    (shape.len() == 4 && shape[1] == shape[2] && shape[1] > 0).then(|| shape[1] as u32)
}

/// Loads (detector, landmark model, landmark input side).
pub(crate) fn load(cfg: &PoseConfig) -> Result<(ModelRunner, ModelRunner, u32), PoseError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let landmark_opts = RuntimeOptions {
        outputs: Some(LANDMARK_OUTPUTS_USED.to_vec()),
        precision: cfg.landmark_precision.for_mode(cfg.mode == crate::RunMode::Video),
        ..opts.clone()
    };
    let files = PoseModelFiles::from_config(cfg)?;
    let load_err = |what: &'static str, path: &std::path::Path, e: &dyn std::fmt::Display| PoseError::ModelLoad {
        what,
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let (detector, landmarks) = match &files {
        PoseModelFiles::Bundled { detector, landmarks } => (
            Model::load(detector, &opts).map_err(|e| load_err("pose detection", detector, &e))?,
            Model::load(landmarks, &landmark_opts).map_err(|e| load_err("pose landmark", landmarks, &e))?,
        ),
        PoseModelFiles::Task { task } => (
            Model::load_from_task(task, TASK_DETECTOR, &opts).map_err(|e| load_err("pose detection", task, &e))?,
            Model::load_from_task(task, TASK_LANDMARKS, &landmark_opts)
                .map_err(|e| load_err("pose landmark", task, &e))?,
        ),
    };
    if input_side(&detector) != Some(crate::pipeline::DETECTOR_INPUT.width) {
        return Err(PoseError::ModelLoad {
            what: "pose detection",
            path: detector.label().into(),
            message: format!("input {:?} is not 1x224x224x3", detector.inputs()),
        });
    }
    let side = input_side(&landmarks).ok_or_else(|| PoseError::ModelLoad {
        what: "pose landmark",
        path: landmarks.label().into(),
        message: format!("input {:?} is not a square NHWC image", landmarks.inputs()),
    })?;
    // A model with fewer outputs fails the selection when loading; check the kept ones arrived.
    if landmarks.output_indices() != LANDMARK_OUTPUTS_USED {
        return Err(PoseError::ModelLoad {
            what: "pose landmark",
            path: landmarks.label().into(),
            message: format!("outputs {:?}, expected {LANDMARK_OUTPUTS_USED:?}", landmarks.output_indices()),
        });
    }
    Ok((runner(detector), runner_in_full_order(landmarks, LANDMARK_OUTPUT_COUNT), side))
}
