//! Running models with ONNX Runtime (ort, library loaded at run time).
//!
//! `.tflite` files are converted to ONNX in memory (cached on disk by sha256), `.onnx` files are
//! loaded as they are, `.task` bundles are opened and their inner `.tflite` converted. Tensors
//! are float32 NHWC, exactly as MediaPipe feeds and reads them.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;
use sha2::{Digest, Sha256};

use crate::catalog::{CatalogError, ModelCatalog};
use crate::convert::{self, ConvertError, CONVERTER_VERSION};
use crate::quantize::Calibration;
use mimic_common::cpu::Int8Weights;

const FETCH_HINT: &str =
    "run scripts/fetch-models.sh (or `mimic models fetch`) to put it in place, or point ORT_DYLIB_PATH / \
                          config/models.toml [runtime].ort_dylib at a libonnxruntime.so.1.31.x";

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("ONNX Runtime library not found at {path}: {hint}", hint = FETCH_HINT)]
    OrtMissing { path: PathBuf },
    #[error("cannot load ONNX Runtime from {path}: {message}; {hint}", hint = FETCH_HINT)]
    OrtLoad { path: PathBuf, message: String },
    #[error("ONNX Runtime is already loaded from {loaded}; cannot also load {requested} in the same process")]
    OrtConflict { loaded: PathBuf, requested: PathBuf },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("model file {path} not found (run scripts/fetch-models.sh for the MediaPipe models)")]
    ModelMissing { path: PathBuf },
    #[error(transparent)]
    Convert(#[from] ConvertError),
    #[error(transparent)]
    Catalog(#[from] CatalogError),
    #[error("{path}: {message}")]
    Task { path: PathBuf, message: String },
    #[error("{model}: unsupported model file type (expected .tflite, .onnx or .task)")]
    UnknownFormat { model: PathBuf },
    #[error("{model}: ONNX Runtime: {message}")]
    Session { model: String, message: String },
    #[error("{model}: expected {expected} input tensors, got {got}")]
    InputCount { model: String, expected: usize, got: usize },
    #[error("{model}: cannot select outputs {outputs:?}: {message}")]
    OutputSelection { model: String, outputs: Vec<usize>, message: String },
    #[error("{model}: input {name} needs {expected} floats (shape {shape:?}), got {got}")]
    InputLength { model: String, name: String, shape: Vec<i64>, expected: usize, got: usize },
    #[error("{model}: int8 needs activation ranges, and {path} does not exist: run `mimic models calibrate` (scripts/setup.sh does) or set the stage's landmark_precision = \"float32\"")]
    NotCalibrated { model: String, path: PathBuf },
    #[error("{path}: {message} (re-run `mimic models calibrate`)")]
    CalibrationInvalid { path: PathBuf, message: String },
    #[error("{model}: int8 quantisation: {source}")]
    Quantize { model: String, source: crate::quantize::QuantizeError },
}

pub use mimic_common::precision::{LandmarkPrecision, Precision};

/// Graph optimisation level (ONNX Runtime's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Optimization {
    Disable,
    Basic,
    Extended,
    Layout,
    /// Everything (ONNX Runtime's default).
    #[default]
    All,
}

impl Optimization {
    pub const ALL_LEVELS: [Optimization; 5] = [Self::Disable, Self::Basic, Self::Extended, Self::Layout, Self::All];

    fn level(self) -> GraphOptimizationLevel {
        match self {
            Self::Disable => GraphOptimizationLevel::Disable,
            Self::Basic => GraphOptimizationLevel::Level1,
            Self::Extended => GraphOptimizationLevel::Level2,
            Self::Layout => GraphOptimizationLevel::Level3,
            Self::All => GraphOptimizationLevel::All,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Disable => "disable",
            Self::Basic => "basic",
            Self::Extended => "extended",
            Self::Layout => "layout",
            Self::All => "all",
        }
    }
}

impl std::str::FromStr for Optimization {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL_LEVELS
            .into_iter()
            .find(|o| o.name() == s)
            .ok_or_else(|| format!("unknown optimisation level {s:?} (disable, basic, extended, layout, all)"))
    }
}

