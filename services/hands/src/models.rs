//! Loading the configured models with `mimic_vision`'s runtime.

use mimic_vision::{Model, ModelCatalog, RuntimeOptions};

use crate::config::{HandModelChoice, HandsConfig};
use crate::estimator::{HandsError, ModelRunner};
use mimic_common::config::resolve_in_repo as resolve;

/// Inner model names of a `hand_landmarker.task` bundle.
pub const TASK_DETECTOR: &str = "hand_detector.tflite";
pub const TASK_LANDMARKS: &str = "hand_landmarks_detector.tflite";

pub fn runner(mut model: Model) -> ModelRunner {
    Box::new(move |inputs: &[&[f32]]| model.run(inputs).map_err(|e| e.to_string()))
}

fn input_side(model: &Model) -> Option<u32> {
    let shape = &model.inputs().first()?.shape;
    (shape.len() == 4 && shape[1] == shape[2] && shape[1] > 0).then(|| shape[1] as u32)
}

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

    /// A failure to find or load this role's model at `path`.
    fn load_error(self, path: &dyn std::fmt::Display, e: &dyn std::fmt::Display) -> HandsError {
        HandsError::ModelLoad { what: self.what(), path: path.to_string(), message: e.to_string() }
    }
}

/// Where `role`'s configured model comes from: the user's `.task` bundle (and its inner model)
/// or the catalog's full or lite file.
enum ModelSource {
    Task { task: std::path::PathBuf, inner: &'static str },
    File(std::path::PathBuf),
}

fn model_source(cfg: &HandsConfig, role: Role) -> Result<ModelSource, HandsError> {
    match (cfg.model, &cfg.task_file) {
        (HandModelChoice::Task, Some(task)) => {
            let inner = match role {
                Role::PalmDetection => TASK_DETECTOR,
                Role::HandLandmark => TASK_LANDMARKS,
            };
            Ok(ModelSource::Task { task: resolve(task), inner })
        }
        (choice, _) => {
            let lite = choice == HandModelChoice::Lite;
            let name = match (role, lite) {
                (Role::PalmDetection, true) => "palm_detection_lite",
                (Role::PalmDetection, false) => "palm_detection_full",
                (Role::HandLandmark, true) => "hand_landmark_lite",
                (Role::HandLandmark, false) => "hand_landmark_full",
            };
            let err = |e: &dyn std::fmt::Display| role.load_error(&"config/models.toml", e);
            let catalog = ModelCatalog::load_default().map_err(|e| err(&e))?;
            Ok(ModelSource::File(catalog.path(name).map_err(|e| err(&e))?))
        }
    }
}

/// One session of `role`'s configured model.
fn load_model(cfg: &HandsConfig, role: Role, opts: &RuntimeOptions) -> Result<Model, HandsError> {
    match model_source(cfg, role)? {
        ModelSource::Task { task, inner } => {
            Model::load_from_task(&task, inner, opts).map_err(|e| role.load_error(&task.display(), &e))
        }
        ModelSource::File(path) => Model::load(&path, opts).map_err(|e| role.load_error(&path.display(), &e)),
    }
}

/// The configured hand landmark model's `.tflite` bytes (what its calibration file is keyed by).
pub fn landmark_model_bytes(cfg: &HandsConfig) -> Result<Vec<u8>, HandsError> {
    let role = Role::HandLandmark;
    match model_source(cfg, role)? {
        ModelSource::Task { task, inner } => mimic_vision::runtime::read_task_entry(&task, inner)
            .map(|(_, bytes)| bytes)
            .map_err(|e| role.load_error(&task.display(), &e)),
        ModelSource::File(path) => std::fs::read(&path).map_err(|e| role.load_error(&path.display(), &e)),
    }
}

/// Loads (palm detector, landmark model, landmark input side).
pub(crate) fn load(cfg: &HandsConfig) -> Result<(ModelRunner, ModelRunner, u32), HandsError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let palm = load_model(cfg, Role::PalmDetection, &opts)?;
    let landmarks = load_model(cfg, Role::HandLandmark, &landmark_options(cfg))?;
    if input_side(&palm) != Some(crate::pipeline::PALM_INPUT.width) {
        return Err(HandsError::ModelLoad {
            what: "palm detection",
            path: palm.label().into(),
            message: format!("input {:?} is not 1x192x192x3", palm.inputs()),
        });
    }
    let side = input_side(&landmarks).ok_or_else(|| HandsError::ModelLoad {
        what: "hand landmark",
        path: landmarks.label().into(),
        message: format!("input {:?} is not a square NHWC image", landmarks.inputs()),
    })?;
    if landmarks.outputs().len() < 4 {
        return Err(HandsError::ModelLoad {
            what: "hand landmark",
            path: landmarks.label().into(),
            message: format!("{} outputs, expected 4", landmarks.outputs().len()),
        });
    }
    Ok((runner(palm), runner(landmarks), side))
}

/// A second session of the configured landmark model (same file, same options) for the
/// landmark worker thread.
pub(crate) fn load_landmark(cfg: &HandsConfig) -> Result<ModelRunner, HandsError> {
    Ok(runner(load_model(cfg, Role::HandLandmark, &landmark_options(cfg))?))
}

fn landmark_options(cfg: &HandsConfig) -> RuntimeOptions {
    let precision = cfg.landmark_precision.for_mode(cfg.mode == crate::RunMode::Video);
    RuntimeOptions { intra_threads: cfg.intra_threads, precision, ..RuntimeOptions::default() }
}

/// Loads Holistic's `hand_recrop` model (catalog entry `hand_recrop`): 1x256x256x3 in.
pub(crate) fn load_recrop(cfg: &HandsConfig) -> Result<ModelRunner, HandsError> {
    let opts = RuntimeOptions { intra_threads: cfg.intra_threads, ..RuntimeOptions::default() };
    let err = |path: &dyn std::fmt::Display, message: String| HandsError::ModelLoad {
        what: "hand re-crop",
        path: path.to_string(),
        message,
    };
    let catalog = ModelCatalog::load_default().map_err(|e| err(&"config/models.toml", e.to_string()))?;
    let path = catalog.path("hand_recrop").map_err(|e| err(&"config/models.toml", e.to_string()))?;
    let model = Model::load(&path, &opts).map_err(|e| err(&path.display(), e.to_string()))?;
    if input_side(&model) != Some(crate::from_pose::RECROP_INPUT.width) {
        return Err(err(&path.display(), format!("input {:?} is not 1x256x256x3", model.inputs())));
    }
    Ok(runner(model))
}
