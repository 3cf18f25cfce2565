//! The paper's experiment as a library: reconstruct both arms of every image of a dataset and
//! compare with the dataset's reference angles (true-joint angles and the paper's table).
//!
//! Works on any dataset laid out like `shared/data/dev` (a JSON-lines manifest, see
//! [`manifest`]), with landmarks from a JSON-lines file (MediaPipe's reference runner or
//! `mimic landmarks`) or from our own inference, supplied by the caller as an observer.

pub mod ablation;
pub mod command;
pub mod cross_validate;
pub mod evaluate;
pub mod filtered;
pub mod manifest;
pub mod metrics;
pub mod plots;
pub mod report;
pub mod strided;
pub mod summary;
pub mod variant;

use indicatif::{ProgressBar, ProgressStyle};
use mimic_common::landmarks_jsonl::{read_records, LandmarkRecord};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use evaluate::{evaluate, ArmOutcome, Observation, Reconstructor, Reference, Run};
pub use manifest::{read_manifest, ManifestRecord};
pub use summary::Summary;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{path}:{line}: {field}: {reason}")]
    Manifest { path: String, line: usize, field: String, reason: String },
    #[error("cannot access {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error(transparent)]
    Landmarks(#[from] mimic_common::landmarks_jsonl::JsonlError),
    #[error("{path}: two landmark records for source {source_name:?}")]
    DuplicateLandmarks { path: String, source_name: String },
    #[error("drawing figures: {0}")]
    Plot(String),
    /// Options that do not go together, or do not fit the data.
    #[error("{0}")]
    Usage(String),
    /// No person was observed in any record: nothing to evaluate (why, and what to check).
    #[error("{0}")]
    NothingObserved(String),
    #[error(transparent)]
    Config(#[from] mimic_common::config::ConfigError),
}

/// Landmark records keyed by `source`, for joining with the manifest's `image`.
pub struct LandmarkFile {
    path: String,
    by_source: HashMap<String, LandmarkRecord>,
    /// The sources that name a file on disk (as given, or beside the landmark file), by that
    /// file's canonical path: `mimic landmarks` writes its inputs as given on its command line,
    /// e.g. absolute paths, which the manifest's relative `image` does not match as text.
    by_file: HashMap<PathBuf, String>,
}

impl LandmarkFile {
    pub fn read(path: &Path) -> Result<Self, EvalError> {
        let p = path.display().to_string();
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut by_source = HashMap::new();
        let mut by_file = HashMap::new();
        for rec in read_records(path)? {
            let source = rec.source.clone();
            if let Some(file) = [PathBuf::from(&source), dir.join(&source)].iter().find_map(|f| f.canonicalize().ok()) {
                by_file.entry(file).or_insert_with(|| source.clone());
            }
            if by_source.insert(source.clone(), rec).is_some() {
                return Err(EvalError::DuplicateLandmarks { path: p, source_name: source });
            }
        }
        Ok(Self { path: p, by_source, by_file })
    }

    /// [`LandmarkFile::observe`], and where no record's `source` is the manifest's `image`, the
    /// record whose source names the same file as `image_path` (the image on disk).
    pub fn observe_at(&self, rec: &ManifestRecord, image_path: &Path) -> Observation {
        if !self.by_source.contains_key(&rec.image) {
            if let Some(source) = image_path.canonicalize().ok().and_then(|f| self.by_file.get(&f)) {
                return self.observe_source(source);
            }
        }
        self.observe(rec)
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    /// The observation for one manifest record: a miss (with its reason) when the record is
    /// absent, failed, or holds no person.
    pub fn observe(&self, rec: &ManifestRecord) -> Observation {
        self.observe_source(&rec.image)
    }

    fn observe_source(&self, source: &str) -> Observation {
        let Some(lm) = self.by_source.get(source) else {
            return Observation::Miss {
                reason: "no landmark record for this image (a record's `source` must be the manifest's `image` \
                         or name the same file)"
                    .into(),
            };
        };
        if let Some(err) = &lm.error {
            return Observation::Miss { reason: format!("landmark record has an error: {err}") };
        }
        // Shapes were validated when the file was read.
        match (lm.pose_landmarks(), lm.hand_landmarks()) {
            (Ok(pose), Ok(hands)) => Observation::from_samples(pose, hands),
            (Err((f, r)), _) | (_, Err((f, r))) => Observation::Miss { reason: format!("{f}: {r}") },
        }
    }
}

/// What to evaluate and where to write it.
pub struct EvalJob<'a> {
    /// Shown in the report: the manifest file(s).
    pub manifest_label: String,
    /// Shown in the report (e.g. the landmark file, or "our inference").
    pub landmarks_label: String,
    pub method_name: String,
    pub method: &'a dyn Reconstructor,
    pub out_dir: PathBuf,
    /// TTF for the figures' text.
    pub font: PathBuf,
}

/// What a finished evaluation wrote.
pub struct EvalOutput {
    pub summary: Summary,
    pub outcomes: Vec<ArmOutcome>,
    pub results_json: PathBuf,
    pub report_md: PathBuf,
    pub figures: Vec<PathBuf>,
    /// Set when the figures could not be drawn (the JSON and report are written regardless).
    pub figure_error: Option<EvalError>,
}

pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), EvalError> {
    std::fs::write(path, text).map_err(|source| EvalError::Io { path: path.display().to_string(), source })
}

