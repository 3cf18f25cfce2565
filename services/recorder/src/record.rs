//! The recording loop: subscribes to every topic and hands samples to a writer thread (so that
//! JPEG encoding and zstd never delay taking samples out of shared memory).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use mimic_common::config::{ImageEncoding, PipelineConfig};
use mimic_common::FrameHeader;
use mimic_transport::{MetaSample, SampleSubscriber, Stage, StageEventKind, Transport, Waiter, Wake};

use crate::writer::{SessionWriter, WriterOptions};
use crate::{AnySample, RecordingError, TopicKind};

type Result<T, E = RecordingError> = std::result::Result<T, E>;

// Samples are fixed-size copies of shared memory, moved once through the channel: boxing them
// would cost an allocation per sample for no gain.
#[allow(clippy::large_enum_variant)]
enum Item {
    Sample(AnySample),
    /// A frame's pixels, to be written as the configured image encoding.
    Frame(FrameHeader, Vec<u8>),
    /// A frame's source JPEG (JPEG encoding only), written as it is.
    SourceJpeg(FrameHeader, Vec<u8>),
}

/// What a session ended with.
#[derive(Debug, Clone)]
pub struct RecordSummary {
    pub path: PathBuf,
    pub received: BTreeMap<String, u64>,
    /// Frames whose image was not recorded because the writer fell behind by more than the
    /// backlog (their headers are recorded).
    pub dropped_frames: u64,
    /// Frame ids missing between consecutive samples of a topic (drops anywhere upstream,
    /// including overflow of the recorder's own queues).
    pub gaps: BTreeMap<String, u64>,
}

/// The default session file: `<recorder.output_dir>/session-<unix seconds>.mcap`.
pub fn default_session_path(cfg: &PipelineConfig) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    PipelineConfig::resolve(&cfg.recorder.output_dir).join(format!("session-{secs}.mcap"))
}

/// The "session" metadata record: config, versions, pinned model hashes.
pub fn session_metadata(cfg: &PipelineConfig, config_path: &Path) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("mimic_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("pipeline_config_path".into(), config_path.display().to_string());
    m.insert("pipeline_config".into(), toml::to_string(cfg).unwrap_or_else(|e| format!("<unserialisable: {e}>")));
    m.insert("domain".into(), cfg.ipc.domain.clone());
    let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    m.insert("start_unix_ns".into(), wall.to_string());
    m.insert("start_monotonic_ns".into(), mimic_common::clock::monotonic_ns().to_string());
    let dir = mimic_common::config::config_dir();
    for (key, file) in [
        ("models_toml", "models.toml"),
        ("nico_toml", "nico.toml"),
        ("reconstruct_toml", "reconstruct.toml"),
        ("motors_toml", "motors.toml"),
        ("pose_toml", "pose.toml"),
        ("hands_toml", "hands.toml"),
    ] {
        // nico.toml: the user's calibrated copy when there is one (what the stages load).
        let path = if file == "nico.toml" { mimic_nico::NicoConfig::in_effect_path() } else { dir.join(file) };
        if let Ok(text) = std::fs::read_to_string(&path) {
            m.insert(key.into(), text);
        }
    }
    let models = m.get("models_toml").and_then(|t| t.parse::<toml::Table>().ok()).unwrap_or_default();
    m.insert("models_sha256".into(), models_sha256(&models));
    // The activation ranges int8 models ran with (they decide those models' outputs).
    for (name, text) in calibration_files(&models) {
        m.insert(format!("calibration/{name}"), text);
    }
    // The CPU decides which arithmetic the landmark models ran in (landmark_precision "auto",
    // the int8 weights' form).
    let cpu = mimic_common::cpu::host();
    m.insert("cpu".into(), cpu.summary());
    let precision: Vec<String> = [("pose", "pose_toml"), ("hands", "hands_toml")]
        .into_iter()
        .map(|(stage, key)| format!("{stage}: {}", landmark_precision_of(m.get(key).map(String::as_str))))
        .collect();
    m.insert("landmark_precision".into(), precision.join("\n"));
    m
}

