//! `config/pipeline.toml`: how the pipeline's processes find each other (iceoryx2 domain and
//! topic names), how deep their queues are, and the capture, recorder and launch settings.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use super::{config_dir, finite, load_toml, ConfigError, FieldError, Validate};

/// Environment variable that overrides `ipc.domain` (a command-line `--domain` overrides both).
pub const DOMAIN_ENV: &str = "MIMIC_DOMAIN";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    pub ipc: IpcConfig,
    pub topics: TopicsConfig,
    pub capture: CaptureConfig,
    pub recorder: RecorderConfig,
    pub launch: LaunchConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Prefix of every iceoryx2 resource (shared memory, service and node files): processes see
    /// each other only within one domain, so two pipelines or test runs never mix.
    pub domain: String,
    /// Most subscribers one topic may have (each costs shared memory on the frame topic).
    pub max_subscribers: usize,
    /// Queue depth of an ordinary subscriber of a landmark/angle/goal/state topic.
    pub sample_queue: usize,
    /// Queue depth of an ordinary frame subscriber (pose, hands): small, they want the newest.
    pub frame_queue: usize,
    /// Queue depth of the recorder on sample topics (it must not drop at pipeline rate).
    pub recorder_sample_queue: usize,
    /// Queue depth of the recorder on the frame topic.
    pub recorder_frame_queue: usize,
    /// Most wake-up latency, in microseconds, that idle CPUs may add while a pipeline process
    /// runs, requested from the kernel's PM QoS (`/dev/cpu_dma_latency`): 0 = idle CPUs poll
    /// instead of sleeping, so a blocked subscriber wakes at once (and, in a VM, its virtual
    /// CPU is not halted and rescheduled by the host); -1 = no request (the kernel's own idle
    /// policy). Needs write access to the device (root by default); without it the process
    /// logs that and runs with the kernel's policy.
    pub cpu_dma_latency_us: i32,
    /// Every frame through every stage, nothing dropped (offline work on a file): publishers
    /// wait while a subscriber's queue is full instead of dropping, so the source goes at the
    /// slowest stage's pace; pose and hands take frames in order; the hands stage sheds no
    /// frame; reconstruct waits for each frame's hands; the recorder keeps every image. A camera
    /// refuses it (it cannot wait). `--every-frame` sets it for one run.
    pub every_frame: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicsConfig {
    pub frames: String,
    pub pose: String,
    pub hands: String,
    pub angles: String,
    pub goals: String,
    pub robot_state: String,
    /// Stage life-cycle events (ready, end of stream, drained) the launcher waits on.
    pub control: String,
    /// What the bridge knows of each sample it imported from another host (`BridgeReceipt`).
    pub bridge: String,
}

