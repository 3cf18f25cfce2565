//! `mimic landmarks`: pose + hands over image files or videos, written as JSON lines in exactly
//! the schema of `shared/tools/mediapipe_reference.py` (`mimic_common::landmarks_jsonl`), so
//! the two can be diffed and `mimic angles` / `mimic eval` read either.
//!
//! Frames are numbered in input order across all inputs; like MediaPipe's legacy Python API the
//! clock advances 33 333 us per frame (the smoothing filters see 30 Hz). Images are decoded like
//! OpenCV (JPEG through libjpeg-turbo); videos through the capture stage's decoder
//! ([`mimic_capture::VideoSource`]: an `ffmpeg` subprocess, 4:2:0 planes converted to RGB with the
//! stream's own matrix and range), whose YUV -> RGB conversion may differ by a level from
//! OpenCV's `VideoCapture`.
//!
//! Unreadable inputs follow `mimic_common::inputs`: an image that cannot be read (its record
//! carries `"error": "cannot read"`, as MediaPipe's reference runner writes) or a video that
//! does not open is skipped with a warning naming the file and the reason; a video that breaks
//! off keeps the frames before the break; the run fails when nothing could be read, and
//! `RunOptions::policy` strict stops it at the first.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use mimic_capture::{CaptureError, Source, VideoSource};
use mimic_common::inputs::{InputError, InputPolicy, InputTally};
use mimic_common::landmarks_jsonl::{write_record, HandRecord, HandednessRecord, LandmarkRecord, PoseRecord};
use mimic_hands::{HandEstimator, HandsConfig, HandsError};
use mimic_pose::{PoseConfig, PoseError, PoseEstimator};
use mimic_vision::image_ops::{decode_image_file, ImageView, RgbImage};
use mimic_vision::stage::RunMode;

/// Frame clock of MediaPipe's legacy Python API (`SolutionBase`): 30 fps in whole
/// microseconds, the pipeline's media time of a file played at 30 fps too
/// ([`mimic_common::clock::media_ns`]).
pub const FRAME_INTERVAL_US: u64 = 33_333;
const _: () = assert!(FRAME_INTERVAL_US == 1_000_000 / 30);

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Pose(#[from] PoseError),
    #[error(transparent)]
    Hands(#[from] HandsError),
    #[error(transparent)]
    Video(#[from] CaptureError),
    #[error("writing the output: {0}")]
    Output(#[from] std::io::Error),
    #[error("options: {0}")]
    Options(String),
    /// `--strict` met an unreadable input, or none could be read.
    #[error(transparent)]
    Input(#[from] InputError),
}

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub inputs: Vec<PathBuf>,
    pub mode: RunMode,
    /// Pose settings (mode is taken from `mode`); None = no pose.
    pub pose: Option<PoseConfig>,
    /// Hands settings (mode is taken from `mode`); None = no hands.
    pub hands: Option<HandsConfig>,
    /// Add `label_unmirrored` (Left <-> Right) to each hand.
    pub flip_for_handedness: bool,
    /// Also hands from the frame's pose (MediaPipe Holistic's hand path) for sides the palm path
    /// missed, as `mimic eval` does; off by default, so the output stays MediaPipe's legacy
    /// Hands. Needs `hands.from_pose.enabled` (the re-crop model) and a pose.
    pub hands_from_pose: bool,
    /// Skip unreadable inputs with a warning, or stop at the first (`--strict`).
    pub policy: InputPolicy,
}

/// Per-frame stage times (ms) of a run, for latency figures.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub frames: usize,
    /// Inputs skipped as unreadable (images, videos that did not open or broke off).
    pub unreadable: usize,
    pub decode_ms: Vec<f64>,
    pub pose_ms: Vec<f64>,
    pub hands_ms: Vec<f64>,
    /// Frames where the person / palm detector ran.
    pub pose_detector_runs: usize,
    pub palm_detector_runs: usize,
    /// Hands found from the pose (`RunOptions::hands_from_pose`).
    pub hands_from_pose: usize,
}

/// (median, p95) of a list of times.
pub fn median_p95(v: &[f64]) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    Some((q(0.5), q(0.95)))
}

fn is_video(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("mp4" | "avi" | "mov" | "mkv" | "webm" | "m4v" | "mpg" | "mpeg")
    )
}