#[derive(Debug, Clone)]
pub struct RuntimeOptions {
    /// ONNX Runtime library. None: `$ORT_DYLIB_PATH`, else config/models.toml `[runtime].ort_dylib`.
    pub ort_dylib: Option<PathBuf>,
    /// Intra-op threads (0 lets ONNX Runtime choose: one per core).
    pub intra_threads: usize,
    /// Whether pool threads spin between operators (ONNX Runtime's default) instead of sleeping.
    /// Default off (on when MIMIC_ORT_SPIN is set): on a loaded 2-core machine spinning made
    /// 2 threads 3x slower than 1 (pose_detection 48-65 ms vs 14-18 ms median); on a quiet one
    /// it makes 2 threads faster. No effect with 1 thread.
    pub intra_spinning: bool,
    /// Where converted graphs are cached. None: config/models.toml `[runtime].cache_dir`
    /// (no caching when the config cannot be read).
    pub cache_dir: Option<PathBuf>,
    pub optimization: Optimization,
    /// Only these outputs (indices into the model's outputs, MediaPipe's order), the graph pruned
    /// to the nodes that compute them; None: every output. Pruned conversions are cached apart.
    pub outputs: Option<Vec<usize>>,
    /// float32, or int8 from the ranges in the calibration folder (TFLite models only).
    pub precision: Precision,
    /// Where `mimic models calibrate` wrote the ranges. None: config/models.toml
    /// `[runtime].calibration_dir`.
    pub calibration_dir: Option<PathBuf>,
    /// The integer range of int8 weights; the default is the one this CPU computes exactly
    /// ([`crate::cpu::Int8Arithmetic::weights`]).
    pub int8_weights: Int8Weights,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        Self {
            ort_dylib: None,
            intra_threads: 1,
            intra_spinning: std::env::var_os("MIMIC_ORT_SPIN").is_some(),
            cache_dir: None,
            optimization: Optimization::All,
            outputs: None,
            precision: Precision::Float32,
            calibration_dir: None,
            int8_weights: crate::cpu::host().int8.weights(),
        }
    }
}

/// Name and NHWC shape of a model input or output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Vec<i64>,
}

impl TensorInfo {
    /// Number of elements (unknown dims count as 1).
    pub fn len(&self) -> usize {
        self.shape.iter().map(|&d| d.max(1) as usize).product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

pub struct Model {
    session: Session,
    label: String,
    /// sha256 of the `.tflite`, when this ONNX Runtime session stands in for an int8 model while
    /// `mimic models calibrate` records its inputs.
    recording_for: Option<String>,
    inputs: Vec<TensorInfo>,
    outputs: Vec<TensorInfo>,
    /// Position of each output among the full model's outputs.
    output_indices: Vec<usize>,
}

static ORT_ENV: OnceLock<(PathBuf, ort::environment::Environment)> = OnceLock::new();

/// The ONNX Runtime library path these options resolve to.
pub fn resolve_ort_dylib(opts: &RuntimeOptions) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = &opts.ort_dylib {
        return Ok(p.clone());
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    Ok(ModelCatalog::load_default()?.ort_dylib())
}

fn resolve_cache_dir(opts: &RuntimeOptions) -> Option<PathBuf> {
    opts.cache_dir.clone().or_else(|| ModelCatalog::load_default().ok().map(|c| c.cache_dir()))
}

/// The calibration folder these options resolve to.
pub fn resolve_calibration_dir(opts: &RuntimeOptions) -> Result<PathBuf, RuntimeError> {
    match &opts.calibration_dir {
        Some(d) => Ok(d.clone()),
        None => Ok(ModelCatalog::load_default()?.calibration_dir()),
    }
}

/// Calibration file of a TFLite model: `<dir>/<sha256>.json`.
pub fn calibration_path(dir: &Path, tflite_sha256: &str) -> PathBuf {
    dir.join(format!("{tflite_sha256}.json"))
}

/// The activation ranges calibrated for a TFLite model, checked against it and the converter.
pub fn load_calibration(dir: &Path, tflite_sha256: &str, label: &str) -> Result<Calibration, RuntimeError> {
    let path = calibration_path(dir, tflite_sha256);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(RuntimeError::NotCalibrated { model: label.into(), path })
        }
        Err(source) => return Err(RuntimeError::Io { path, source }),
    };
    let invalid = |message: String| RuntimeError::CalibrationInvalid { path: path.clone(), message };
    let c: Calibration = serde_json::from_str(&text).map_err(|e| invalid(format!("not a calibration file: {e}")))?;
    if c.tflite_sha256 != tflite_sha256 {
        return Err(invalid(format!("made for model {}, not {tflite_sha256}", c.tflite_sha256)));
    }
    if c.converter_version != CONVERTER_VERSION {
        return Err(invalid(format!(
            "made with converter version {}, this is version {CONVERTER_VERSION}",
            c.converter_version
        )));
    }
    if let Some((tensor, _)) = c.ranges.iter().find(|(_, r)| r.elements == 0) {
        return Err(invalid(format!(
            "tensor {tensor} has no element count (written by an older version of the command)"
        )));
    }
    Ok(c)
}