impl TopicsConfig {
    pub fn all(&self) -> [(&'static str, &str); 8] {
        [
            ("frames", &self.frames),
            ("pose", &self.pose),
            ("hands", &self.hands),
            ("angles", &self.angles),
            ("goals", &self.goals),
            ("robot_state", &self.robot_state),
            ("control", &self.control),
            ("bridge", &self.bridge),
        ]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureConfig {
    /// Default source when none is given on the command line: `camera:N`, a video file, an
    /// image folder, a glob (`dir/*.jpg`) or a landmark JSON-lines file. Relative paths are
    /// resolved against the repository root.
    pub source: String,
    /// Frames per second to publish at; 0 = as fast as the stages take them for files
    /// (the camera always runs at its own rate).
    pub rate_fps: f64,
    /// How many times to play a finite source: 1 = once, 0 = forever.
    pub loop_count: u32,
    /// Camera resolution and frame rate requested from the device.
    pub camera_width: u32,
    pub camera_height: u32,
    pub camera_fps: u32,
    /// Largest frame a publisher is sized for, in bytes (larger sources are an error).
    pub max_frame_bytes: usize,
    /// After the last frame of a finite source, keep the publisher alive this long so that every
    /// subscriber can still take the queued samples.
    pub linger_after_end_ms: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageEncoding {
    /// foxglove.CompressedImage, lossy, small.
    Jpeg,
    /// foxglove.RawImage, lossless: replays bit-exactly.
    Raw,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// Folder of session recordings (relative to the repository root unless absolute).
    pub output_dir: String,
    pub image_encoding: ImageEncoding,
    /// JPEG quality 1..=100 when `image_encoding = "jpeg"`.
    pub jpeg_quality: u8,
    /// Uncompressed bytes per MCAP chunk before zstd.
    pub chunk_size_bytes: u64,
    /// Frames copied out of shared memory and waiting for the writer at most; beyond it frames
    /// are dropped and counted.
    pub frame_backlog: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchConfig {
    /// How long each started service may take to report ready.
    pub ready_timeout_ms: u64,
    /// After the source ended: how long the stages may take to drain before they are stopped anyway.
    pub drain_timeout_ms: u64,
    /// After SIGTERM: how long a service may take to exit before it is killed.
    pub stop_timeout_ms: u64,
}

fn check_topic(field: &str, name: &str) -> Result<(), FieldError> {
    if name.is_empty() || name.len() > 200 {
        return Err(FieldError::new(field, "must be 1..=200 characters"));
    }
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || "/_-.".contains(c)) {
        return Err(FieldError::new(field, format!("{name:?}: only ASCII letters, digits and / _ - . are allowed")));
    }
    Ok(())
}

/// Checks an iceoryx2 domain name (it becomes a file-name prefix).
pub fn check_domain(field: &str, domain: &str) -> Result<(), FieldError> {
    if domain.is_empty() || domain.len() > 32 {
        return Err(FieldError::new(field, format!("{domain:?}: must be 1..=32 characters")));
    }
    if !domain.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return Err(FieldError::new(field, format!("{domain:?}: only ASCII letters, digits, '_' and '-' are allowed")));
    }
    Ok(())
}

fn positive(field: &str, v: usize) -> Result<(), FieldError> {
    if v == 0 {
        Err(FieldError::new(field, "must be at least 1"))
    } else {
        Ok(())
    }
}

impl Validate for PipelineConfig {
    fn validate(&self) -> Result<(), FieldError> {
        check_domain("ipc.domain", &self.ipc.domain)?;
        positive("ipc.max_subscribers", self.ipc.max_subscribers)?;
        positive("ipc.sample_queue", self.ipc.sample_queue)?;
        positive("ipc.frame_queue", self.ipc.frame_queue)?;
        positive("ipc.recorder_sample_queue", self.ipc.recorder_sample_queue)?;
        positive("ipc.recorder_frame_queue", self.ipc.recorder_frame_queue)?;
        if !(-1..=1_000_000).contains(&self.ipc.cpu_dma_latency_us) {
            return Err(FieldError::new("ipc.cpu_dma_latency_us", "must be -1 (no request) or within 0..=1000000"));
        }
        if self.ipc.max_subscribers > 64 {
            return Err(FieldError::new("ipc.max_subscribers", "at most 64"));
        }
        for (field, queue) in [
            ("ipc.sample_queue", self.ipc.sample_queue),
            ("ipc.frame_queue", self.ipc.frame_queue),
            ("ipc.recorder_sample_queue", self.ipc.recorder_sample_queue),
            ("ipc.recorder_frame_queue", self.ipc.recorder_frame_queue),
        ] {
            if queue > 1024 {
                return Err(FieldError::new(field, "at most 1024"));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for (key, name) in self.topics.all() {
            let field = format!("topics.{key}");
            check_topic(&field, name)?;
            if !seen.insert(name) {
                return Err(FieldError::new(field, format!("{name:?} is used by another topic too")));
            }
        }
        if self.capture.source.trim().is_empty() {
            return Err(FieldError::new("capture.source", "must not be empty"));
        }
        finite("capture.rate_fps", self.capture.rate_fps)?;
        if self.capture.rate_fps < 0.0 || self.capture.rate_fps > 1000.0 {
            return Err(FieldError::new("capture.rate_fps", "must be within 0..=1000 (0 = as fast as possible)"));
        }
        if self.capture.camera_width == 0 || self.capture.camera_height == 0 || self.capture.camera_fps == 0 {
            return Err(FieldError::new("capture.camera_width", "camera width, height and fps must be positive"));
        }
        if self.capture.max_frame_bytes < 64 || self.capture.max_frame_bytes > 64 << 20 {
            return Err(FieldError::new("capture.max_frame_bytes", "must be within 64 B..=64 MiB"));
        }
        if self.recorder.output_dir.trim().is_empty() {
            return Err(FieldError::new("recorder.output_dir", "must not be empty"));
        }
        if !(1..=100).contains(&self.recorder.jpeg_quality) {
            return Err(FieldError::new("recorder.jpeg_quality", "must be within 1..=100"));
        }
        if self.recorder.chunk_size_bytes < 1024 {
            return Err(FieldError::new("recorder.chunk_size_bytes", "must be at least 1024"));
        }
        positive("recorder.frame_backlog", self.recorder.frame_backlog)?;
        for (field, v) in [
            ("launch.ready_timeout_ms", self.launch.ready_timeout_ms),
            ("launch.drain_timeout_ms", self.launch.drain_timeout_ms),
            ("launch.stop_timeout_ms", self.launch.stop_timeout_ms),
        ] {
            if v == 0 {
                return Err(FieldError::new(field, "must be positive"));
            }
        }
        Ok(())
    }
}

impl PipelineConfig {
    /// `config/pipeline.toml` of the repository.
    pub fn default_path() -> PathBuf {
        config_dir().join("pipeline.toml")
    }

    /// Loads `path` (or the default file), then applies `$MIMIC_DOMAIN` and `domain_override`
    /// (in that order: a flag beats the environment, which beats the file).
    pub fn load_with_overrides(path: Option<&Path>, domain_override: Option<&str>) -> Result<Self, ConfigError> {
        let path = path.map(Path::to_path_buf).unwrap_or_else(Self::default_path);
        let mut cfg: PipelineConfig = load_toml(&path)?;
        let env_domain = std::env::var(DOMAIN_ENV).ok().filter(|d| !d.is_empty());
        for (origin, domain) in [(DOMAIN_ENV, env_domain.as_deref()), ("--domain", domain_override)] {
            if let Some(d) = domain {
                check_domain(origin, d).map_err(|e| ConfigError::Invalid {
                    path: path.clone(),
                    field: e.field,
                    reason: e.reason,
                })?;
                cfg.ipc.domain = d.to_string();
            }
        }
        Ok(cfg)
    }

    /// A path from the config resolved against the repository root unless absolute.
    pub fn resolve(path: &str) -> PathBuf {
        super::resolve_in_repo(std::path::Path::new(path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::parse_toml;

    fn repo_file() -> String {
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/pipeline.toml")).unwrap()
    }

    #[test]
    fn repository_pipeline_config_is_valid() {
        let cfg: PipelineConfig = parse_toml(&repo_file(), Path::new("pipeline.toml")).unwrap();
        assert!(cfg.ipc.max_subscribers >= 4, "pose, hands, recorder and a spare need a frame slot each");
    }

    #[test]
    fn errors_name_the_field() {
        let bad = repo_file().replace("jpeg_quality = ", "jpeg_quality = 0 #");
        let err = parse_toml::<PipelineConfig>(&bad, Path::new("p.toml")).unwrap_err().to_string();
        assert!(err.contains("recorder.jpeg_quality"), "{err}");

        let dup = repo_file().replace("hands = \"mimic/hands\"", "hands = \"mimic/pose\"");
        let err = parse_toml::<PipelineConfig>(&dup, Path::new("p.toml")).unwrap_err().to_string();
        assert!(err.contains("topics.hands"), "{err}");

        let domain = repo_file().replace("domain = \"mimic\"", "domain = \"a b\"");
        let err = parse_toml::<PipelineConfig>(&domain, Path::new("p.toml")).unwrap_err().to_string();
        assert!(err.contains("ipc.domain"), "{err}");

        let latency = repo_file().replace("cpu_dma_latency_us = 0", "cpu_dma_latency_us = -2");
        let err = parse_toml::<PipelineConfig>(&latency, Path::new("p.toml")).unwrap_err().to_string();
        assert!(err.contains("ipc.cpu_dma_latency_us"), "{err}");
    }

    #[test]
    fn domain_flag_overrides_file() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("pipeline.toml");
        std::fs::write(&f, repo_file()).unwrap();
        let cfg = PipelineConfig::load_with_overrides(Some(&f), Some("test_42")).unwrap();
        assert_eq!(cfg.ipc.domain, "test_42");
        let err = PipelineConfig::load_with_overrides(Some(&f), Some("bad domain")).unwrap_err().to_string();
        assert!(err.contains("--domain"), "{err}");
    }
}
