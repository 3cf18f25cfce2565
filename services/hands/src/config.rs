//! `config/hands.toml`.

use mimic_common::config::{load_toml, ConfigError, FieldError, Validate};
use mimic_vision::image_ops::FlipAverage;
use mimic_vision::LandmarkPrecision;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::{Path, PathBuf};

/// Static-image mode detects palms every frame; video mode tracks hands from the previous
/// frame's landmarks (MediaPipe's `static_image_mode` False). The same type as the pose stage's.
pub use mimic_vision::stage::RunMode;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandModelChoice {
    /// `palm_detection_full` + `hand_landmark_full` (legacy `model_complexity=1`, the paper's).
    Full,
    /// `palm_detection_lite` + `hand_landmark_lite` (`model_complexity=0`).
    Lite,
    /// A user's `hand_landmarker.task` (`task_file`), run with the legacy pipeline.
    Task,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandsConfig {
    pub mode: RunMode,
    pub model: HandModelChoice,
    /// The `.task` file when `model = "task"` (relative paths: to the repository root).
    pub task_file: Option<PathBuf>,
    /// `max_num_hands`: palms kept per detection; in video mode palm detection runs while fewer
    /// hands than this are tracked.
    pub max_num_hands: usize,
    pub min_detection_confidence: f32,
    /// Hand presence threshold (`min_tracking_confidence`), in both modes.
    pub min_tracking_confidence: f32,
    pub intra_threads: usize,
    /// Threads running the landmark model over a frame's hand ROIs: 1 one after the other on
    /// the stage's thread; 2 a persistent worker thread with its own session of the model takes
    /// every second ROI (same hands, bit for bit; lower latency, not less CPU, and only with a
    /// free core: on two cores the pose stage runs beside the hands, see config/hands.toml);
    /// `"auto"` (default) picks by the CPUs this process may use ([`LandmarkWorkers::resolve`]).
    pub landmark_workers: LandmarkWorkers,
    /// Hands from the pose (MediaPipe Holistic's hand path) for arms the palm path missed.
    pub from_pose: FromPoseConfig,
    /// The landmark model also on the mirror image of each hand crop, the two averaged
    /// ([`FlipAverage`]); `off` (the default here) is MediaPipe's graph.
    pub flip_average: FlipAverage,
    /// The hand landmark model's arithmetic by mode (its worker's too): float32 (MediaPipe's, the
    /// default), int8 from calibrated ranges (`mimic models calibrate`), or `auto` (chosen from
    /// the CPU, see [`LandmarkPrecision::Auto`]; config/hands.toml ships it). Palm detection and
    /// re-crop stay float32.
    pub landmark_precision: LandmarkPrecision,
    /// The hands service, live: the largest stride at which it may run its models when it cannot
    /// keep up with the camera (every n-th frame; reconstruct carries the hands forward between),
    /// see [`crate::frame_budget`]. 1 (the default: MediaPipe's graph) never sheds a frame.
    pub max_frame_stride: u32,
}

/// `landmark_workers`: `"auto"` or a fixed count (1 or 2, checked by validation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandmarkWorkers {
    Auto,
    Fixed(usize),
}

impl LandmarkWorkers {
    /// The worker count for this machine: a fixed count as given; `Auto` by
    /// [`landmark_workers_for_cpus`] of [`available_cpus`].
    pub fn resolve(self) -> usize {
        match self {
            Self::Auto => landmark_workers_for_cpus(available_cpus()),
            Self::Fixed(n) => n,
        }
    }
}

/// `landmark_workers = "auto"`: 2 with at least 4 CPUs, else 1. The pose stage runs beside the
/// hands on the same frames, so a second landmark thread only helps when a core is left for it:
/// on 2 cores it took the pose's core (60 fps pipeline 2-8% fewer goals), while with a free core
/// it cuts a two-hand frame from 17.2 to 11.7 ms p50, which 60 fps needs (hands is the slowest
/// stage at ~17 ms with one thread).
pub fn landmark_workers_for_cpus(cpus: usize) -> usize {
    if cpus >= 4 {
        2
    } else {
        1
    }
}

/// CPUs this process may run on (`available_parallelism`: honours cgroup quotas and the
/// affinity mask); 1 when it cannot tell.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

impl Serialize for LandmarkWorkers {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Auto => s.serialize_str("auto"),
            Self::Fixed(n) => s.serialize_u64(*n as u64),
        }
    }
}

