//! `mimic-capture`: publishes frames from a camera, video file, image folder/glob or a landmark
//! JSON-lines file (then also the recorded landmarks, in place of pose and hands).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_capture::{open_source, parse_source, CameraSettings, RatePacer, Source, SourceSpec};
use mimic_common::clock::monotonic_ns;
use mimic_common::config::{ImageEncoding, PipelineConfig};
use mimic_common::{FrameHeader, HandLandmarks, PixelFormat, PoseLandmarks, SampleMeta};
use mimic_transport::service::PipelineArgs;
use mimic_transport::{FramePublisher, SamplePublisher, Stage, StageEventKind, Transport};

#[derive(Parser)]
#[command(
    name = "mimic-capture",
    version,
    about = "Capture stage: publishes frames (and recorded landmarks) onto the pipeline"
)]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// `camera:N`, a video file, an image folder, a glob (`dir/*.jpg`) or a landmark .jsonl
    /// (overrides capture.source).
    #[arg(long)]
    source: Option<String>,
    /// Frames per second for file sources; 0 = as fast as possible (overrides capture.rate_fps).
    #[arg(long)]
    rate_fps: Option<f64>,
    /// Plays of a finite source, 0 = forever (overrides capture.loop_count).
    #[arg(long)]
    loop_count: Option<u32>,
    /// Wait until the first published topic has this many subscribers before starting.
    #[arg(long, default_value_t = 0)]
    wait_subscribers: usize,
    /// With a landmark source: publish only the landmarks, not their images.
    #[arg(long)]
    no_frames: bool,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

struct Outputs {
    frames: Option<FramePublisher>,
    /// Whether frames carry the source's own JPEG after their pixels (the recorder stores JPEG).
    source_jpeg: bool,
    landmarks: Option<(SamplePublisher<PoseLandmarks>, SamplePublisher<HandLandmarks>)>,
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let source_name = args.source.clone().unwrap_or_else(|| cfg.capture.source.clone());
    let resolved = if source_name.starts_with("camera") {
        source_name.clone()
    } else {
        let p = PathBuf::from(&source_name);
        if p.is_absolute() || p.exists() {
            source_name.clone()
        } else {
            PipelineConfig::resolve(&source_name).display().to_string()
        }
    };
    let spec = parse_source(&resolved)?;
    let camera = CameraSettings {
        width: cfg.capture.camera_width,
        height: cfg.capture.camera_height,
        fps: cfg.capture.camera_fps,
    };
    let rate_fps = args.rate_fps.unwrap_or(cfg.capture.rate_fps);
    let loop_count = args.loop_count.unwrap_or(cfg.capture.loop_count);
    let mut source =
        open_source(&spec, &camera, loop_count).with_context(|| format!("opening source {source_name:?}"))?;
    let is_landmarks = matches!(spec, SourceSpec::Landmarks(_));

    let transport = Transport::open(&cfg, "capture").context("joining the pipeline")?;
    let control = transport.control_publisher(Stage::Capture)?;
    let max_pixels = source.max_frame_bytes();
    // A recorder writing JPEG stores a source's own JPEG as it is: the slots get room for it
    // where the frame topic allows (a frame whose JPEG does not fit goes without; the recorder
    // then encodes its pixels).
    let source_jpeg = cfg.recorder.image_encoding == ImageEncoding::Jpeg && source.max_source_jpeg_bytes() > 0;
    let slot_bytes = if source_jpeg {
        (max_pixels + source.max_source_jpeg_bytes()).min(cfg.capture.max_frame_bytes).max(max_pixels)
    } else {
        max_pixels
    };
    let frames = if max_pixels > 0 && !(is_landmarks && args.no_frames) {
        Some(transport.frame_publisher(slot_bytes).context("creating the frame topic")?)
    } else {
        None
    };
    let landmarks = if is_landmarks {
        Some((transport.sample_publisher(&cfg.topics.pose)?, transport.sample_publisher(&cfg.topics.hands)?))
    } else {
        None
    };
    let out = Outputs { frames, source_jpeg, landmarks };
    tracing::info!(
        source = %source_name, rate_fps, loop_count, frames = out.frames.is_some(), source_jpeg,
        landmarks = out.landmarks.is_some(), domain = %cfg.ipc.domain, "capture ready"
    );
    control.send(StageEventKind::Ready, 0)?;
    wait_for_subscribers(&out, args.wait_subscribers)?;

