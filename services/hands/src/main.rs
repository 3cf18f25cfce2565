//! `mimic-hands`: MediaPipe Hands on every frame of the pipeline (the newest when busy), publishing
//! HandLandmarks. Runs beside `mimic-pose` on the same frames.
//!
//! With `[from_pose]` enabled (in video mode only with `in_video`) it also follows the pose topic: when a frame has fewer than
//! `max_num_hands` hands, the frame's pose (waited for at most `max_pose_wait_ms`) gives the
//! missing hands as MediaPipe Holistic finds them, added to the frame and tracked from then on
//! (video mode); when only an earlier pose (within two frame periods) came in time, its hand ROIs
//! are seeded for the next frame instead.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use mimic_common::samples::{FrameHeader, HandLandmarks, PoseLandmarks};
use mimic_hands::frame_budget::FrameBudget;
use mimic_hands::pose_feed::PoseFeed;
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};
use mimic_transport::service::PipelineArgs;
use mimic_transport::SampleSubscriber;
use mimic_transport::{serve_frames, Stage, Transport};

#[derive(Parser)]
#[command(name = "mimic-hands", version, about = "Hands stage: frames -> MediaPipe Hands landmarks")]
struct Args {
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Hands model settings.
    #[arg(long, default_value_os_t = mimic_common::config::config_dir().join("hands.toml"))]
    hands_config: PathBuf,
}

fn main() -> std::process::ExitCode {
    mimic_transport::service::init_logging();
    mimic_transport::service::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let cfg = args.pipeline.load()?;
    let hands_cfg = HandsConfig::load(&args.hands_config)?;
    let mut estimator =
        HandEstimator::new(&hands_cfg).context("loading the hand models (run the set-up: scripts/setup.sh)")?;
    let transport = Transport::open(&cfg, "hands").context("joining the pipeline")?;
    let from_pose = hands_cfg.hands_from_pose_in_service();
    let pose_sub = if from_pose {
        Some(transport.sample_subscriber::<PoseLandmarks>(&cfg.topics.pose, cfg.ipc.sample_queue)?)
    } else {
        None
    };
    // Every frame: the frame's pose is waited for as long as a publisher waits for a subscriber.
    let max_wait = match cfg.ipc.every_frame {
        true => mimic_transport::EVERY_FRAME_STALL_TIMEOUT,
        false => Duration::from_millis(hands_cfg.from_pose.max_pose_wait_ms),
    };
    let mut feed = PoseFeed::new();
    // Live, a short CPU makes the stage run on every n-th frame (frame_budget); every frame: never.
    let max_stride = if cfg.ipc.every_frame { 1 } else { hands_cfg.max_frame_stride };
    let mut budget = FrameBudget::new(max_stride);
    // The landmark threads actually running (landmark_workers resolved, "auto" by the CPUs).
    tracing::info!(
        domain = %cfg.ipc.domain,
        from_pose,
        landmark_threads = estimator.landmark_threads(),
        cpus = mimic_hands::config::available_cpus(),
        landmark_precision = %hands_cfg.landmark_precision.describe(hands_cfg.mode == mimic_hands::RunMode::Video),
        max_frame_stride = max_stride,
        every_frame = cfg.ipc.every_frame,
        cpu = %mimic_vision::cpu::host().summary(),
        "hands ready"
    );
    // One frame's hands: the palm path, then (with `[from_pose]` in the service) the frame's pose.
    let mut detect = |view: ImageView<'_>, header: &FrameHeader| -> Result<HandLandmarks> {
        let Some(sub) = &pose_sub else { return Ok(estimator.process(view, header.media_ns)?) };
        let mut hands = estimator.process_all(view)?;
        if hands.len() < hands_cfg.max_num_hands {
            match pose_for(sub, &mut feed, header.frame_id, header.capture_ns, max_wait)? {
                // This frame's pose: its hands join this frame (and are tracked in video mode).
                Some(p) if p.meta.frame_id == header.frame_id => {
                    estimator.add_hands_from_pose(view, &p, &mut hands)?;
                }
                // A recent earlier pose: its ROIs are tried on the next frame (video mode).
                Some(p) if hands_cfg.mode == RunMode::Video => {
                    let seeded = estimator.seed_from_pose(view, &p)?;
                    tracing::debug!(frame = header.frame_id, pose_frame = p.meta.frame_id, seeded, "hand ROIs seeded");
                }
                _ => {}
            }
        }
        Ok(HandEstimator::sample(&hands, header.width, header.height))
    };
    let stats = serve_frames(
        &transport,
        Stage::Hands,
        &cfg.topics.hands,
        |header, pixels| -> Result<_> {
            if !budget.is_due(header.frame_id, header.capture_ns) {
                return Ok(None);
            }
            let started = Instant::now();
            let view = ImageView::new(pixels, header.width, header.height, header.stride as usize)?;
            let mut sample = detect(view, header)?;
            let stride = budget.processed(header.frame_id, started.elapsed().as_nanos() as u64);
            sample.frame_stride = stride;
            Ok(Some(sample))
        },
        |header, e| tracing::warn!(frame = header.frame_id, "hands failed: {e}"),
    )?;
    tracing::info!(
        processed = stats.processed,
        skipped = stats.skipped,
        shed = stats.shed,
        failed = stats.failed,
        "hands stopped"
    );
    Ok(())
}

/// The pose to take hands from for the frame `frame_id` captured at `capture_ns`: everything
/// queued is taken, then the same frame's pose is waited for at most `max_wait`; the newest
/// pose is used if recent enough (`PoseFeed::for_frame`).
fn pose_for(
    sub: &SampleSubscriber<PoseLandmarks>,
    feed: &mut PoseFeed,
    frame_id: u64,
    capture_ns: u64,
    max_wait: Duration,
) -> Result<Option<PoseLandmarks>> {
    while let Some(p) = sub.receive()? {
        feed.offer(p);
    }
    let deadline = Instant::now() + max_wait;
    while !feed.covers(frame_id) {
        let left = deadline.saturating_duration_since(Instant::now());
        match (left.is_zero(), sub.receive_timeout(left)?) {
            (false, Some(p)) => feed.offer(p),
            _ => break,
        }
    }
    Ok(feed.for_frame(capture_ns).copied())
}