/// Writes a calibration file (temp file + rename, so a reader never sees half of one).
pub fn save_calibration(dir: &Path, c: &Calibration) -> Result<PathBuf, RuntimeError> {
    let path = calibration_path(dir, &c.tflite_sha256);
    let io = |source| RuntimeError::Io { path: path.clone(), source };
    std::fs::create_dir_all(dir).map_err(io)?;
    let text = serde_json::to_string_pretty(c).expect("calibration serialises");
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).and_then(|_| std::fs::rename(&tmp, &path)).map_err(io)?;
    Ok(path)
}

/// How a graph is quantised: activation ranges and the weights' integer range.
#[derive(Debug, Clone, Copy)]
pub struct Int8Graph<'a> {
    pub calibration: &'a Calibration,
    pub weights: Int8Weights,
}

/// Identifies a quantised graph in cache file names: the first 12 hex digits of the sha256 of
/// the quantiser's version, the weights' range and the calibration's ranges (so neither
/// re-calibrating, another weight range nor a changed quantiser reuses an old graph; the
/// converter's own version is in the name already).
pub fn calibration_digest(q: Int8Graph<'_>) -> String {
    let mut key = crate::quantize::QUANTIZER_VERSION.to_le_bytes().to_vec();
    key.push(q.weights as u8);
    key.extend(serde_json::to_vec(&q.calibration.ranges).expect("ranges serialise"));
    sha256_hex(&key)[..12].to_string()
}

/// Loads ONNX Runtime once per process. The file is checked first: ort panics on a missing one.
pub fn environment(opts: &RuntimeOptions) -> Result<&'static ort::environment::Environment, RuntimeError> {
    let path = resolve_ort_dylib(opts)?;
    // ONNX Runtime allows one environment per process: serialise first use, so that two threads
    // loading models at once (tests, pose and hands side by side) never both create one.
    static ORT_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = ORT_INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((loaded, env)) = ORT_ENV.get() {
        if loaded != &path && std::fs::canonicalize(loaded).ok() != std::fs::canonicalize(&path).ok() {
            return Err(RuntimeError::OrtConflict { loaded: loaded.clone(), requested: path });
        }
        return Ok(env);
    }
    if !path.is_file() {
        return Err(RuntimeError::OrtMissing { path });
    }
    // A file that is not a shared library at all makes dlopen fail cleanly; one that is but lacks
    // OrtGetApiBase is reported by ort as MissingApi. Both map to OrtLoad.
    let builder =
        ort::init_from(&path).map_err(|e| RuntimeError::OrtLoad { path: path.clone(), message: e.to_string() })?;
    let env = builder
        .with_name("mimic")
        .build()
        .map_err(|e| RuntimeError::OrtLoad { path: path.clone(), message: e.to_string() })?;
    let _ = ORT_ENV.set((path, env));
    Ok(&ORT_ENV.get().expect("set above").1)
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Cache file for a TFLite model: keyed by its sha256 and the converter version, so a converter
/// fix never reuses a graph converted by an older one.
pub fn cache_path(dir: &Path, tflite_sha256: &str) -> PathBuf {
    cache_path_for_outputs(dir, tflite_sha256, None)
}

/// Cache file for the graph pruned to `outputs` (None: the full graph), e.g.
/// `<sha256>-c3-o0.1.3.4.onnx`.
pub fn cache_path_for_outputs(dir: &Path, tflite_sha256: &str, outputs: Option<&[usize]>) -> PathBuf {
    cache_path_for(dir, tflite_sha256, outputs, None)
}

/// Cache file for the graph pruned to `outputs` and, with a calibration digest, quantised:
/// `<sha256>-c4-o0.1.3.4-q<digest>.onnx`.
pub fn cache_path_for(dir: &Path, tflite_sha256: &str, outputs: Option<&[usize]>, quantized: Option<&str>) -> PathBuf {
    let selection = outputs
        .map_or_else(String::new, |o| format!("-o{}", o.iter().map(usize::to_string).collect::<Vec<_>>().join(".")));
    let quantized = quantized.map_or_else(String::new, |d| format!("-q{d}"));
    dir.join(format!("{tflite_sha256}-c{CONVERTER_VERSION}{selection}{quantized}.onnx"))
}