/// An integer (its range is checked by validation) or the string `"auto"`; the errors name the
/// field, since serde's own would not.
impl<'de> Deserialize<'de> for LandmarkWorkers {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = LandmarkWorkers;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("1, 2 or \"auto\" for landmark_workers")
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Ok(LandmarkWorkers::Fixed(usize::try_from(v).unwrap_or(usize::MAX)))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
                u64::try_from(v)
                    .map_err(|_| E::custom(format!("landmark_workers: must be 1, 2 or \"auto\", got {v}")))
                    .and_then(|v| self.visit_u64(v))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
                if v == "auto" {
                    Ok(LandmarkWorkers::Auto)
                } else {
                    Err(E::custom(format!("landmark_workers: must be 1, 2 or \"auto\", got {v:?}")))
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// `[from_pose]` of `config/hands.toml`: MediaPipe Holistic's hand ROI from the pose's wrist,
/// pinky and index landmarks, refined by `hand_recrop`, for a side no palm-path hand covers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FromPoseConfig {
    /// Off: the palm path alone (MediaPipe's legacy Hands exactly).
    pub enabled: bool,
    /// Also in the hands service's video mode. Off by default: on the dev sequence it gave no
    /// accuracy (video mean 15.98 -> 16.01, 16.30 with sign tracking) while costing the stage
    /// about 5 ms CPU per frame and up to `max_pose_wait_ms` of waiting for the pose, which the
    /// 60 fps pipeline cannot afford. Static mode (images, `mimic eval`) uses `enabled` alone.
    pub in_video: bool,
    /// Hands service, video mode: how long a hands frame waits for the same frame's pose before
    /// it is published without hands from the pose (the pose runs in parallel on the same frames).
    pub max_pose_wait_ms: u64,
}

impl Default for FromPoseConfig {
    fn default() -> Self {
        Self { enabled: true, in_video: false, max_pose_wait_ms: 20 }
    }
}

impl Default for HandsConfig {
    fn default() -> Self {
        Self {
            mode: RunMode::Video,
            model: HandModelChoice::Full,
            task_file: None,
            max_num_hands: 2,
            min_detection_confidence: 0.5,
            min_tracking_confidence: 0.5,
            intra_threads: 1,
            landmark_workers: LandmarkWorkers::Auto,
            from_pose: FromPoseConfig::default(),
            flip_average: FlipAverage::Off,
            landmark_precision: LandmarkPrecision::Float32,
            max_frame_stride: 1,
        }
    }
}

fn unit_interval(field: &str, v: f32) -> Result<(), FieldError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(FieldError::new(field, format!("must be within [0, 1], got {v}")))
    }
}

impl Validate for HandsConfig {
    fn validate(&self) -> Result<(), FieldError> {
        unit_interval("min_detection_confidence", self.min_detection_confidence)?;
        unit_interval("min_tracking_confidence", self.min_tracking_confidence)?;
        if self.model == HandModelChoice::Task && self.task_file.is_none() {
            return Err(FieldError::new("task_file", "required when model = \"task\""));
        }
        if self.max_num_hands == 0 {
            return Err(FieldError::new("max_num_hands", "must be at least 1"));
        }
        if self.intra_threads == 0 {
            return Err(FieldError::new("intra_threads", "must be at least 1"));
        }
        // Beyond 8 frames (a quarter second at 30 fps) carried hands no longer follow the hand.
        if !(1..=8).contains(&self.max_frame_stride) {
            return Err(FieldError::new(
                "max_frame_stride",
                format!("must be within 1..=8 (1: every frame), got {}", self.max_frame_stride),
            ));
        }
        // A frame has at most max_num_hands (2) palm/tracked ROIs plus rare extras: a third
        // thread would only wait.
        if let LandmarkWorkers::Fixed(n) = self.landmark_workers {
            if !(1..=2).contains(&n) {
                return Err(FieldError::new(
                    "landmark_workers",
                    format!("must be 1 (sequential), 2 (second ROI on a worker thread) or \"auto\", got {n}"),
                ));
            }
        }
        // A pose frame comes at most one frame period (33 ms at 30 fps) plus the pose stage's
        // latency after the hands frame; waiting longer than a second only stalls the stream.
        if self.from_pose.max_pose_wait_ms > 1000 {
            return Err(FieldError::new(
                "from_pose.max_pose_wait_ms",
                format!("must be at most 1000, got {}", self.from_pose.max_pose_wait_ms),
            ));
        }
        Ok(())
    }
}

