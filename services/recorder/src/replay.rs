//! Publishes a recording's topics back onto the pipeline, in log-time order, at the recorded
//! pace (scaled) or as fast as possible. Landmarks, angles, goals and robot state are delivered
//! losslessly: a subscriber with a full queue holds the replay back (iceoryx2's blocking
//! delivery). Frames are not held back: the perception stages take the newest frame by design. Samples go out byte-for-byte as recorded except for the
//! stamps: capture/received stamps are shifted by one constant (so latencies stay meaningful
//! in a new recording) and the publish stamp is the new one.

use std::time::Duration;

use mimic_common::clock::monotonic_ns;
use mimic_common::config::ImageEncoding;
use mimic_common::{ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};
use mimic_transport::{self, Delivery, FramePublisher, MetaSample, SamplePublisher, Stage, StageEventKind, Transport};

use crate::reader::{RecordedImage, Recording};
use crate::{AnySample, RecordingError, TopicKind};

type Result<T, E = RecordingError> = std::result::Result<T, E>;

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub topics: Vec<TopicKind>,
    /// Speed factor over the recorded pace; None = as fast as possible.
    pub speed: Option<f64>,
    /// Wait until this many subscribers are on the first replayed topic before starting.
    pub wait_subscribers: usize,
    /// Keep the publishers this long after the last sample so queued samples are taken.
    pub linger: Duration,
    /// A sample subscriber that takes nothing for this long (its queue full) fails the replay.
    pub stall_timeout: Duration,
}

#[derive(Debug, Clone, Default)]
pub struct ReplaySummary {
    pub published: std::collections::BTreeMap<String, u64>,
    pub last_frame_id: Option<u64>,
    /// Sample sends that missed a subscriber (0 when the replay was lossless).
    pub undelivered: u64,
}

/// After waking the subscribers, the time they get to attach to the replay's queues (they do
/// within one pass of their loop; a subscriber still busy after it can lose the first samples,
/// which [`ReplaySummary::undelivered`] then counts).
const CONNECT_GRACE: Duration = Duration::from_millis(100);

/// The topics replayed when none are named: what the source side published.
pub const DEFAULT_TOPICS: [TopicKind; 3] = [TopicKind::Frames, TopicKind::Pose, TopicKind::Hands];

struct Publishers {
    frames: Option<FramePublisher>,
    pose: Option<SamplePublisher<PoseLandmarks>>,
    hands: Option<SamplePublisher<HandLandmarks>>,
    angles: Option<SamplePublisher<ArmAngles>>,
    goals: Option<SamplePublisher<MotorGoals>>,
    state: Option<SamplePublisher<RobotState>>,
}

fn shifted<T: MetaSample>(mut s: T, shift_ns: i128) -> T {
    let m = s.meta_mut();
    let sh = |v: u64| if v == 0 { 0 } else { (v as i128 + shift_ns).max(0) as u64 };
    m.capture_ns = sh(m.capture_ns);
    m.received_ns = sh(m.received_ns);
    s
}

/// A recorded frame as replay sends it.
struct ReplayImage {
    width: u32,
    height: u32,
    /// RGB8 pixels, then `jpeg_len` bytes of the recorded JPEG.
    payload: Vec<u8>,
    jpeg_len: u32,
}

