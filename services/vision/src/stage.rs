//! What the pose and hands stages share around their own pipelines: static or video mode, the
//! seam between a pipeline and the model runtime ([`ModelRunner`]), the model files a stage
//! loads ([`ModelFile`]), and the errors of loading and running a model ([`ModelError`]) and
//! of decoding its outputs ([`DecodeError`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::runtime::{Model, RuntimeError, RuntimeOptions};
use crate::ssd::SsdError;
use crate::ModelCatalog;

/// Static-image mode detects every frame; video mode tracks from the previous frame's
/// landmarks and (pose) smooths them, like MediaPipe's `static_image_mode` False.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunMode {
    Static,
    Video,
}

/// Why a model run failed: the runtime's own error ([`RuntimeError`], boxed), or that of another
/// runner behind the same seam (a test replaying recorded tensors says why it refused an input).
pub type ModelRunError = Box<dyn std::error::Error + Send + Sync>;

/// Runs one model: float32 NHWC inputs, outputs in MediaPipe's (interpreter) order (an output
/// the pipeline never reads may be empty: the pose landmark session skips the segmentation
/// mask). The seam between a pipeline and the model runtime, so pipelines can be tested on
/// recorded tensors.
pub type ModelRunner = Box<dyn FnMut(&[&[f32]]) -> Result<Vec<Vec<f32>>, ModelRunError> + Send>;

/// Wraps a runtime model as a pipeline model runner.
pub fn runner(mut model: Model) -> ModelRunner {
    Box::new(move |inputs: &[&[f32]]| model.run(inputs).map_err(ModelRunError::from))
}

/// Square input side of a loaded model (NHWC input 0).
pub fn input_side(model: &Model) -> Option<u32> {
    let shape = &model.inputs().first()?.shape;
    (shape.len() == 4 && shape[1] == shape[2] && shape[1] > 0).then(|| shape[1] as u32)
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The runtime's error, boxed: it is large, and this error travels in every estimator's
    /// result.
    #[error("cannot load the {what} model from {path}: {source}")]
    Load { what: &'static str, path: String, source: Box<RuntimeError> },
    #[error("cannot load the {what} model from {path}: {source}")]
    Read { what: &'static str, path: String, source: std::io::Error },
    /// The file loads, but is not the model the pipeline expects (inputs, outputs).
    #[error("cannot load the {what} model from {path}: {reason}")]
    Unsuitable { what: &'static str, path: String, reason: String },
    #[error("{what} model failed: {source}")]
    Inference { what: &'static str, source: ModelRunError },
    #[error("{what} model failed: {got} outputs, expected {expected}")]
    Outputs { what: &'static str, got: usize, expected: usize },
    #[error("{what} model failed: model not loaded")]
    NotLoaded { what: &'static str },
}

/// Where one of a stage's models comes from: a model file of the catalog (`config/models.toml`)
/// or an inner model of a user's `.task` bundle.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelFile {
    File(PathBuf),
    TaskEntry { task: PathBuf, inner: &'static str },
}

impl ModelFile {
    /// The catalog's model `name`; `what` names the model in errors.
    pub fn from_catalog(what: &'static str, name: &str) -> Result<Self, ModelError> {
        let err = |e: RuntimeError| ModelError::Load { what, path: "config/models.toml".into(), source: Box::new(e) };
        let catalog = ModelCatalog::load_default().map_err(|e| err(e.into()))?;
        Ok(Self::File(catalog.path(name).map_err(|e| err(e.into()))?))
    }

    /// The file itself (the bundle for a task entry).
    pub fn path(&self) -> &Path {
        match self {
            Self::File(path) => path,
            Self::TaskEntry { task, .. } => task,
        }
    }

    fn load_error(&self, what: &'static str, source: RuntimeError) -> ModelError {
        ModelError::Load { what, path: self.path().display().to_string(), source: Box::new(source) }
    }

    /// Loads a session of the model.
    pub fn load(&self, what: &'static str, opts: &RuntimeOptions) -> Result<Model, ModelError> {
        match self {
            Self::File(path) => Model::load(path, opts),
            Self::TaskEntry { task, inner } => Model::load_from_task(task, inner, opts),
        }
        .map_err(|e| self.load_error(what, e))
    }

    /// The model's `.tflite` bytes (what an int8 model's calibration file is keyed by).
    pub fn bytes(&self, what: &'static str) -> Result<Vec<u8>, ModelError> {
        match self {
            Self::File(path) => std::fs::read(path).map_err(|source| ModelError::Read {
                what,
                path: path.display().to_string(),
                source,
            }),
            Self::TaskEntry { task, inner } => crate::runtime::read_task_entry(task, inner)
                .map(|(_, bytes)| bytes)
                .map_err(|e| self.load_error(what, e)),
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("{model} model output {index} has {len} values, expected {expected}")]
    OutputSize { model: &'static str, index: usize, len: usize, expected: usize },
    #[error(transparent)]
    Ssd(#[from] SsdError),
}

/// Checks that output `index` of the `model` model has `expected` values.
pub fn check_len(model: &'static str, index: usize, v: &[f32], expected: usize) -> Result<(), DecodeError> {
    if v.len() != expected {
        return Err(DecodeError::OutputSize { model, index, len: v.len(), expected });
    }
    Ok(())
}