/// What a stage's landmark model ran in, from its config file's text: its `landmark_precision`
/// (the stages' default, `float32`, when absent) resolved for its `mode` on this CPU.
fn landmark_precision_of(stage_toml: Option<&str>) -> String {
    use mimic_common::precision::LandmarkPrecision;
    let table = stage_toml.and_then(|t| t.parse::<toml::Table>().ok()).unwrap_or_default();
    let precision = match table.get("landmark_precision").cloned() {
        Some(v) => match v.try_into::<LandmarkPrecision>() {
            Ok(p) => p,
            Err(e) => return format!("unknown ({e})"),
        },
        None => LandmarkPrecision::default(),
    };
    let video = table.get("mode").and_then(|v| v.as_str()).is_none_or(|m| m == "video");
    format!("{} in {} mode", precision.describe(video), if video { "video" } else { "static" })
}

/// The calibration files in models.toml's `[runtime].calibration_dir`, by file name.
fn calibration_files(models_toml: &toml::Table) -> Vec<(String, String)> {
    let dir = models_toml
        .get("runtime")
        .and_then(|r| r.get("calibration_dir")?.as_str())
        .unwrap_or(mimic_common::config::DEFAULT_CALIBRATION_DIR);
    let Ok(entries) = std::fs::read_dir(mimic_common::config::resolve_in_repo(Path::new(dir))) else {
        return Vec::new();
    };
    let mut files: Vec<(String, String)> = entries
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| Some((e.file_name().to_string_lossy().into_owned(), std::fs::read_to_string(e.path()).ok()?)))
        .collect();
    files.sort();
    files
}

/// `name=sha256` lines of the models pinned in models.toml (the set-up verifies the files
/// against these pins, so they identify what ran).
fn models_sha256(models_toml: &toml::Table) -> String {
    let mut lines = Vec::new();
    if let Some(models) = models_toml.get("models").and_then(|v| v.as_table()) {
        for (name, m) in models {
            if let Some(sha) = m.get("sha256").and_then(|v| v.as_str()) {
                lines.push(format!("{name}={sha}"));
            }
        }
    }
    if let Some(sha) = models_toml.get("runtime").and_then(|r| r.get("ort_sha256")).and_then(|v| v.as_str()) {
        lines.push(format!("onnxruntime={sha}"));
    }
    lines.join("\n")
}

fn writer_options(cfg: &PipelineConfig) -> WriterOptions {
    WriterOptions {
        image_encoding: cfg.recorder.image_encoding,
        jpeg_quality: cfg.recorder.jpeg_quality,
        chunk_size_bytes: cfg.recorder.chunk_size_bytes,
    }
}

/// Nice value of the writer thread. JPEG encoding and zstd cost several ms of CPU per 1280x720
/// frame that carries no source JPEG (a video file's); on a small machine that competes with
/// pose and hands for the same cores, so the writer yields to them (it has a backlog, then drops
/// frames and counts them); taking samples out of shared memory stays on the normal-priority
/// thread, so no landmark or goal is lost.
const WRITER_NICE: i32 = 10;

/// Lowers the calling thread's scheduling priority (Linux: a nice value is per thread). A
/// failure only costs speed, so it is logged, not returned.
fn lower_this_thread_priority(nice: i32) {
    // SAFETY: gettid and setpriority on the calling thread; no memory is passed.
    let r = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice)
    };
    if r != 0 {
        tracing::debug!("cannot lower the writer thread's priority: {}", std::io::Error::last_os_error());
    }
}

struct GapCounter {
    last: BTreeMap<TopicKind, u64>,
    gaps: BTreeMap<String, u64>,
}

impl GapCounter {
    fn see(&mut self, kind: TopicKind, frame_id: u64) {
        if let Some(prev) = self.last.insert(kind, frame_id) {
            if frame_id > prev + 1 {
                *self.gaps.entry(kind.name().to_string()).or_default() += frame_id - prev - 1;
            }
        }
    }
}