    let result = play(&mut *source, &out, rate_fps, loop_count);
    let last_frame = match &result {
        Ok(last) => *last,
        Err((last, _)) => *last,
    };
    if source.is_finite() || result.is_err() {
        if let Some(last) = last_frame {
            control.send(StageEventKind::EndOfStream, last)?;
            tracing::info!(last_frame = last, "end of stream");
        }
        // Keep the publishers alive a moment so subscribers take what is queued.
        let linger = Duration::from_millis(cfg.capture.linger_after_end_ms);
        let until = std::time::Instant::now() + linger;
        while std::time::Instant::now() < until && !mimic_transport::shutdown_requested() {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    result.map(|_| ()).map_err(|(_, e)| e)
}

fn wait_for_subscribers(out: &Outputs, wanted: usize) -> Result<()> {
    if wanted == 0 {
        return Ok(());
    }
    let count = || match (&out.frames, &out.landmarks) {
        (Some(f), _) => f.subscriber_count(),
        (None, Some((p, _))) => p.subscriber_count(),
        (None, None) => wanted,
    };
    let start = std::time::Instant::now();
    while count() < wanted {
        if mimic_transport::shutdown_requested() {
            return Ok(());
        }
        if start.elapsed() > Duration::from_secs(30) {
            anyhow::bail!("only {} of {wanted} subscribers appeared within 30 s", count());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Sleeps `ns` in slices so that a shutdown request is seen promptly.
fn sleep_ns(ns: u64) {
    let until = std::time::Instant::now() + Duration::from_nanos(ns);
    loop {
        let now = std::time::Instant::now();
        if now >= until || mimic_transport::shutdown_requested() {
            return;
        }
        std::thread::sleep((until - now).min(Duration::from_millis(50)));
    }
}

/// Plays the source; returns the last frame id published (or it with the error that stopped it).
fn play(
    source: &mut dyn Source,
    out: &Outputs,
    rate_fps: f64,
    loop_count: u32,
) -> std::result::Result<Option<u64>, (Option<u64>, anyhow::Error)> {
    let mut pacer = RatePacer::new(if source.is_finite() { rate_fps } else { 0.0 });
    let mut frame_id: u64 = 0;
    let mut last: Option<u64> = None;
    let mut play_index: u32 = 0;
    let per_play = source.frame_count();
    let mut in_play: u64 = 0;
    loop {
        if mimic_transport::shutdown_requested() {
            tracing::info!("stopping on request");
            return Ok(last);
        }
        let size = source.peek_size().map_err(|e| (last, e.into()))?;
        let Some((width, height)) = size else {
            play_index += 1;
            if !source.is_finite() || (loop_count != 0 && play_index >= loop_count) {
                return Ok(last);
            }
            source.rewind().map_err(|e| (last, e.into()))?;
            in_play = 0;
            continue;
        };
        sleep_ns(pacer.wait_ns(monotonic_ns()));
        if mimic_transport::shutdown_requested() {
            return Ok(last);
        }
        let is_last_play = loop_count != 0 && play_index + 1 >= loop_count;
        let end_of_stream = source.is_finite() && is_last_play && per_play.is_some_and(|n| in_play + 1 >= n);
        let capture_ns = monotonic_ns();
        let header = FrameHeader {
            frame_id,
            capture_ns,
            width,
            height,
            stride: width * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            end_of_stream: end_of_stream as u8,
            ..FrameHeader::default()
        };
        let frames = out.frames.as_ref().filter(|_| source.next_has_pixels());
        let info = if let Some(frames) = frames {
            let pixels_len = header.pixels_len();
            let jpeg_len = if out.source_jpeg {
                match source.next_source_jpeg().map_err(|e| (last, e.into()))? {
                    Some(jpeg) if pixels_len + jpeg.len() <= frames.max_frame_bytes() => jpeg.len(),
                    _ => 0,
                }
            } else {
                0
            };
            let header = FrameHeader { source_jpeg_len: jpeg_len as u32, ..header };
            let mut info = None;
            let sent = frames.publish_with(header, |dst| {
                let (pixels, jpeg_slot) = dst.split_at_mut(pixels_len);
                if jpeg_len > 0 {
                    // The same bytes as above: the source holds them until read_into.
                    match source.next_source_jpeg()? {
                        Some(jpeg) if jpeg.len() == jpeg_len => jpeg_slot.copy_from_slice(jpeg),
                        _ => {
                            return Err(mimic_capture::CaptureError::Invalid {
                                source_name: "capture".into(),
                                reason: format!("frame {frame_id}: the source's JPEG changed before it was sent"),
                            })
                        }
                    }
                }
                source.read_into(pixels).map(|i| info = Some(i))
            });
            match sent {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => return Err((last, anyhow::Error::from(e).context(format!("frame {frame_id}")))),
                Err(e) => return Err((last, e.into())),
            }
            info
        } else {
            Some(source.read_without_pixels().map_err(|e| (last, e.into()))?)
        };
        if let (Some((pose_pub, hands_pub)), Some(landmarks)) = (&out.landmarks, info.and_then(|i| i.landmarks)) {
            let meta = SampleMeta { frame_id, capture_ns, received_ns: capture_ns, published_ns: 0 };
            let mut pose = landmarks.pose;
            pose.meta = meta;
            let mut hands = landmarks.hands;
            hands.meta = meta;
            pose_pub.publish(&pose).map_err(|e| (last, e.into()))?;
            hands_pub.publish(&hands).map_err(|e| (last, e.into()))?;
        }
        last = Some(frame_id);
        frame_id += 1;
        in_play += 1;
    }
}