/// The frames of a video file, decoded by the capture stage's decoder, played once.
struct VideoFrames {
    source: VideoSource,
}

impl VideoFrames {
    fn open(path: &Path) -> Result<Self, RunError> {
        Ok(Self { source: VideoSource::open(path, 1)? })
    }

    fn next_frame(&mut self) -> Result<Option<RgbImage>, RunError> {
        let Some((width, height)) = self.source.peek_size()? else { return Ok(None) };
        let mut data = vec![0u8; width as usize * height as usize * 3];
        self.source.read_into(&mut data)?;
        Ok(Some(RgbImage { data, width, height }))
    }
}

/// Runs the configured estimators over every input and writes one record per frame to `out`.
pub fn run<W: Write>(opts: &RunOptions, out: &mut W) -> Result<RunSummary, RunError> {
    let mut pose = match &opts.pose {
        Some(c) => Some(PoseEstimator::new(&PoseConfig { mode: opts.mode, ..c.clone() })?),
        None => None,
    };
    let mut hands = match &opts.hands {
        Some(c) => Some(HandEstimator::new(&HandsConfig { mode: opts.mode, ..c.clone() })?),
        None => None,
    };
    if opts.hands_from_pose && !opts.hands.as_ref().is_some_and(|c| c.from_pose.enabled) {
        return Err(RunError::Options("hands from the pose need hands with [from_pose] enabled = true".into()));
    }
    let mut runner = FrameRunner {
        mode: opts.mode,
        flip: opts.flip_for_handedness,
        hands_from_pose: opts.hands_from_pose,
        pose: pose.as_mut(),
        hands: hands.as_mut(),
        summary: RunSummary::default(),
    };
    let mut tally = InputTally::new(opts.policy);
    for input in &opts.inputs {
        if is_video(input) {
            let mut video = match VideoFrames::open(input) {
                Ok(v) => v,
                Err(e) => {
                    tally.skip(input.display(), reason(&e))?;
                    continue;
                }
            };
            let mut i = 0;
            loop {
                let t0 = Instant::now();
                let frame = match video.next_frame() {
                    Ok(Some(frame)) => frame,
                    Ok(None) => break,
                    Err(e) => {
                        tally.skip(format!("{} from frame {i} on", input.display()), reason(&e))?;
                        break;
                    }
                };
                let decode_ms = t0.elapsed().as_secs_f64() * 1e3;
                tally.read_one();
                runner.frame(Ok(frame), &format!("{}#{i}", input.display()), decode_ms, out)?;
                i += 1;
            }
        } else {
            let t0 = Instant::now();
            let frame = decode_image_file(input).map_err(|e| e.source.to_string());
            let decode_ms = t0.elapsed().as_secs_f64() * 1e3;
            match &frame {
                Ok(_) => tally.read_one(),
                Err(reason) => tally.skip(input.display(), reason)?,
            }
            runner.frame(frame, &input.display().to_string(), decode_ms, out)?;
        }
    }
    out.flush()?;
    runner.summary.unreadable = tally.skipped().len();
    tally.finish()?;
    Ok(runner.summary)
}

/// Why a video failed, without its path (the skip names it).
fn reason(e: &RunError) -> String {
    match e {
        RunError::Video(e) => e.reason(),
        other => other.to_string(),
    }
}

struct FrameRunner<'a> {
    mode: RunMode,
    flip: bool,
    hands_from_pose: bool,
    pose: Option<&'a mut PoseEstimator>,
    hands: Option<&'a mut HandEstimator>,
    summary: RunSummary,
}

fn r7(v: f32) -> f32 {
    // The reference rounds to 7 decimals.
    ((v as f64 * 1e7).round() / 1e7) as f32
}