/// A selection as the graph gets it: sorted, without repeats (outputs keep the model's order).
fn normalised_selection(outputs: Option<&[usize]>) -> Option<Vec<usize>> {
    outputs.map(|o| {
        let mut o = o.to_vec();
        o.sort_unstable();
        o.dedup();
        o
    })
}

/// Prunes ONNX bytes to `outputs` (see [`convert::prune_to_outputs`]).
pub fn pruned_onnx(onnx_bytes: &[u8], label: &str, outputs: &[usize]) -> Result<Vec<u8>, RuntimeError> {
    let mut proto = crate::onnx::ModelProto::from_bytes(onnx_bytes)
        .map_err(|e| selection_error(label, outputs, format!("not an ONNX model: {e}")))?;
    prune(&mut proto, label, outputs)?;
    Ok(proto.to_bytes())
}

/// Prunes a graph to `outputs` in place, its failure named after the model and selection.
pub(crate) fn prune(proto: &mut crate::onnx::ModelProto, label: &str, outputs: &[usize]) -> Result<(), RuntimeError> {
    convert::prune_to_outputs(proto, outputs).map_err(|message| selection_error(label, outputs, message))
}

fn selection_error(label: &str, outputs: &[usize], message: String) -> RuntimeError {
    RuntimeError::OutputSelection { model: label.into(), outputs: outputs.to_vec(), message }
}

/// ONNX bytes for TFLite bytes, pruned to `outputs` (None: the full graph) and quantised as
/// `int8` says when given, from the cache when present.
pub fn converted_onnx(
    tflite: &[u8],
    label: &str,
    cache_dir: Option<&Path>,
    outputs: Option<&[usize]>,
    int8: Option<Int8Graph<'_>>,
) -> Result<Vec<u8>, RuntimeError> {
    converted_onnx_of(tflite, &sha256_hex(tflite), label, cache_dir, outputs, int8)
}

/// [`converted_onnx`] for a caller that has already hashed the TFLite bytes.
fn converted_onnx_of(
    tflite: &[u8],
    tflite_sha256: &str,
    label: &str,
    cache_dir: Option<&Path>,
    outputs: Option<&[usize]>,
    int8: Option<Int8Graph<'_>>,
) -> Result<Vec<u8>, RuntimeError> {
    let outputs = normalised_selection(outputs);
    let digest = int8.map(calibration_digest);
    let cached = cache_dir.map(|d| cache_path_for(d, tflite_sha256, outputs.as_deref(), digest.as_deref()));
    if let Some(p) = &cached {
        if let Ok(b) = std::fs::read(p) {
            tracing::debug!(model = label, cache = %p.display(), "using cached conversion");
            return Ok(b);
        }
    }
    let t0 = std::time::Instant::now();
    let mut proto = convert::convert_tflite(tflite, label)?;
    if let Some(o) = &outputs {
        prune(&mut proto, label, o)?;
    }
    if let Some(q) = int8 {
        let summary = crate::quantize::quantize(&mut proto, &q.calibration.ranges, q.weights)
            .map_err(|source| RuntimeError::Quantize { model: label.into(), source })?;
        tracing::debug!(model = label, ?summary, weights = q.weights.name(), "quantised to int8");
    }
    let bytes = proto.to_bytes();
    tracing::debug!(model = label, ms = t0.elapsed().as_secs_f64() * 1e3, "converted TFLite to ONNX");
    if let Some(p) = &cached {
        // Best effort: a read-only cache only costs a conversion next time. Written to a temp
        // file and renamed so a concurrent reader never sees half a model.
        if let Some(dir) = p.parent() {
            let _ = std::fs::create_dir_all(dir);
        }
        let tmp = p.with_extension(format!("tmp{}", std::process::id()));
        if std::fs::write(&tmp, &bytes).and_then(|_| std::fs::rename(&tmp, p)).is_err() {
            let _ = std::fs::remove_file(&tmp);
            tracing::warn!(cache = %p.display(), "could not write the conversion cache");
        } else {
            remove_stale_conversions(p);
            if digest.is_some() {
                remove_other_quantizations(p);
            }
        }
    }
    Ok(bytes)
}

