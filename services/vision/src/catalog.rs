//! `config/models.toml`: where the models and ONNX Runtime live, pinned by sha256.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mimic_common::config::{self, FieldError, Validate};
use serde::Deserialize;

/// The outputs of MediaPipe's pose landmark models (`pose_landmark_*.tflite`, a `.task`'s
/// `pose_landmarks_detector.tflite`) that the pose stage reads: landmarks, presence flag,
/// heatmap, world landmarks. Output 2, the segmentation mask, is never used and costs about half
/// of the model, so the pipeline's session is pruned to these (see `RuntimeOptions::outputs`).
pub const POSE_LANDMARK_PIPELINE_OUTPUTS: [usize; 4] = [0, 1, 3, 4];

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeSection {
    /// ONNX Runtime shared library, relative to the repository root unless absolute.
    pub ort_dylib: PathBuf,
    pub ort_sha256: Option<String>,
    /// Converted-graph cache folder.
    pub cache_dir: PathBuf,
    /// Activation ranges for int8 models (`mimic models calibrate`).
    #[serde(default = "default_calibration_dir")]
    pub calibration_dir: PathBuf,
}

fn default_calibration_dir() -> PathBuf {
    PathBuf::from(config::DEFAULT_CALIBRATION_DIR)
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    pub path: PathBuf,
    pub sha256: Option<String>,
    /// For `.task` bundles: the inner model's file name.
    pub inner: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelsConfig {
    pub runtime: RuntimeSection,
    #[serde(default)]
    pub wheels: BTreeMap<String, String>,
    #[serde(default)]
    pub models: BTreeMap<String, ModelEntry>,
}

fn check_sha(field: &str, v: &Option<String>) -> Result<(), FieldError> {
    match v {
        Some(s) if s.len() != 64 || !s.bytes().all(|b| b.is_ascii_hexdigit()) => {
            Err(FieldError::new(field, format!("must be 64 hex digits, got {s:?}")))
        }
        _ => Ok(()),
    }
}

impl Validate for ModelsConfig {
    fn validate(&self) -> Result<(), FieldError> {
        check_sha("runtime.ort_sha256", &self.runtime.ort_sha256)?;
        for (name, m) in &self.models {
            check_sha(&format!("models.{name}.sha256"), &m.sha256)?;
            if m.path.as_os_str().is_empty() {
                return Err(FieldError::new(format!("models.{name}.path"), "must not be empty"));
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error("no model named `{name}` in {file} (known: {known})")]
    UnknownModel { name: String, file: PathBuf, known: String },
}

/// The parsed `config/models.toml` with paths resolved against the repository root.
#[derive(Debug, Clone)]
pub struct ModelCatalog {
    pub config: ModelsConfig,
    pub file: PathBuf,
    pub root: PathBuf,
}

impl ModelCatalog {
    /// `config/models.toml` from [`config::config_dir`]; relative paths hang off its parent.
    pub fn load_default() -> Result<Self, CatalogError> {
        let file = config::config_dir().join("models.toml");
        let root = config::repo_root();
        Self::load(&file, &root)
    }

    pub fn load(file: &Path, root: &Path) -> Result<Self, CatalogError> {
        let config: ModelsConfig = config::load_toml(file)?;
        Ok(Self { config, file: file.to_path_buf(), root: root.to_path_buf() })
    }

    fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.root.join(p)
        }
    }

    pub fn entry(&self, name: &str) -> Result<&ModelEntry, CatalogError> {
        self.config.models.get(name).ok_or_else(|| CatalogError::UnknownModel {
            name: name.into(),
            file: self.file.clone(),
            known: self.config.models.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    }

    /// Absolute path of a named model (e.g. `pose_detection`).
    pub fn path(&self, name: &str) -> Result<PathBuf, CatalogError> {
        Ok(self.resolve(&self.entry(name)?.path))
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.config.models.keys().map(String::as_str)
    }

    pub fn ort_dylib(&self) -> PathBuf {
        self.resolve(&self.config.runtime.ort_dylib)
    }

    pub fn cache_dir(&self) -> PathBuf {
        self.resolve(&self.config.runtime.cache_dir)
    }

    pub fn calibration_dir(&self) -> PathBuf {
        self.resolve(&self.config.runtime.calibration_dir)
    }
}
