//! [`serve_frames`]: the loop of a stage that turns each frame into one sample (pose, hands).

use std::time::Duration;

use mimic_common::FrameHeader;

use crate::control::Stage;
use crate::end_of_stream::EndOfStreamWatch;
use crate::error::Result;
use crate::node::Transport;
use crate::sample::MetaSample;
use crate::waiter::{Waiter, Wake};

/// Counts of a [`serve_frames`] run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStageStats {
    pub processed: u64,
    /// Frames skipped because a newer one was already queued (the stage was busy).
    pub skipped: u64,
    /// Frames the stage chose not to process (`process` returned `None`).
    pub shed: u64,
    pub failed: u64,
}

/// The loop of a stage that turns each frame into one sample: blocks for frames, takes the
/// newest (older queued ones are skipped and counted; with `ipc.every_frame` every frame in
/// order), calls `process` on the pixels in shared memory, stamps the sample's meta (frame id,
/// capture, media, received) and publishes it on `output_topic`. `process` returning `None`
/// publishes nothing for the frame (a stage shedding work, counted as `shed`); an error is
/// logged by the caller's closure and skips the frame; with `ipc.every_frame` the frame gets an
/// empty sample (`T::default()`: nothing found) instead, so that every frame has an output
/// downstream stages can wait for. Returns at SIGINT/SIGTERM.
pub fn serve_frames<T: MetaSample + Default, E: std::fmt::Display>(
    transport: &Transport,
    stage: Stage,
    output_topic: &str,
    mut process: impl FnMut(&FrameHeader, &[u8]) -> std::result::Result<Option<T>, E>,
    mut on_error: impl FnMut(&FrameHeader, E),
) -> Result<FrameStageStats> {
    let frames = transport.frame_subscriber(transport.config().ipc.frame_queue)?;
    let output = transport.sample_publisher::<T>(output_topic)?;
    let eos = EndOfStreamWatch::new(transport, stage, Duration::from_millis(500))?;
    let waiter = Waiter::new()?;
    let _g = [waiter.attach(frames.listener())?, waiter.attach(eos.listener())?];
    eos.send_ready()?;
    let every_frame = transport.config().ipc.every_frame;
    let mut stats = FrameStageStats::default();
    loop {
        let wake = waiter.wait_for(&[&frames, &eos], Duration::from_millis(200))?;
        if wake == Wake::Shutdown {
            return Ok(stats);
        }
        eos.poll()?;
        let next = if every_frame { frames.receive()?.map(|f| (f, 0)) } else { frames.receive_latest()? };
        let Some((frame, skipped)) = next else {
            if wake == Wake::Timeout {
                eos.on_idle()?;
            }
            continue;
        };
        let received_ns = mimic_common::clock::monotonic_ns();
        stats.skipped += skipped;
        let header = *frame.user_header();
        // The pixels only: a source JPEG after them is for the recorder.
        let len = header.pixels_len().min(frame.payload().len());
        let result = process(&header, &frame.payload()[..len]);
        let result = match result {
            Err(e) if every_frame => {
                stats.failed += 1;
                on_error(&header, e);
                Ok(Some(T::default()))
            }
            r => r,
        };
        match result {
            Ok(None) => {
                drop(frame);
                stats.shed += 1;
            }
            Ok(Some(mut sample)) => {
                drop(frame); // the slot goes back before we publish
                let meta = sample.meta_mut();
                meta.frame_id = header.frame_id;
                meta.capture_ns = header.capture_ns;
                meta.media_ns = header.media_ns;
                meta.received_ns = received_ns;
                output.publish(&sample)?;
                stats.processed += 1;
            }
            Err(e) => {
                drop(frame);
                stats.failed += 1;
                on_error(&header, e);
            }
        }
        if header.end_of_stream != 0 {
            eos.end_seen_in_frame(header.frame_id)?;
        } else {
            eos.after_output(header.frame_id)?;
        }
    }
}