/// Removes conversions of the same model made by other converter versions (any output
/// selection); other selections made by this version stay.
fn remove_stale_conversions(current: &Path) {
    let Some((sha, _)) = current.file_name().and_then(|n| n.to_str()).and_then(|n| n.split_once("-c")) else { return };
    let prefix = format!("{sha}-c");
    remove_cache_files(current, |n| {
        n.strip_prefix(&prefix)
            .is_some_and(|rest| rest.split(['-', '.']).next().unwrap_or("") != CONVERTER_VERSION.to_string())
    });
}

/// Removes graphs of the same model and selection quantised with other calibrations.
fn remove_other_quantizations(current: &Path) {
    let Some((stem, _)) = current.file_name().and_then(|n| n.to_str()).and_then(|n| n.rsplit_once("-q")) else {
        return;
    };
    remove_cache_files(current, |n| n.rsplit_once("-q").is_some_and(|(s, _)| s == stem));
}

/// Removes the `.onnx` files beside `current` (never `current` itself) whose names `stale` picks.
fn remove_cache_files(current: &Path, stale: impl Fn(&str) -> bool) {
    let (Some(dir), Some(name)) = (current.parent(), current.file_name()) else { return };
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let n = e.file_name();
        let Some(s) = n.to_str() else { continue };
        if n != name && s.ends_with(".onnx") && stale(s) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn read(path: &Path) -> Result<Vec<u8>, RuntimeError> {
    std::fs::read(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            RuntimeError::ModelMissing { path: path.to_path_buf() }
        } else {
            RuntimeError::Io { path: path.to_path_buf(), source }
        }
    })
}

/// Names of the files inside a `.task` bundle.
pub fn task_entries(task: &Path) -> Result<Vec<String>, RuntimeError> {
    let f = std::fs::File::open(task).map_err(|source| RuntimeError::Io { path: task.to_path_buf(), source })?;
    let zip = zip::ZipArchive::new(f)
        .map_err(|e| RuntimeError::Task { path: task.to_path_buf(), message: format!("not a zip bundle: {e}") })?;
    Ok(zip.file_names().map(str::to_string).collect())
}

/// Bytes of the inner model `inner` of a `.task` bundle: matched by file name, with or without
/// the `.tflite` extension and any folder inside the zip.
pub fn read_task_entry(task: &Path, inner: &str) -> Result<(String, Vec<u8>), RuntimeError> {
    let f = std::fs::File::open(task).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            RuntimeError::ModelMissing { path: task.to_path_buf() }
        } else {
            RuntimeError::Io { path: task.to_path_buf(), source }
        }
    })?;
    let mut zip = zip::ZipArchive::new(f)
        .map_err(|e| RuntimeError::Task { path: task.to_path_buf(), message: format!("not a zip bundle: {e}") })?;
    let names: Vec<String> = zip.file_names().map(str::to_string).collect();
    let base = |n: &str| n.rsplit('/').next().unwrap_or(n).to_string();
    let wanted = [inner.to_string(), format!("{inner}.tflite")];
    let found = names
        .iter()
        .find(|n| wanted.iter().any(|w| *n == w))
        .or_else(|| names.iter().find(|n| wanted.iter().any(|w| base(n) == *w)))
        .cloned()
        .ok_or_else(|| RuntimeError::Task {
            path: task.to_path_buf(),
            message: format!("no inner model `{inner}` (bundle holds: {})", names.join(", ")),
        })?;
    let mut entry = zip
        .by_name(&found)
        .map_err(|e| RuntimeError::Task { path: task.to_path_buf(), message: format!("{found}: {e}") })?;
    let mut bytes = Vec::with_capacity(entry.size() as usize);
    entry.read_to_end(&mut bytes).map_err(|source| RuntimeError::Io { path: task.join(&found), source })?;
    Ok((found, bytes))
}

/// The `.tflite` models inside a `.task` bundle.
pub fn task_models(task: &Path) -> Result<Vec<String>, RuntimeError> {
    Ok(task_entries(task)?.into_iter().filter(|n| n.ends_with(".tflite")).collect())
}