/// Records every topic of the domain into `path` until SIGINT/SIGTERM, then drains the queues
/// and finalises the file.
pub fn record_session(transport: &Transport, path: &Path, metadata: BTreeMap<String, String>) -> Result<RecordSummary> {
    let cfg = transport.config().clone();
    let q = cfg.ipc.recorder_sample_queue;
    let frames = transport.frame_subscriber(cfg.ipc.recorder_frame_queue)?;
    let pose: SampleSubscriber<mimic_common::PoseLandmarks> = transport.sample_subscriber(&cfg.topics.pose, q)?;
    let hands: SampleSubscriber<mimic_common::HandLandmarks> = transport.sample_subscriber(&cfg.topics.hands, q)?;
    let angles: SampleSubscriber<mimic_common::ArmAngles> = transport.sample_subscriber(&cfg.topics.angles, q)?;
    let goals: SampleSubscriber<mimic_common::MotorGoals> = transport.sample_subscriber(&cfg.topics.goals, q)?;
    let state: SampleSubscriber<mimic_common::RobotState> = transport.sample_subscriber(&cfg.topics.robot_state, q)?;
    let bridge: SampleSubscriber<mimic_common::BridgeReceipt> = transport.sample_subscriber(&cfg.topics.bridge, q)?;
    let control = transport.control_subscriber()?;
    let control_pub = transport.control_publisher(Stage::Recorder)?;

    let session = SessionWriter::create(path, writer_options(&cfg), metadata)?;
    let (tx, rx) = mpsc::channel::<Item>();
    // Frame buffers go back to the loop once written: a reused buffer costs a copy, a fresh one
    // also ~700 page faults (the kernel zeroing 2.7 MB) per 1280x720 frame, on the loop that
    // takes samples out of shared memory.
    let (pool_tx, pool_rx) = mpsc::channel::<Vec<u8>>();
    let frames_in_flight = Arc::new(AtomicUsize::new(0));
    let in_flight_writer = frames_in_flight.clone();
    let writer_thread = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || -> Result<SessionWriter> {
            lower_this_thread_priority(WRITER_NICE);
            let mut session = session;
            for item in rx {
                match item {
                    Item::Sample(s) => session.write_sample(&s)?,
                    Item::Frame(h, px) => {
                        let r = session.write_frame(&h, &px);
                        in_flight_writer.fetch_sub(1, Ordering::SeqCst);
                        let _ = pool_tx.send(px); // the loop may be gone at the end: fine
                        r?
                    }
                    Item::SourceJpeg(h, jpeg) => {
                        let r = session.write_source_jpeg(&h, jpeg);
                        in_flight_writer.fetch_sub(1, Ordering::SeqCst);
                        r?
                    }
                }
            }
            Ok(session)
        })
        .map_err(RecordingError::WriterThread)?;

    let waiter = Waiter::new()?;
    let _guards = [
        waiter.attach(frames.listener())?,
        waiter.attach(pose.listener())?,
        waiter.attach(hands.listener())?,
        waiter.attach(angles.listener())?,
        waiter.attach(goals.listener())?,
        waiter.attach(state.listener())?,
        waiter.attach(bridge.listener())?,
        waiter.attach(control.listener())?,
    ];
    control_pub.send(StageEventKind::Ready, 0)?;
    tracing::info!(path = %path.display(), domain = %cfg.ipc.domain, "recording");

    let mut received: BTreeMap<String, u64> = BTreeMap::new();
    let mut gaps = GapCounter { last: BTreeMap::new(), gaps: BTreeMap::new() };
    let mut dropped_frames = 0u64;
    let backlog = cfg.recorder.frame_backlog;
    let every_frame = cfg.ipc.every_frame;
    let jpeg_encoding = cfg.recorder.image_encoding == ImageEncoding::Jpeg;

    let drain = |received: &mut BTreeMap<String, u64>, gaps: &mut GapCounter, dropped: &mut u64| -> Result<bool> {
        let mut writer_alive = true;
        let mut send = |item: Item| {
            if tx.send(item).is_err() {
                writer_alive = false;
            }
        };
        frames.clear_notifications()?;
        while let Some(frame) = frames.receive()? {
            let header = *frame.user_header();
            *received.entry("frames".into()).or_default() += 1;
            gaps.see(TopicKind::Frames, header.frame_id);
            // Every frame: wait for the writer instead (the frame stays in shared memory, so
            // the source waits too); it only stops waiting when the writer is gone or a stop
            // was asked for.
            while every_frame
                && frames_in_flight.load(Ordering::SeqCst) >= backlog
                && !writer_thread.is_finished()
                && !mimic_transport::shutdown::shutdown_requested()
            {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            if frames_in_flight.load(Ordering::SeqCst) >= backlog {
                // The image is dropped, the header is kept: the profile still sees every frame.
                *dropped += 1;
                drop(frame);
                send(Item::Sample(AnySample::Frame(header)));
                continue;
            }
            // The source's own JPEG is stored as it is (a tenth of the pixels' bytes to copy, no
            // encoder); otherwise the pixels go to the writer to be encoded.
            let item = match header.source_jpeg(frame.payload()).filter(|_| jpeg_encoding) {
                Some(jpeg) => Item::SourceJpeg(header, jpeg.to_vec()),
                None => {
                    let len = header.pixels_len().min(frame.payload().len());
                    // At most frame_backlog buffers exist: one is taken here per frame in flight.
                    let mut pixels = pool_rx.try_recv().unwrap_or_default();
                    pixels.clear();
                    pixels.extend_from_slice(&frame.payload()[..len]);
                    Item::Frame(header, pixels)
                }
            };
            drop(frame); // return the slot before the next receive
            frames_in_flight.fetch_add(1, Ordering::SeqCst);
            send(item);
        }
        macro_rules! drain_samples {
            ($sub:expr, $kind:expr, $variant:path) => {
                $sub.clear_notifications()?;
                while let Some(s) = $sub.receive()? {
                    *received.entry($kind.name().into()).or_default() += 1;
                    if !matches!($kind, TopicKind::Control | TopicKind::RobotState | TopicKind::Bridge) {
                        gaps.see($kind, s.meta().frame_id);
                    }
                    send(Item::Sample($variant(s)));
                }
            };
        }
        drain_samples!(pose, TopicKind::Pose, AnySample::Pose);
        drain_samples!(hands, TopicKind::Hands, AnySample::Hands);
        drain_samples!(angles, TopicKind::Angles, AnySample::Angles);
        drain_samples!(goals, TopicKind::Goals, AnySample::Goals);
        drain_samples!(state, TopicKind::RobotState, AnySample::RobotState);
        drain_samples!(bridge, TopicKind::Bridge, AnySample::Bridge);
        drain_samples!(control, TopicKind::Control, AnySample::Control);
        Ok(writer_alive)
    };

    loop {
        let wake = waiter.wait(Duration::from_millis(500))?;
        let alive = drain(&mut received, &mut gaps, &mut dropped_frames)?;
        if !alive {
            break; // the writer failed: its error is reported below
        }
        if wake == Wake::Shutdown {
            break;
        }
    }
    // Whatever was queued when the stop came is taken too.
    drain(&mut received, &mut gaps, &mut dropped_frames)?;
    drop(tx);
    let session = writer_thread.join().map_err(|_| RecordingError::WriterPanicked)??;

    let mut stats = BTreeMap::new();
    for (k, v) in &received {
        stats.insert(format!("received.{k}"), v.to_string());
    }
    for (k, v) in session.written() {
        stats.insert(format!("written.{k}"), v.to_string());
    }
    for (k, v) in &gaps.gaps {
        stats.insert(format!("gaps.{k}"), v.to_string());
    }
    stats.insert("dropped_frames".into(), dropped_frames.to_string());
    stats.insert("end_monotonic_ns".into(), mimic_common::clock::monotonic_ns().to_string());
    let path = session.finish(stats)?;
    if dropped_frames > 0 {
        tracing::warn!(dropped_frames, "the writer fell behind; frames were dropped (counted in the recording)");
    }
    // The path was logged when the recording started (and the launcher names it at its end).
    let counts: Vec<String> = received.iter().map(|(topic, n)| format!("{topic} {n}")).collect();
    tracing::info!(
        "recording finalised: {}",
        if counts.is_empty() { "nothing received".into() } else { counts.join(", ") }
    );
    Ok(RecordSummary { path, received, dropped_frames, gaps: gaps.gaps })
}

