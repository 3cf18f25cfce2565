//! Loading the configured models with `mimic_vision`'s runtime.

use mimic_vision::stage::{input_side, runner, ModelError, ModelFile, ModelRunner};
use mimic_vision::{Model, RuntimeOptions};

use crate::config::{HandModelChoice, HandsConfig};
use mimic_common::config::resolve_in_repo as resolve;

/// Inner model names of a `hand_landmarker.task` bundle.
pub const TASK_DETECTOR: &str = "hand_detector.tflite";
pub const TASK_LANDMARKS: &str = "hand_landmarks_detector.tflite";

/// The two models of the configured hand pipeline.
#[derive(Clone, Copy)]
enum Role {
    PalmDetection,
    HandLandmark,
}

impl Role {
    fn what(self) -> &'static str {
        match self {
            Role::PalmDetection => "palm detection",
            Role::HandLandmark => "hand landmark",
        }
    }
}

/// Where `role`'s configured model comes from: the user's `.task` bundle (and its inner model)
/// or the catalog's full or lite file.
fn model_file(cfg: &HandsConfig, role: Role) -> Result<ModelFile, ModelError> {
    match (cfg.model, &cfg.task_file) {
        (HandModelChoice::Task, Some(task)) => {
            let inner = match role {
                Role::PalmDetection => TASK_DETECTOR,
                Role::HandLandmark => TASK_LANDMARKS,
            };
            Ok(ModelFile::TaskEntry { task: resolve(task), inner })
        }
        (choice, _) => {
            let lite = choice == HandModelChoice::Lite;
            let name = match (role, lite) {
                (Role::PalmDetection, true) => "palm_detection_lite",
                (Role::PalmDetection, false) => "palm_detection_full",
                (Role::HandLandmark, true) => "hand_landmark_lite",
                (Role::HandLandmark, false) => "hand_landmark_full",
            };
            ModelFile::from_catalog(role.what(), name)
        }
    }
}

/// One session of `role`'s configured model.
fn load_model(cfg: &HandsConfig, role: Role, opts: &RuntimeOptions) -> Result<Model, ModelError> {
    model_file(cfg, role)?.load(role.what(), opts)
}

/// The configured hand landmark model's `.tflite` bytes (what its calibration file is keyed by).
pub fn landmark_model_bytes(cfg: &HandsConfig) -> Result<Vec<u8>, ModelError> {
    model_file(cfg, Role::HandLandmark)?.bytes(Role::HandLandmark.what())
}

fn unsuitable(what: &'static str, model: &Model, reason: String) -> ModelError {
    ModelError::Unsuitable { what, path: model.label().into(), reason }
}

/// Loads (palm detector, landmark model, landmark input side).
pub(crate) fn load(cfg: &HandsConfig) -> Result<(ModelRunner, ModelRunner, u32), ModelError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let palm = load_model(cfg, Role::PalmDetection, &opts)?;
    let landmarks = load_model(cfg, Role::HandLandmark, &landmark_options(cfg))?;
    if input_side(&palm) != Some(crate::pipeline::PALM_INPUT.width) {
        return Err(unsuitable("palm detection", &palm, format!("input {:?} is not 1x192x192x3", palm.inputs())));
    }
    let side = input_side(&landmarks).ok_or_else(|| {
        unsuitable("hand landmark", &landmarks, format!("input {:?} is not a square NHWC image", landmarks.inputs()))
    })?;
    if landmarks.outputs().len() < 4 {
        let reason = format!("{} outputs, expected 4", landmarks.outputs().len());
        return Err(unsuitable("hand landmark", &landmarks, reason));
    }
    Ok((runner(palm), runner(landmarks), side))
}

/// A second session of the configured landmark model (same file, same options) for the
/// landmark worker thread.
pub(crate) fn load_landmark(cfg: &HandsConfig) -> Result<ModelRunner, ModelError> {
    Ok(runner(load_model(cfg, Role::HandLandmark, &landmark_options(cfg))?))
}

fn landmark_options(cfg: &HandsConfig) -> RuntimeOptions {
    let precision = cfg.landmark_precision.for_mode(cfg.mode == crate::RunMode::Video);
    RuntimeOptions { intra_threads: cfg.intra_threads, precision, ..RuntimeOptions::default() }
}

/// Loads Holistic's `hand_recrop` model (catalog entry `hand_recrop`): 1x256x256x3 in.
pub(crate) fn load_recrop(cfg: &HandsConfig) -> Result<ModelRunner, ModelError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let file = ModelFile::from_catalog("hand re-crop", "hand_recrop")?;
    let model = file.load("hand re-crop", &opts)?;
    if input_side(&model) != Some(crate::from_pose::RECROP_INPUT.width) {
        let path = file.path().display().to_string();
        let reason = format!("input {:?} is not 1x256x256x3", model.inputs());
        return Err(ModelError::Unsuitable { what: "hand re-crop", path, reason });
    }
    Ok(runner(model))
}