fn file_label(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

impl Model {
    /// Loads a `.tflite` (converted, cached) or `.onnx` model.
    pub fn load(path: &Path, opts: &RuntimeOptions) -> Result<Model, RuntimeError> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("tflite") => {
                let bytes = read(path)?;
                Self::from_tflite_bytes(&bytes, &file_label(path), opts)
            }
            Some("onnx") => {
                let bytes = read(path)?;
                Self::from_onnx_bytes(&bytes, &file_label(path), opts)
            }
            _ => Err(RuntimeError::UnknownFormat { model: path.to_path_buf() }),
        }
    }

    /// Loads the inner model `inner` (e.g. `pose_detector` or `hand_landmarks_detector.tflite`)
    /// of a MediaPipe `.task` bundle.
    pub fn load_from_task(task: &Path, inner: &str, opts: &RuntimeOptions) -> Result<Model, RuntimeError> {
        let (name, bytes) = read_task_entry(task, inner)?;
        Self::from_tflite_bytes(&bytes, &format!("{}:{name}", file_label(task)), opts)
    }

    pub fn from_tflite_bytes(bytes: &[u8], label: &str, opts: &RuntimeOptions) -> Result<Model, RuntimeError> {
        // Load the runtime first: a missing library is the more useful error.
        environment(opts)?;
        let sha = sha256_hex(bytes);
        let outputs = normalised_selection(opts.outputs.as_deref());
        // While `mimic models calibrate` records, the models meant to run in int8 run in float32
        // and report their inputs.
        let calibrating = opts.precision == Precision::Int8
            && crate::calibrate::register_model(&sha, label, bytes, outputs.as_deref());
        let calibration = match opts.precision {
            Precision::Int8 if !calibrating => Some(load_calibration(&resolve_calibration_dir(opts)?, &sha, label)?),
            _ => None,
        };
        let onnx = converted_onnx_of(
            bytes,
            &sha,
            label,
            resolve_cache_dir(opts).as_deref(),
            outputs.as_deref(),
            calibration.as_ref().map(|calibration| Int8Graph { calibration, weights: opts.int8_weights }),
        )?;
        let mut model = Self::session_from_onnx(&onnx, label, opts, outputs)?;
        model.recording_for = calibrating.then_some(sha);
        Ok(model)
    }

    /// An ONNX model (pruned to `opts.outputs` when set).
    pub fn from_onnx_bytes(bytes: &[u8], label: &str, opts: &RuntimeOptions) -> Result<Model, RuntimeError> {
        match normalised_selection(opts.outputs.as_deref()) {
            Some(o) => {
                environment(opts)?;
                let pruned = pruned_onnx(bytes, label, &o)?;
                Self::session_from_onnx(&pruned, label, opts, Some(o))
            }
            None => Self::session_from_onnx(bytes, label, opts, None),
        }
    }

    /// A session for ONNX bytes that are already pruned to `selection` (None: full graph).
    fn session_from_onnx(
        bytes: &[u8],
        label: &str,
        opts: &RuntimeOptions,
        selection: Option<Vec<usize>>,
    ) -> Result<Model, RuntimeError> {
        let env = environment(opts)?;
        let err = |e: &dyn std::fmt::Display| RuntimeError::Session { model: label.into(), message: e.to_string() };
        let session = Session::builder(env)
            .map_err(|e| err(&e))?
            .with_optimization_level(opts.optimization.level())
            .map_err(|e| err(&e))?
            .with_intra_threads(opts.intra_threads)
            .map_err(|e| err(&e))?
            // Pool threads that spin between operators burn the cores the other pipeline
            // processes need on a small machine, and lose their time slice when it is busy.
            .with_intra_op_spinning(opts.intra_spinning)
            .map_err(|e| err(&e))?
            .commit_from_memory(bytes)
            .map_err(|e| err(&e))?;
        let info = |o: &ort::value::Outlet| TensorInfo {
            name: o.name().to_string(),
            shape: o.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default(),
        };
        let inputs = session.inputs().iter().map(info).collect();
        let outputs: Vec<TensorInfo> = session.outputs().iter().map(info).collect();
        let output_indices = selection.unwrap_or_else(|| (0..outputs.len()).collect());
        if output_indices.len() != outputs.len() {
            return Err(selection_error(label, &output_indices, format!("the session has {} outputs", outputs.len())));
        }
        Ok(Model { session, label: label.into(), recording_for: None, inputs, outputs, output_indices })
    }

    pub fn inputs(&self) -> &[TensorInfo] {
        &self.inputs
    }
    pub fn outputs(&self) -> &[TensorInfo] {
        &self.outputs
    }
    pub fn label(&self) -> &str {
        &self.label
    }
    /// Position of each of [`Model::outputs`] among the full model's outputs (`0..n` unless
    /// the session was built for a selection).
    pub fn output_indices(&self) -> &[usize] {
        &self.output_indices
    }

    /// Runs the model: one float32 NHWC slice per input, in model input order; returns the
    /// outputs in model output order (MediaPipe's split order; only the selected ones for a
    /// session built with `RuntimeOptions::outputs`).
    pub fn run(&mut self, inputs: &[&[f32]]) -> Result<Vec<Vec<f32>>, RuntimeError> {
        if inputs.len() != self.inputs.len() {
            return Err(RuntimeError::InputCount {
                model: self.label.clone(),
                expected: self.inputs.len(),
                got: inputs.len(),
            });
        }
        let label = self.label.clone();
        let err = |e: ort::Error| RuntimeError::Session { model: label.clone(), message: e.to_string() };
        let mut values = Vec::with_capacity(inputs.len());
        for (info, data) in self.inputs.iter().zip(inputs) {
            if info.shape.iter().any(|&d| d < 0) || data.len() != info.len() {
                return Err(RuntimeError::InputLength {
                    model: self.label.clone(),
                    name: info.name.clone(),
                    shape: info.shape.clone(),
                    expected: info.len(),
                    got: data.len(),
                });
            }
            let t = TensorRef::from_array_view((info.shape.clone(), *data)).map_err(err)?;
            values.push((std::borrow::Cow::Borrowed(info.name.as_str()), ort::session::SessionInputValue::from(t)));
        }
        if let Some(sha) = &self.recording_for {
            crate::calibrate::record_input(sha, inputs[0]);
        }
        let outs = self.session.run(values).map_err(err)?;
        let mut result = Vec::with_capacity(self.outputs.len());
        for info in &self.outputs {
            let v = outs.get(&info.name).ok_or_else(|| RuntimeError::Session {
                model: label.clone(),
                message: format!("no output {}", info.name),
            })?;
            let (_, data) = v.try_extract_tensor::<f32>().map_err(err)?;
            result.push(data.to_vec());
        }
        Ok(result)
    }
}

