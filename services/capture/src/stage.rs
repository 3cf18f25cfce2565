//! The capture stage's loop as library code, behind a small port: frames (and a landmark
//! source's landmarks) out, the source's life cycle (ready, end of stream) announced. The
//! `mimic-capture` binary implements the port with the transport; the tests below implement it
//! in process.
//!
//! The policy: frames are numbered from 0 across every play of the source; a finite source is
//! paced at `rate_fps` (0: as fast as the frame topic takes them; a camera runs at its own rate)
//! and played `loop_count` times (0: for ever); the last frame of the last play carries the
//! end-of-stream flag; after a finite source (or an error), the end of stream is announced with
//! the last frame published and the port stays open `linger` so that subscribers take what is
//! queued. Unreadable inputs follow `mimic_common::inputs`: a frame that cannot be read (an
//! image file that is corrupt or truncated, a bad landmark record) is skipped with a warning and
//! sends nothing (frame ids stay consecutive); a video that breaks off ends the stream there with
//! a warning; under `--strict` either stops the run; a run that could read nothing fails.

use std::time::{Duration, Instant};

use mimic_common::clock::monotonic_ns;
use mimic_common::inputs::{InputError, InputPolicy, InputTally};
use mimic_common::{FrameHeader, HandLandmarks, PixelFormat, PoseLandmarks, SampleMeta};

use crate::{CaptureError, FrameInfo, RatePacer, Source};

/// What the capture stage's loop gives to the pipeline.
pub trait CapturePort {
    type Error: std::error::Error + 'static;
    /// Largest frame payload (pixels, then the source's JPEG) the frame topic takes; `None`: no
    /// frames are published (a landmark source publishing landmarks only).
    fn frame_capacity(&self) -> Option<usize>;
    /// Publishes a frame whose payload (`header.payload_len()` bytes) `fill` writes in place;
    /// a `fill` error sends nothing and is returned as the inner error.
    fn publish_frame<F>(&mut self, header: FrameHeader, fill: F) -> Result<Result<(), CaptureError>, Self::Error>
    where
        F: FnOnce(&mut [u8]) -> Result<(), CaptureError>;
    /// Whether the recorded landmarks of a landmark source are published (in place of the pose
    /// and hands stages).
    fn publishes_landmarks(&self) -> bool;
    fn publish_landmarks(&mut self, pose: &PoseLandmarks, hands: &HandLandmarks) -> Result<(), Self::Error>;
    /// Subscribers of the first published topic (frames, else poses).
    fn subscriber_count(&self) -> usize;
    /// Announces that the source is ready.
    fn ready(&mut self) -> Result<(), Self::Error>;
    /// Announces the end of the stream; `last_frame` is the last frame published.
    fn end_of_stream(&mut self, last_frame: u64) -> Result<(), Self::Error>;
    /// Whether the process is being stopped.
    fn stop_requested(&self) -> bool;
}

/// How the source is played.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaySettings {
    /// Frames per second of a finite source; 0 = as fast as possible.
    pub rate_fps: f64,
    /// Plays of a finite source; 0 = for ever.
    pub loop_count: u32,
    /// Frames carry the source's own JPEG after their pixels (a recorder storing JPEG keeps it).
    pub source_jpeg: bool,
    /// Wait until the first published topic has this many subscribers before starting.
    pub wait_subscribers: usize,
    /// How long the port stays open after the end of a finite source.
    pub linger: Duration,
    /// Skip unreadable frames with a warning, or stop at the first (`--strict`).
    pub policy: InputPolicy,
}

/// How long [`run`] waits for `wait_subscribers`.
pub const SUBSCRIBER_TIMEOUT: Duration = Duration::from_secs(30);

#[derive(Debug, thiserror::Error)]
pub enum StageError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Source(#[from] CaptureError),
    #[error(transparent)]
    Port(E),
    #[error("only {got} of {wanted} subscribers appeared within {} s", SUBSCRIBER_TIMEOUT.as_secs())]
    Subscribers { got: usize, wanted: usize },
    /// `--strict` met an unreadable input, or nothing could be read.
    #[error(transparent)]
    Input(InputError),
}

/// What a run published.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureSummary {
    /// The last frame published, if any.
    pub last_frame: Option<u64>,
}