impl HandsConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }
    /// Whether the hands service follows the pose for hands from the pose in its `mode`.
    pub fn hands_from_pose_in_service(&self) -> bool {
        self.from_pose.enabled && (self.mode == RunMode::Static || self.from_pose.in_video)
    }
    /// `config/hands.toml` of this checkout.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&mimic_common::config::config_dir().join("hands.toml"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    #[test]
    fn repository_config_parses_and_validates() {
        let cfg = HandsConfig::load(&mimic_common::config::config_dir().join("hands.toml"))
            .expect("config/hands.toml is valid");
        assert!(cfg.max_num_hands >= 1);
    }

    #[test]
    fn landmark_precision_parses_and_a_bad_value_names_the_field() {
        for (text, want) in [
            ("landmark_precision = \"int8\"", LandmarkPrecision::Int8),
            ("landmark_precision = \"int8_in_video\"", LandmarkPrecision::Int8InVideo),
            ("landmark_precision = \"float32\"", LandmarkPrecision::Float32),
            ("landmark_precision = \"auto\"", LandmarkPrecision::Auto),
            ("", LandmarkPrecision::Float32),
        ] {
            assert_eq!(parse_toml::<HandsConfig>(text, Path::new("hands.toml")).unwrap().landmark_precision, want);
        }
        let e = parse_toml::<HandsConfig>("landmark_precision = \"int16\"", Path::new("hands.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("landmark_precision") && e.contains("int8_in_video"), "{e}");
        // Static mode (images, `mimic eval`) keeps float32 under int8_in_video.
        assert_eq!(LandmarkPrecision::Int8InVideo.for_mode(false), mimic_vision::Precision::Float32);
        assert_eq!(LandmarkPrecision::Int8InVideo.for_mode(true), mimic_vision::Precision::Int8);
        assert_eq!(LandmarkPrecision::Int8.for_mode(false), mimic_vision::Precision::Int8);
        // auto: int8 in video only where the CPU's integer dot products make it exact and fast.
        use mimic_vision::cpu::Int8Arithmetic::*;
        use mimic_vision::Precision::*;
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(true, DotProduct), Int8);
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(false, DotProduct), Float32);
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(true, SixteenBitPairs), Float32);
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(true, Generic), Float32);
        // An explicit int8 stays int8 everywhere (the weights' form follows the CPU).
        assert_eq!(LandmarkPrecision::Int8.for_mode_on(true, SixteenBitPairs), Int8);
    }

    #[test]
    fn errors_name_the_field() {
        let e = parse_toml::<HandsConfig>("max_num_hands = 0", Path::new("hands.toml")).unwrap_err().to_string();
        assert!(e.contains("max_num_hands"), "{e}");
        for bad in [
            "landmark_workers = 0",
            "landmark_workers = 3",
            "landmark_workers = -1",
            "landmark_workers = \"Auto\"",
            "landmark_workers = \"two\"",
            "landmark_workers = 1.5",
        ] {
            let e = parse_toml::<HandsConfig>(bad, Path::new("hands.toml")).unwrap_err().to_string();
            assert!(e.contains("landmark_workers") && e.contains("auto"), "{bad}: {e}");
        }
        for (text, expected) in [
            ("landmark_workers = 1", LandmarkWorkers::Fixed(1)),
            ("landmark_workers = 2", LandmarkWorkers::Fixed(2)),
            ("landmark_workers = \"auto\"", LandmarkWorkers::Auto),
            ("", LandmarkWorkers::Auto),
        ] {
            let cfg = parse_toml::<HandsConfig>(text, Path::new("hands.toml")).unwrap();
            assert_eq!(cfg.landmark_workers, expected, "{text}");
        }
        let e = parse_toml::<HandsConfig>("min_detection_confidence = -1.0", Path::new("hands.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("min_detection_confidence"), "{e}");
        let e = parse_toml::<HandsConfig>("[from_pose]\nmax_pose_wait_ms = 5000", Path::new("hands.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("from_pose.max_pose_wait_ms"), "{e}");
        let e =
            parse_toml::<HandsConfig>("[from_pose]\nenable = true", Path::new("hands.toml")).unwrap_err().to_string();
        assert!(e.contains("enable"), "{e}");
    }

    #[test]
    fn auto_landmark_workers_take_a_second_thread_from_four_cpus() {
        let workers: Vec<usize> = (1..=8).map(landmark_workers_for_cpus).collect();
        assert_eq!(workers, [1, 1, 1, 2, 2, 2, 2, 2]);
        assert_eq!(LandmarkWorkers::Auto.resolve(), landmark_workers_for_cpus(available_cpus()));
        assert_eq!(LandmarkWorkers::Fixed(2).resolve(), 2);
        assert_eq!(LandmarkWorkers::Fixed(1).resolve(), 1);
    }

    #[test]
    fn landmark_workers_serialize_as_written() {
        for (value, text) in [(LandmarkWorkers::Auto, "\"auto\""), (LandmarkWorkers::Fixed(2), "2")] {
            assert_eq!(serde_json::to_string(&value).unwrap(), text);
            assert_eq!(serde_json::from_str::<LandmarkWorkers>(text).unwrap(), value);
        }
    }

    #[test]
    fn service_follows_the_pose_in_static_mode_and_in_video_only_when_asked() {
        let video = parse_toml::<HandsConfig>("mode = \"video\"", Path::new("hands.toml")).unwrap();
        assert!(video.from_pose.enabled && !video.hands_from_pose_in_service());
        let video_on =
            parse_toml::<HandsConfig>("mode = \"video\"\n[from_pose]\nin_video = true", Path::new("hands.toml"))
                .unwrap();
        assert!(video_on.hands_from_pose_in_service());
        let still = parse_toml::<HandsConfig>("mode = \"static\"", Path::new("hands.toml")).unwrap();
        assert!(still.hands_from_pose_in_service());
        let off = parse_toml::<HandsConfig>("mode = \"static\"\n[from_pose]\nenabled = false", Path::new("hands.toml"))
            .unwrap();
        assert!(!off.hands_from_pose_in_service());
    }
}
