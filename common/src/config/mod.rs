//! Configuration: TOML files under `config/`, one per concern, validated on load. Every error
//! names the file and the field, so a user can fix the file without reading code.

mod pipeline;

pub use pipeline::*;

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("config file {path}: {source}")]
    Parse { path: PathBuf, source: toml::de::Error },
    #[error("config file {path}: field `{field}`: {reason}")]
    Invalid { path: PathBuf, field: String, reason: String },
}

/// A field-level validation failure, before the file name is known.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { field: field.into(), reason: reason.into() }
    }
}

/// Implemented by every config type: checks the values serde could not.
pub trait Validate {
    fn validate(&self) -> Result<(), FieldError>;
}

/// Parses a TOML string (unknown fields are rejected by the types' `deny_unknown_fields`) and
/// validates it. `origin` names the source in errors.
pub fn parse_toml<T: DeserializeOwned + Validate>(text: &str, origin: &Path) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|source| ConfigError::Parse { path: origin.to_path_buf(), source })?;
    value.validate().map_err(|e| ConfigError::Invalid {
        path: origin.to_path_buf(),
        field: e.field,
        reason: e.reason,
    })?;
    Ok(value)
}

/// Reads, parses and validates a TOML config file.
pub fn load_toml<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
    parse_toml(&text, path)
}

/// Moves where the TOML files are read from (and only that: see [`repo_root`]).
pub const CONFIG_DIR_ENV: &str = "MIMIC_CONFIG_DIR";

/// The `config/` folder: `$MIMIC_CONFIG_DIR` if set, else `./config` when it exists, else the
/// one of the workspace this binary was built from.
pub fn config_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os(CONFIG_DIR_ENV) {
        return PathBuf::from(dir);
    }
    repo_root().join("config")
}

/// The repository root, against which the config files' relative paths resolve (models/,
/// recordings/, samples/): the current folder when it holds `config/` (a checkout), else the
/// workspace this binary was built from. `$MIMIC_CONFIG_DIR` does not move it, so a config
/// folder of one's own still finds the models the set-up fetched.
pub fn repo_root() -> PathBuf {
    if Path::new("config").is_dir() {
        return PathBuf::from(".");
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Where `config/models.toml` keeps the int8 models' calibration files when its
/// `[runtime].calibration_dir` is not set (read by the model runtime and the recorder).
pub const DEFAULT_CALIBRATION_DIR: &str = "models/calibration";

/// A path from a config file: absolute as given, relative against the repository root (so a
/// process finds the same file whatever its working directory).
pub fn resolve_in_repo(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        repo_root().join(path)
    }
}

/// Checks that `v` is finite, naming `field` otherwise.
pub fn finite(field: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("must be a finite number, got {v}")))
    }
}

/// The read-only `shared/` folder beside the repository (paper, references, golden data, dev
/// sets): `$MIMIC_SHARED_DIR` if set, else `<repo>/../shared`.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MIMIC_SHARED_DIR") {
        return PathBuf::from(dir);
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared")
}