/// Runs the evaluation of `manifest` with its observations (`observations[i]` for `manifest[i]`)
/// and writes results.json, report.md and the figures to the job's folder.
pub fn run(
    job: &EvalJob<'_>,
    manifest: &[ManifestRecord],
    observations: &[Observation],
) -> Result<EvalOutput, EvalError> {
    let outcomes = evaluate(manifest, observations, job.method);
    write_outcomes(job, outcomes)
}

/// Writes results.json, report.md and the figures of evaluated outcomes to the job's folder.
pub fn write_outcomes(job: &EvalJob<'_>, outcomes: Vec<ArmOutcome>) -> Result<EvalOutput, EvalError> {
    std::fs::create_dir_all(&job.out_dir)
        .map_err(|source| EvalError::Io { path: job.out_dir.display().to_string(), source })?;
    let summary = Summary::new(&job.method_name, &job.manifest_label, &job.landmarks_label, &outcomes);
    let (figures, figure_error) = match plots::write_figures(&summary, &job.out_dir, &job.font) {
        Ok(names) => (names, None),
        Err(e) => (Vec::new(), Some(e)),
    };
    let results_json = job.out_dir.join("results.json");
    let json = serde_json::to_string_pretty(&summary.to_json(&outcomes)).expect("JSON values always serialise");
    write_file(&results_json, &json)?;
    let report_md = job.out_dir.join("report.md");
    write_file(&report_md, &report::markdown(&summary, &figures))?;
    Ok(EvalOutput {
        summary,
        outcomes,
        results_json,
        report_md,
        figures: figures.iter().map(|f| job.out_dir.join(f)).collect(),
        figure_error,
    })
}

/// The reconstruction of `mimic_reconstruct` with fixed options, as a [`Reconstructor`].
pub struct ReconstructMethod(pub mimic_reconstruct::ReconstructOptions);

impl Reconstructor for ReconstructMethod {
    fn reconstruct(
        &self,
        pose: &mimic_common::PoseLandmarks,
        hands: &mimic_common::HandLandmarks,
    ) -> mimic_common::ArmAngles {
        mimic_reconstruct::reconstruct(pose, Some(hands), &self.0)
    }
}

/// Perception's output for every record of `manifest` (in order), whose images lie relative to
/// `dir` (the manifest's folder), with a progress bar: inference runs once even when several
/// methods are evaluated on it.
pub fn observe_all(
    dir: &Path,
    manifest: &[ManifestRecord],
    mut observe: impl FnMut(&ManifestRecord, &Path) -> Observation,
    show_progress: bool,
) -> Vec<Observation> {
    let progress = if show_progress { ProgressBar::new(manifest.len() as u64) } else { ProgressBar::hidden() };
    progress.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} images observed, {elapsed} ({eta} left) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut out = Vec::with_capacity(manifest.len());
    for rec in manifest {
        progress.set_message(rec.image.clone());
        out.push(observe(rec, &dir.join(&rec.image)));
        progress.inc(1);
    }
    progress.finish_and_clear();
    out
}
