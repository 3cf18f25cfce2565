//! `mimic-capture`: publishes frames from a camera, video file, image folder/glob or a landmark
//! JSON-lines file (then also the recorded landmarks, in place of pose and hands). The loop is
//! `mimic_capture::stage`; this binary parses the flags, opens the source and the transport and
//! implements the stage's port with the transport.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use mimic_capture::stage::{self, CapturePort, PlaySettings};
use mimic_capture::{open_source, parse_source, resolve_source_name, CameraSettings, CaptureError, SourceSpec};
use mimic_common::config::ImageEncoding;
use mimic_common::inputs::InputPolicy;
use mimic_common::{FrameHeader, HandLandmarks, PoseLandmarks};
use mimic_transport::service::PipelineArgs;
use mimic_transport::{
    ControlPublisher, FramePublisher, SamplePublisher, Stage, StageEventKind, Transport, TransportError,
};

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
    /// Frames per second for file sources; 0 = as fast as possible [default: capture.rate_fps of
    /// the pipeline config].
    #[arg(long, allow_negative_numbers = true, value_parser = mimic_transport::service::non_negative_f64)]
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
    /// Stop at the first unreadable image or frame instead of skipping it with a warning.
    #[arg(long)]
    strict: bool,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

/// The stage's port on the pipeline's topics.
struct Pipeline {
    control: ControlPublisher,
    frames: Option<FramePublisher>,
    landmarks: Option<(SamplePublisher<PoseLandmarks>, SamplePublisher<HandLandmarks>)>,
}

impl CapturePort for Pipeline {
    type Error = TransportError;
    fn frame_capacity(&self) -> Option<usize> {
        self.frames.as_ref().map(FramePublisher::max_frame_bytes)
    }
    fn publish_frame<F>(&mut self, header: FrameHeader, fill: F) -> Result<Result<(), CaptureError>, TransportError>
    where
        F: FnOnce(&mut [u8]) -> Result<(), CaptureError>,
    {
        match &self.frames {
            Some(frames) => frames.publish_with(header, fill).map(|sent| sent.map(|_| ())),
            None => Err(TransportError::Invalid("this capture publishes no frames".into())),
        }
    }
    fn publishes_landmarks(&self) -> bool {
        self.landmarks.is_some()
    }
    fn publish_landmarks(&mut self, pose: &PoseLandmarks, hands: &HandLandmarks) -> Result<(), TransportError> {
        if let Some((pose_pub, hands_pub)) = &self.landmarks {
            pose_pub.publish(pose)?;
            hands_pub.publish(hands)?;
        }
        Ok(())
    }
    fn subscriber_count(&self) -> usize {
        match (&self.frames, &self.landmarks) {
            (Some(f), _) => f.subscriber_count(),
            (None, Some((p, _))) => p.subscriber_count(),
            (None, None) => 0,
        }
    }
    fn ready(&mut self) -> Result<(), TransportError> {
        self.control.send(StageEventKind::Ready, 0)
    }
    fn end_of_stream(&mut self, last_frame: u64) -> Result<(), TransportError> {
        self.control.send(StageEventKind::EndOfStream, last_frame)
    }
    fn stop_requested(&self) -> bool {
        mimic_transport::shutdown_requested()
    }
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let source_name = args.source.clone().unwrap_or_else(|| cfg.capture.source.clone());
    let spec = parse_source(&resolve_source_name(&source_name))?;
    if cfg.ipc.every_frame && matches!(spec, SourceSpec::Camera { .. }) {
        anyhow::bail!(
            "every-frame mode needs a file source: a camera cannot wait for a slow stage (its frames \
             come at the camera's rate). Use it on a video or an image folder, or drop --every-frame \
             (ipc.every_frame) for a camera"
        );
    }
    let policy = InputPolicy { strict: args.strict };
    let camera = CameraSettings {
        width: cfg.capture.camera_width,
        height: cfg.capture.camera_height,
        fps: cfg.capture.camera_fps,
    };
    let rate_fps = args.rate_fps.unwrap_or(cfg.capture.rate_fps);
    let loop_count = args.loop_count.unwrap_or(cfg.capture.loop_count);
    let mut source =
        open_source(&spec, &camera, loop_count, policy).with_context(|| format!("opening source {source_name:?}"))?;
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
    let mut port = Pipeline { control, frames, landmarks };
    tracing::info!(
        source = %source_name, rate_fps, loop_count, frames = port.frames.is_some(), source_jpeg,
        landmarks = port.landmarks.is_some(), domain = %cfg.ipc.domain, "capture ready"
    );
    let settings = PlaySettings {
        rate_fps,
        loop_count,
        source_jpeg,
        wait_subscribers: args.wait_subscribers,
        linger: Duration::from_millis(cfg.capture.linger_after_end_ms),
        policy,
    };
    stage::run(&mut *source, &mut port, &settings)?;
    Ok(())
}