impl FrameRunner<'_> {
    fn frame<W: Write>(
        &mut self,
        frame: Result<RgbImage, String>,
        source: &str,
        decode_ms: f64,
        out: &mut W,
    ) -> Result<(), RunError> {
        let index = self.summary.frames as u64;
        self.summary.frames += 1;
        let mut rec = LandmarkRecord {
            frame: index,
            source: source.to_string(),
            mode: None,
            image_size: [0, 0],
            timestamp_us: None,
            pose: None,
            hands: Vec::new(),
            timing_ms: None,
            error: None,
            debug: None,
        };
        let img = match frame {
            Ok(img) => img,
            Err(_) => {
                // Warned and counted by the run's input tally.
                rec.error = Some("cannot read".into());
                write_record(out, &rec)?;
                return Ok(());
            }
        };
        let view: ImageView<'_> = img.view();
        let timestamp_us = mimic_common::clock::media_ns(index, 30.0) / 1000;
        rec.mode = Some(match self.mode {
            RunMode::Static => "static".into(),
            RunMode::Video => "video".into(),
        });
        rec.image_size = [img.width, img.height];
        rec.timestamp_us = Some(timestamp_us);
        let t_pose = Instant::now();
        let mut frame_pose = None;
        if let Some(p) = self.pose.as_deref_mut() {
            let lms = p.process(view, timestamp_us * 1000)?;
            if p.last_timing().detector_ran {
                self.summary.pose_detector_runs += 1;
            }
            if lms.is_present() {
                let lm5 =
                    |l: &mimic_common::Landmark| vec![r7(l.x), r7(l.y), r7(l.z), r7(l.visibility), r7(l.presence)];
                rec.pose = Some(PoseRecord {
                    landmarks: lms.landmarks.iter().map(lm5).collect(),
                    world_landmarks: lms.world_landmarks_m.iter().map(lm5).collect(),
                });
                frame_pose = Some(lms);
            }
        }
        let pose_ms = t_pose.elapsed().as_secs_f64() * 1e3;
        let t_hands = Instant::now();
        if let Some(h) = self.hands.as_deref_mut() {
            let mut found = h.process_all(view)?;
            if h.last_timing().palm_detector_ran {
                self.summary.palm_detector_runs += 1;
            }
            if let (true, Some(p)) = (self.hands_from_pose, &frame_pose) {
                self.summary.hands_from_pose += h.add_hands_from_pose(view, p, &mut found)?;
            }
            let lm3 = |l: &[f32; 3]| vec![r7(l[0]), r7(l[1]), r7(l[2])];
            rec.hands = found
                .iter()
                .map(|hand| {
                    let label = hand.handedness();
                    HandRecord {
                        handedness: HandednessRecord {
                            label: label.label().to_string(),
                            score: r7(hand.decoded.handedness_score()),
                            index: label as i32,
                            label_unmirrored: self.flip.then(|| label.flipped().label().to_string()),
                        },
                        landmarks: hand.decoded.landmarks.iter().map(lm3).collect(),
                        world_landmarks: hand.decoded.world.iter().map(lm3).collect(),
                    }
                })
                .collect();
        }
        let hands_ms = t_hands.elapsed().as_secs_f64() * 1e3;
        let r3 = |v: f64| (v * 1e3).round() / 1e3;
        rec.timing_ms = Some(serde_json::json!({
            "decode": r3(decode_ms), "to_rgb": 0.0, "pose": r3(pose_ms), "hands": r3(hands_ms), "total": r3(decode_ms + pose_ms + hands_ms)
        }));
        self.summary.decode_ms.push(decode_ms);
        if self.pose.is_some() {
            self.summary.pose_ms.push(pose_ms);
        }
        if self.hands.is_some() {
            self.summary.hands_ms.push(hands_ms);
        }
        write_record(out, &rec)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_p95() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let (m, p) = median_p95(&v).unwrap();
        assert!((m - 50.0).abs() <= 1.0 && (p - 95.0).abs() <= 1.0);
        assert_eq!(median_p95(&[]), None);
    }

    #[test]
    fn video_files_are_recognised_by_extension() {
        assert!(is_video(Path::new("a/clip.MP4")) && is_video(Path::new("x.webm")));
        assert!(!is_video(Path::new("frame.jpg")) && !is_video(Path::new("noext")));
    }
}