/// Opens the transport as node `recorder` and records a session (the recorder binary and
/// `mimic record` both call this).
pub fn run(cfg: &PipelineConfig, config_path: &Path, output: Option<PathBuf>) -> Result<RecordSummary> {
    let path = output.unwrap_or_else(|| default_session_path(cfg));
    let transport = Transport::open(cfg, "recorder").map_err(RecordingError::Join)?;
    record_session(&transport, &path, session_metadata(cfg, config_path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn landmark_precision_is_read_from_the_stage_file_and_resolved_for_its_mode() {
        let d = landmark_precision_of(Some("mode = \"static\"\nlandmark_precision = \"int8_in_video\""));
        assert_eq!(d, "float32 (configured \"int8_in_video\") in static mode");
        let d = landmark_precision_of(Some("landmark_precision = \"float32\""));
        assert_eq!(d, "float32 (configured \"float32\") in video mode");
        // Absent: the stages' default.
        let d = landmark_precision_of(None);
        assert_eq!(d, "float32 (configured \"float32\") in video mode");
        let d = landmark_precision_of(Some("landmark_precision = \"auto\""));
        assert!(d.contains("configured \"auto\"") && d.ends_with("in video mode"), "{d}");
        assert!(landmark_precision_of(Some("landmark_precision = \"fp16\"")).starts_with("unknown ("));
    }
}