pub fn replay(transport: &Transport, rec: &Recording, opts: &ReplayOptions) -> Result<ReplaySummary> {
    let cfg = transport.config();
    let wanted = |k: TopicKind| opts.topics.contains(&k) && rec.of_kind(k).next().is_some();
    if opts.topics.contains(&TopicKind::Control) {
        return Err(RecordingError::ControlNotReplayed);
    }
    if opts.topics.contains(&TopicKind::Bridge) {
        return Err(RecordingError::BridgeNotReplayed);
    }
    let frames_wanted = wanted(TopicKind::Frames);
    if frames_wanted && rec.images.is_empty() {
        return Err(RecordingError::NoImages);
    }
    // Decoded once up front, by capture stamp (a frame whose image was not recorded is skipped).
    // A recorded JPEG goes out after the pixels as the frame's source JPEG when a recorder
    // would store JPEG, as capture sends a JPEG file's: re-recording keeps the very bytes.
    let carry_jpeg = cfg.recorder.image_encoding == ImageEncoding::Jpeg;
    let images: std::collections::HashMap<u64, ReplayImage> = if frames_wanted {
        rec.images
            .iter()
            .zip(&rec.image_capture_ns)
            .map(|(i, &t)| {
                i.to_rgb8().map(|(width, height, mut payload)| {
                    let jpeg_len = match i {
                        RecordedImage::Jpeg(jpeg)
                            if carry_jpeg && payload.len() + jpeg.len() <= cfg.capture.max_frame_bytes =>
                        {
                            payload.extend_from_slice(jpeg);
                            jpeg.len() as u32
                        }
                        _ => 0,
                    };
                    (t, ReplayImage { width, height, payload, jpeg_len })
                })
            })
            .collect::<Result<_>>()?
    } else {
        Default::default()
    };
    let max_bytes = images.values().map(|i| i.payload.len()).max().unwrap_or(0);
    // Lossless: a subscriber whose queue is full holds the replay back (at any speed; as fast
    // as possible then means as fast as the slowest subscriber), one that stalls fails it.
    let delivery = Delivery::WaitWhenFull { stall_timeout: opts.stall_timeout };
    let pubs = Publishers {
        frames: if frames_wanted {
            Some(transport.frame_publisher(max_bytes).map_err(RecordingError::FrameTopic)?)
        } else {
            None
        },
        pose: if wanted(TopicKind::Pose) {
            Some(transport.sample_publisher_with(&cfg.topics.pose, delivery)?)
        } else {
            None
        },
        hands: if wanted(TopicKind::Hands) {
            Some(transport.sample_publisher_with(&cfg.topics.hands, delivery)?)
        } else {
            None
        },
        angles: if wanted(TopicKind::Angles) {
            Some(transport.sample_publisher_with(&cfg.topics.angles, delivery)?)
        } else {
            None
        },
        goals: if wanted(TopicKind::Goals) {
            Some(transport.sample_publisher_with(&cfg.topics.goals, delivery)?)
        } else {
            None
        },
        state: if wanted(TopicKind::RobotState) {
            Some(transport.sample_publisher_with(&cfg.topics.robot_state, delivery)?)
        } else {
            None
        },
    };
    let control = transport.control_publisher(Stage::Replay)?;
    let selected: Vec<_> = rec.samples.iter().filter(|s| opts.topics.contains(&s.sample.kind())).collect();
    if selected.is_empty() {
        return Err(RecordingError::NoTopics {
            wanted: opts.topics.iter().map(|t| t.name().to_string()).collect(),
            has: rec.channel_counts.keys().cloned().collect(),
        });
    }
    control.send(StageEventKind::Ready, 0)?;
    if opts.wait_subscribers > 0 {
        let count = || {
            pubs.frames
                .as_ref()
                .map(|p| p.subscriber_count())
                .or(pubs.pose.as_ref().map(|p| p.subscriber_count()))
                .unwrap_or(opts.wait_subscribers)
        };
        let start = std::time::Instant::now();
        while count() < opts.wait_subscribers && !mimic_transport::shutdown_requested() {
            if start.elapsed() > Duration::from_secs(30) {
                return Err(RecordingError::Subscribers { got: count(), wanted: opts.wait_subscribers });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    // Let every subscriber attach to the new publishers' queues before the first sample.
    for p in [
        pubs.pose.as_ref().map(|p| p.wake_subscribers()),
        pubs.hands.as_ref().map(|p| p.wake_subscribers()),
        pubs.angles.as_ref().map(|p| p.wake_subscribers()),
        pubs.goals.as_ref().map(|p| p.wake_subscribers()),
        pubs.state.as_ref().map(|p| p.wake_subscribers()),
    ]
    .into_iter()
    .flatten()
    {
        p?;
    }
    std::thread::sleep(CONNECT_GRACE);
    let listeners = [
        pubs.frames.as_ref().map(|p| p.subscriber_count()),
        pubs.pose.as_ref().map(|p| p.subscriber_count()),
        pubs.hands.as_ref().map(|p| p.subscriber_count()),
        pubs.angles.as_ref().map(|p| p.subscriber_count()),
        pubs.goals.as_ref().map(|p| p.subscriber_count()),
        pubs.state.as_ref().map(|p| p.subscriber_count()),
    ];
    if listeners.iter().flatten().all(|n| *n == 0) {
        return Err(RecordingError::NoSubscribers {
            domain: cfg.ipc.domain.clone(),
            topics: opts.topics.iter().filter(|k| wanted(**k)).map(|k| k.name().to_string()).collect(),
        });
    }

    let t0 = selected[0].log_time;
    let start_ns = monotonic_ns();
    let shift_ns = start_ns as i128 - t0 as i128;
    let mut frames_without_image = 0u64;
    let mut summary = ReplaySummary::default();
    let mut bump = |k: TopicKind| *summary.published.entry(k.name().to_string()).or_default() += 1;
    let mut last_frame = None;
    for s in &selected {
        if mimic_transport::shutdown_requested() {
            tracing::info!("replay stopped on request");
            break;
        }
        if let Some(speed) = opts.speed {
            let due = start_ns + ((s.log_time - t0) as f64 / speed) as u64;
            loop {
                let now = monotonic_ns();
                if now >= due || mimic_transport::shutdown_requested() {
                    break;
                }
                std::thread::sleep(Duration::from_nanos((due - now).min(50_000_000)));
            }
        }
        match s.sample {
            AnySample::Frame(h) => {
                let Some(p) = &pubs.frames else { continue };
                let Some(image) = images.get(&h.capture_ns) else {
                    frames_without_image += 1;
                    continue;
                };
                let header = FrameHeader {
                    width: image.width,
                    height: image.height,
                    stride: image.width * 3,
                    pixel_format: mimic_common::PixelFormat::Rgb8 as u32,
                    capture_ns: (h.capture_ns as i128 + shift_ns).max(0) as u64,
                    source_jpeg_len: image.jpeg_len,
                    ..h
                };
                p.publish_copy(header, &image.payload)?;
                last_frame = Some(h.frame_id);
                bump(TopicKind::Frames);
            }
            AnySample::Pose(v) => {
                if let Some(p) = &pubs.pose {
                    p.publish(&shifted(v, shift_ns))?;
                    last_frame = last_frame.max(Some(v.meta.frame_id));
                    bump(TopicKind::Pose);
                }
            }
            AnySample::Hands(v) => {
                if let Some(p) = &pubs.hands {
                    p.publish(&shifted(v, shift_ns))?;
                    bump(TopicKind::Hands);
                }
            }
            AnySample::Angles(v) => {
                if let Some(p) = &pubs.angles {
                    p.publish(&shifted(v, shift_ns))?;
                    bump(TopicKind::Angles);
                }
            }
            AnySample::Goals(v) => {
                if let Some(p) = &pubs.goals {
                    p.publish(&shifted(v, shift_ns))?;
                    bump(TopicKind::Goals);
                }
            }
            AnySample::RobotState(v) => {
                if let Some(p) = &pubs.state {
                    p.publish(&shifted(v, shift_ns))?;
                    bump(TopicKind::RobotState);
                }
            }
            AnySample::Control(_) | AnySample::Bridge(_) => {}
        }
    }
    summary.last_frame_id = last_frame;
    if frames_without_image > 0 {
        tracing::warn!(frames_without_image, "frames whose image the recorder had dropped were skipped");
    }
    summary.undelivered = [
        pubs.pose.as_ref().map(|p| p.undelivered()),
        pubs.hands.as_ref().map(|p| p.undelivered()),
        pubs.angles.as_ref().map(|p| p.undelivered()),
        pubs.goals.as_ref().map(|p| p.undelivered()),
        pubs.state.as_ref().map(|p| p.undelivered()),
    ]
    .into_iter()
    .flatten()
    .sum();
    if summary.undelivered > 0 {
        tracing::warn!(undelivered = summary.undelivered, "some samples did not reach every subscriber");
    }
    if let Some(last) = last_frame {
        control.send(StageEventKind::EndOfStream, last)?;
    }
    let until = std::time::Instant::now() + opts.linger;
    while std::time::Instant::now() < until && !mimic_transport::shutdown_requested() {
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(summary)
}