/// Operator counts of the graph ONNX Runtime actually runs for `onnx` (after its graph
/// optimisations at `opts.optimization`), e.g. to see that a quantised graph became QLinearConv.
pub fn optimized_operator_counts(
    onnx: &[u8],
    label: &str,
    opts: &RuntimeOptions,
) -> Result<BTreeMap<String, usize>, RuntimeError> {
    let env = environment(opts)?;
    let err = |e: &dyn std::fmt::Display| RuntimeError::Session { model: label.into(), message: e.to_string() };
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = std::env::temp_dir().join(format!("mimic-optimized-{}-{n}.onnx", std::process::id()));
    let built = Session::builder(env)
        .map_err(|e| err(&e))?
        .with_optimization_level(opts.optimization.level())
        .map_err(|e| err(&e))?
        .with_optimized_model_path(&path)
        .map_err(|e| err(&e))?
        .commit_from_memory(onnx)
        .map_err(|e| err(&e));
    let bytes = built.and_then(|_| read(&path));
    let _ = std::fs::remove_file(&path);
    let bytes = bytes?;
    let proto = crate::onnx::ModelProto::from_bytes(&bytes).map_err(|e| err(&e))?;
    let mut counts = BTreeMap::new();
    for n in proto.graph.iter().flat_map(|g| &g.node) {
        *counts.entry(n.op_type.clone()).or_insert(0) += 1;
    }
    Ok(counts)
}

impl ModelCatalog {
    /// Loads a model named in config/models.toml: a `.tflite`/`.onnx` file, or a `.task` bundle
    /// whose entry names its inner model with `inner = "..."`.
    pub fn load_model(&self, name: &str, opts: &RuntimeOptions) -> Result<Model, RuntimeError> {
        let entry = self.entry(name)?;
        let path = self.path(name)?;
        let is_task = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("task"));
        match (&entry.inner, is_task) {
            (Some(inner), true) => Model::load_from_task(&path, inner, opts),
            (None, true) => Err(RuntimeError::Task {
                path,
                message: format!("config entry models.{name} needs `inner = \"<model>.tflite\"` for a .task bundle"),
            }),
            (_, false) => Model::load(&path, opts),
        }
    }
}