/// Announces the source, waits for subscribers, plays the source, then (finite source or
/// error) announces the end of stream and lingers. Returns at the end of a finite source, on
/// a stop request or on the first error.
pub fn run<P: CapturePort>(
    source: &mut dyn Source,
    port: &mut P,
    settings: &PlaySettings,
) -> Result<CaptureSummary, StageError<P::Error>> {
    port.ready().map_err(StageError::Port)?;
    wait_for_subscribers(port, settings.wait_subscribers)?;
    let result = play(source, port, settings);
    let last_frame = match &result {
        Ok(last) => *last,
        Err((last, _)) => *last,
    };
    if source.is_finite() || result.is_err() {
        if let Some(last) = last_frame {
            port.end_of_stream(last).map_err(StageError::Port)?;
            tracing::info!(last_frame = last, "end of stream");
        }
        // Keep the publishers alive a moment so subscribers take what is queued.
        let until = Instant::now() + settings.linger;
        while Instant::now() < until && !port.stop_requested() {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    result.map(|last_frame| CaptureSummary { last_frame }).map_err(|(_, e)| *e)
}

fn wait_for_subscribers<P: CapturePort>(port: &P, wanted: usize) -> Result<(), StageError<P::Error>> {
    if wanted == 0 || (port.frame_capacity().is_none() && !port.publishes_landmarks()) {
        return Ok(());
    }
    let start = Instant::now();
    while port.subscriber_count() < wanted {
        if port.stop_requested() {
            return Ok(());
        }
        if start.elapsed() > SUBSCRIBER_TIMEOUT {
            return Err(StageError::Subscribers { got: port.subscriber_count(), wanted });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// Sleeps `ns` in slices so that a stop request is seen promptly.
fn sleep_ns(ns: u64, stop: impl Fn() -> bool) {
    let until = Instant::now() + Duration::from_nanos(ns);
    loop {
        let now = Instant::now();
        if now >= until || stop() {
            return;
        }
        std::thread::sleep((until - now).min(Duration::from_millis(50)));
    }
}

/// The last frame published, or it with the error that stopped the play (boxed: a play's result
/// is moved on every frame's error path, and the error is large).
type PlayResult<E> = Result<Option<u64>, (Option<u64>, Box<StageError<E>>)>;

/// Plays the source; returns the last frame id published (or it with the error that stopped it).
fn play<P: CapturePort>(source: &mut dyn Source, port: &mut P, settings: &PlaySettings) -> PlayResult<P::Error> {
    let mut tally = InputTally::new(settings.policy);
    let last = play_frames(source, port, settings, &mut tally)?;
    tally.finish().map_err(|e| (last, Box::new(StageError::Input(e))))?;
    Ok(last)
}

/// One frame's outcome.
// Made once per frame and matched at once: a box would cost an allocation per frame.
#[allow(clippy::large_enum_variant)]
enum Step {
    Sent(Option<FrameInfo>),
    /// The frame could not be read (nothing was sent).
    Unreadable(CaptureError),
}

fn play_frames<P: CapturePort>(
    source: &mut dyn Source,
    port: &mut P,
    settings: &PlaySettings,
    tally: &mut InputTally,
) -> PlayResult<P::Error> {
    let loop_count = settings.loop_count;
    let mut pacer = RatePacer::new(if source.is_finite() { settings.rate_fps } else { 0.0 });
    let mut frame_id: u64 = 0;
    let mut last: Option<u64> = None;
    let mut play_index: u32 = 0;
    let per_play = source.frame_count();
    let mut in_play: u64 = 0;
    loop {
        if port.stop_requested() {
            tracing::info!("stopping on request");
            return Ok(last);
        }
        let size = match source.peek_size() {
            Ok(size) => size,
            // A video that breaks off: what was decoded before the break was sent.
            Err(e) => {
                tally
                    .skip(format!("the rest of the source after frame {in_play} of play {}", play_index + 1), &e)
                    .map_err(|e| (last, Box::new(StageError::Input(e))))?;
                return Ok(last);
            }
        };
        let Some((width, height)) = size else {
            play_index += 1;
            if !source.is_finite() || (loop_count != 0 && play_index >= loop_count) {
                return Ok(last);
            }
            source.rewind().map_err(|e| (last, Box::new(e.into())))?;
            in_play = 0;
            continue;
        };
        sleep_ns(pacer.wait_ns(monotonic_ns()), || port.stop_requested());
        if port.stop_requested() {
            return Ok(last);
        }
        let is_last_play = loop_count != 0 && play_index + 1 >= loop_count;
        // (When the last frame of the play turns out unreadable, no frame carries the flag; the
        // end-of-stream event below still names the last frame sent.)
        let end_of_stream = source.is_finite() && is_last_play && per_play.is_some_and(|n| in_play + 1 >= n);
        let capture_ns = monotonic_ns();
        // A file's frame at its place in the file, a camera's at its capture.
        let media_ns = if source.is_finite() {
            mimic_common::clock::media_ns(frame_id, source.nominal_fps().unwrap_or(settings.rate_fps))
        } else {
            capture_ns
        };
        let header = FrameHeader {
            frame_id,
            capture_ns,
            media_ns,
            width,
            height,
            stride: width * 3,
            pixel_format: PixelFormat::Rgb8 as u32,
            end_of_stream: end_of_stream as u8,
            ..FrameHeader::default()
        };
        in_play += 1;
        let step = match send_frame(source, port, settings, header) {
            Ok(step) => step,
            Err(e) => return Err((last, Box::new(StageError::Port(e)))),
        };
        let info = match step {
            Step::Sent(info) => info,
            Step::Unreadable(e) => {
                source.skip_frame();
                tally.skip(format!("frame {frame_id}"), &e).map_err(|e| (last, Box::new(StageError::Input(e))))?;
                continue;
            }
        };
        tally.read_one();
        if let (true, Some(landmarks)) = (port.publishes_landmarks(), info.and_then(|i| i.landmarks)) {
            // A landmark file's own timestamps, where it has them.
            let media_ns = match landmarks.pose.meta.media_ns {
                0 => media_ns,
                recorded => recorded,
            };
            let meta = SampleMeta { frame_id, capture_ns, received_ns: capture_ns, published_ns: 0, media_ns };
            let mut pose = landmarks.pose;
            pose.meta = meta;
            let mut hands = landmarks.hands;
            hands.meta = meta;
            port.publish_landmarks(&pose, &hands).map_err(|e| (last, Box::new(StageError::Port(e))))?;
        }
        last = Some(frame_id);
        frame_id += 1;
    }
}

/// Reads the source's next frame and sends it (its pixels decoded into the loaned slot, after
/// them its source JPEG), or its landmarks alone when it has no pixels to send.
fn send_frame<P: CapturePort>(
    source: &mut dyn Source,
    port: &mut P,
    settings: &PlaySettings,
    header: FrameHeader,
) -> Result<Step, P::Error> {
    let frame_id = header.frame_id;
    let Some(capacity) = port.frame_capacity().filter(|_| source.next_has_pixels()) else {
        return Ok(match source.read_without_pixels() {
            Ok(info) => Step::Sent(Some(info)),
            Err(e) => Step::Unreadable(e),
        });
    };
    let pixels_len = header.pixels_len();
    let jpeg_len = if settings.source_jpeg {
        match source.next_source_jpeg() {
            Ok(Some(jpeg)) if pixels_len + jpeg.len() <= capacity => jpeg.len(),
            Ok(_) => 0,
            Err(e) => return Ok(Step::Unreadable(e)),
        }
    } else {
        0
    };
    let header = FrameHeader { source_jpeg_len: jpeg_len as u32, ..header };
    let mut info = None;
    let sent = port.publish_frame(header, |dst| {
        let (pixels, jpeg_slot) = dst.split_at_mut(pixels_len);
        if jpeg_len > 0 {
            // The same bytes as above: the source holds them until read_into.
            match source.next_source_jpeg()? {
                Some(jpeg) if jpeg.len() == jpeg_len => jpeg_slot.copy_from_slice(jpeg),
                _ => {
                    return Err(CaptureError::Invalid {
                        source_name: "capture".into(),
                        reason: format!("frame {frame_id}: the source's JPEG changed before it was sent"),
                    })
                }
            }
        }
        source.read_into(pixels).map(|i| info = Some(i))
    })?;
    Ok(match sent {
        Ok(()) => Step::Sent(info),
        Err(e) => Step::Unreadable(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ImageSource;

    /// An in-process port: frames are written into buffers as the transport's slots are.
    #[derive(Default)]
    struct CollectingPort {
        frames: Vec<(FrameHeader, Vec<u8>)>,
        events: Vec<String>,
    }

    impl CapturePort for CollectingPort {
        type Error = std::convert::Infallible;
        fn frame_capacity(&self) -> Option<usize> {
            Some(1 << 20)
        }
        fn publish_frame<F>(&mut self, header: FrameHeader, fill: F) -> Result<Result<(), CaptureError>, Self::Error>
        where
            F: FnOnce(&mut [u8]) -> Result<(), CaptureError>,
        {
            let mut slot = vec![0u8; header.payload_len()];
            Ok(fill(&mut slot).map(|()| {
                self.events.push(format!("frame {}", header.frame_id));
                self.frames.push((header, slot));
            }))
        }
        fn publishes_landmarks(&self) -> bool {
            false
        }
        fn publish_landmarks(&mut self, _: &PoseLandmarks, _: &HandLandmarks) -> Result<(), Self::Error> {
            unreachable!("an image source has no landmarks")
        }
        fn subscriber_count(&self) -> usize {
            1
        }
        fn ready(&mut self) -> Result<(), Self::Error> {
            self.events.push("ready".into());
            Ok(())
        }
        fn end_of_stream(&mut self, last_frame: u64) -> Result<(), Self::Error> {
            self.events.push(format!("end {last_frame}"));
            Ok(())
        }
        fn stop_requested(&self) -> bool {
            false
        }
    }

    /// Three small PNGs (4x2, each a different grey), in a temporary folder.
    fn images(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
        (0..3u8)
            .map(|k| {
                let path = dir.join(format!("f{k}.png"));
                image::RgbImage::from_pixel(4, 2, image::Rgb([10 * k, 1, 2])).save(&path).unwrap();
                path
            })
            .collect()
    }

    fn settings(loop_count: u32) -> PlaySettings {
        PlaySettings {
            rate_fps: 0.0,
            loop_count,
            source_jpeg: false,
            wait_subscribers: 1,
            linger: Duration::ZERO,
            policy: InputPolicy::SKIP,
        }
    }

    #[test]
    fn two_plays_number_frames_across_plays_and_flag_only_the_last() {
        let dir = tempfile::tempdir().unwrap();
        let mut source = ImageSource::open(images(dir.path()), InputPolicy::SKIP).unwrap();
        let mut port = CollectingPort::default();
        let summary = run(&mut source, &mut port, &settings(2)).unwrap();
        assert_eq!(summary.last_frame, Some(5));
        let ids: Vec<u64> = port.frames.iter().map(|(h, _)| h.frame_id).collect();
        assert_eq!(ids, (0..6).collect::<Vec<_>>());
        let flags: Vec<u8> = port.frames.iter().map(|(h, _)| h.end_of_stream).collect();
        assert_eq!(flags, vec![0, 0, 0, 0, 0, 1]);
        // Ready first, the end (naming the last frame) after the last frame.
        assert_eq!(port.events.first().map(String::as_str), Some("ready"));
        assert_eq!(port.events.last().map(String::as_str), Some("end 5"));
        for (k, (h, px)) in port.frames.iter().enumerate() {
            assert_eq!((h.width, h.height, h.stride, h.source_jpeg_len), (4, 2, 12, 0));
            assert_eq!(&px[..3], &[10 * (k % 3) as u8, 1, 2], "frame {k}'s pixels");
            assert!(h.capture_ns > 0);
            // Media time: the frame's place in the source at the play rate (0: 30 fps), across plays.
            assert_eq!(h.media_ns, (k as u64 + 1) * 33_333_000);
        }
    }

    #[test]
    fn a_frame_that_cannot_be_decoded_is_skipped_with_ids_kept_consecutive_and_strict_stops_at_it() {
        let dir = tempfile::tempdir().unwrap();
        let paths = images(dir.path());
        let mut source = ImageSource::open(paths.clone(), InputPolicy::SKIP).unwrap();
        std::fs::write(&paths[1], b"no longer a png").unwrap();
        let mut port = CollectingPort::default();
        let summary = run(&mut source, &mut port, &settings(2)).unwrap();
        // f1 is skipped in both plays; the others go out as frames 0..3, the last flagged.
        assert_eq!(port.events, vec!["ready", "frame 0", "frame 1", "frame 2", "frame 3", "end 3"]);
        assert_eq!(summary.last_frame, Some(3));
        let firsts: Vec<u8> = port.frames.iter().map(|(_, px)| px[0]).collect();
        assert_eq!(firsts, vec![0, 20, 0, 20]);
        assert_eq!(port.frames.last().unwrap().0.end_of_stream, 1);

        let paths = images(dir.path());
        let mut source = ImageSource::open(paths.clone(), InputPolicy::SKIP).unwrap();
        let mut port = CollectingPort::default();
        let strict = PlaySettings { policy: InputPolicy::STRICT, ..settings(1) };
        std::fs::write(&paths[1], b"no longer a png").unwrap();
        let err = run(&mut source, &mut port, &strict).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, StageError::Input(InputError::Strict { .. })), "{err:?}");
        assert!(text.contains("frame 1") && text.contains("f1.png") && text.contains("--strict"), "{text}");
        assert_eq!(port.events, vec!["ready", "frame 0", "end 0"]);
    }

    #[test]
    fn a_source_whose_every_frame_is_unreadable_fails_the_run() {
        let dir = tempfile::tempdir().unwrap();
        let paths = images(dir.path());
        let mut source = ImageSource::open(paths.clone(), InputPolicy::SKIP).unwrap();
        for p in &paths {
            std::fs::write(p, b"no longer a png").unwrap();
        }
        let mut port = CollectingPort::default();
        let err = run(&mut source, &mut port, &settings(1)).unwrap_err();
        assert!(matches!(err, StageError::Input(InputError::NothingRead { skipped: 3, .. })), "{err:?}");
        assert_eq!(port.events, vec!["ready"]);
    }
}
