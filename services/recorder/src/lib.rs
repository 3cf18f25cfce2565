//! Recording, replay and profiling of the pipeline's topics, in MCAP.
//!
//! One session = one MCAP file (zstd chunks). Per pipeline topic it holds:
//! - a raw channel `/raw/<topic>` with the fixed-layout sample's bytes exactly as they travelled
//!   (encoding [`RAW_ENCODING`]; channel metadata names the type and its size), so that replay
//!   publishes bit-identical samples and the profile reads every stage's stamps;
//! - a view for Foxglove: frames as `foxglove.CompressedImage` (JPEG: the source's own where
//!   capture sent it with the frame, else encoded here) or `foxglove.RawImage` (lossless),
//!   landmarks as `foxglove.ImageAnnotations` over the image and the pose as a 3D
//!   `foxglove.SceneUpdate`, angles/goals/robot state as JSON with a JSON schema.
//!
//! MCAP log time = the sample's publish stamp; the messages' own timestamps = capture time.
//! Session metadata: the pipeline config, versions, the models' pinned sha256, and at the end
//! the recorder's counts (received, written, dropped).

pub mod profile;
pub mod reader;
pub mod record;
pub mod replay;
pub mod view_channels;
pub mod views;
pub mod writer;

use mimic_common::{ArmAngles, BridgeReceipt, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};
use mimic_transport::{MetaSample, StageEvent, TransportError};

/// Message encoding of the raw channels: the sample's `#[repr(C)]` bytes (little endian, as in
/// shared memory).
pub const RAW_ENCODING: &str = "mimic.sample.v1";
/// MCAP profile string of our recordings.
pub const MCAP_PROFILE: &str = "mimic";

/// What failed reading, writing, recording or replaying a session; the underlying error (the MCAP
/// layer's, the file system's, the transport's, protobuf's, libjpeg's) is the source.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot open recording {path}: {source}")]
    Io { path: String, source: std::io::Error },
    /// The MCAP layer cannot read on.
    #[error("recording {path} is truncated or corrupt (after {messages} readable messages): {source}")]
    Corrupt { path: String, messages: usize, source: mcap::McapError },
    /// A message reads, but its bytes are not what its channel says.
    #[error("recording {path} is truncated or corrupt (after {messages} readable messages): {reason}")]
    BadMessage { path: String, messages: usize, reason: String },
    #[error("recording {path} is truncated or corrupt (after {messages} readable messages): {topic}: {source}")]
    Decode { path: String, messages: usize, topic: String, source: prost::DecodeError },
    #[error("recording {path}: {reason}")]
    Invalid { path: String, reason: String },
    #[error("recorded JPEG does not decode: {source}")]
    JpegDecode { source: std::io::Error },
    /// The MCAP layer cannot write.
    #[error("writing recording {path}: {source}")]
    Write { path: String, source: mcap::McapError },
    #[error("writing recording {path}: cannot create folder {dir}: {source}")]
    CreateDir { path: String, dir: String, source: std::io::Error },
    #[error("writing recording {path}: cannot create: {source}")]
    Create { path: String, source: std::io::Error },
    /// Flushing or syncing the finished file.
    #[error("writing recording {path}: {source}")]
    Flush { path: String, source: std::io::Error },
    #[error("writing recording {path}: encoding {topic}: {source}")]
    Encode { path: String, topic: &'static str, source: prost::EncodeError },
    /// A sample's Foxglove view (or a view channel's schema) does not encode.
    #[error("writing recording {path}: {source}")]
    View { path: String, source: view_channels::ViewError },
    #[error("writing recording {path}: JPEG encoding of frame {frame_id}: {source}")]
    JpegEncode { path: String, frame_id: u64, source: std::io::Error },
    /// What the writer was given does not fit (a frame's bytes against its header).
    #[error("writing recording {path}: {reason}")]
    Rejected { path: String, reason: String },
    #[error("joining the pipeline")]
    Join(#[source] TransportError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("starting the writer thread")]
    WriterThread(#[source] std::io::Error),
    #[error("the writer thread panicked")]
    WriterPanicked,
    #[error("the control topic is not replayed (replay announces its own start and end)")]
    ControlNotReplayed,
    #[error("the bridge topic is not replayed (it records what a bridge received, not a stage's output)")]
    BridgeNotReplayed,
    #[error("the recording has frame headers but no images to replay")]
    NoImages,
    #[error("frame topic")]
    FrameTopic(#[source] TransportError),
    #[error("the recording holds none of the topics {} (it has {}); pick some with --topics", wanted.join(", "), has.join(", "))]
    NoTopics { wanted: Vec<String>, has: Vec<String> },
    #[error("only {got} of {wanted} subscribers appeared within 30 s")]
    Subscribers { got: usize, wanted: usize },
    /// Nothing subscribes to what the replay would publish: it would do none of its work.
    #[error(
        "nothing in domain {domain:?} subscribes to {}: start the stages that take them first (e.g. `mimic launch --only \
         reconstruct,motors,recorder` for pose and hands), or pass the pipeline's --domain",
        topics.join(", ")
    )]
    NoSubscribers { domain: String, topics: Vec<String> },
}

/// The pipeline topics a session records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TopicKind {
    Frames,
    Pose,
    Hands,
    Angles,
    Goals,
    RobotState,
    Control,
    /// What the bridge knows of each sample it imported from another host.
    Bridge,
}

impl TopicKind {
    pub const ALL: [TopicKind; 8] = [
        TopicKind::Frames,
        TopicKind::Pose,
        TopicKind::Hands,
        TopicKind::Angles,
        TopicKind::Goals,
        TopicKind::RobotState,
        TopicKind::Control,
        TopicKind::Bridge,
    ];

    /// Short name, as used by `--topics` and in the raw channel names.
    pub fn name(self) -> &'static str {
        match self {
            TopicKind::Frames => "frames",
            TopicKind::Pose => "pose",
            TopicKind::Hands => "hands",
            TopicKind::Angles => "angles",
            TopicKind::Goals => "goals",
            TopicKind::RobotState => "robot_state",
            TopicKind::Control => "control",
            TopicKind::Bridge => "bridge",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// MCAP topic of the raw (exact) channel.
    pub fn raw_channel(self) -> String {
        format!("/raw/{}", self.name())
    }

    pub fn type_name(self) -> &'static str {
        match self {
            TopicKind::Frames => "mimic::FrameHeader",
            TopicKind::Pose => "mimic::PoseLandmarks",
            TopicKind::Hands => "mimic::HandLandmarks",
            TopicKind::Angles => "mimic::ArmAngles",
            TopicKind::Goals => "mimic::MotorGoals",
            TopicKind::RobotState => "mimic::RobotState",
            TopicKind::Control => "mimic::StageEvent",
            TopicKind::Bridge => "mimic::BridgeReceipt",
        }
    }

    pub fn sample_size(self) -> usize {
        match self {
            TopicKind::Frames => std::mem::size_of::<FrameHeader>(),
            TopicKind::Pose => std::mem::size_of::<PoseLandmarks>(),
            TopicKind::Hands => std::mem::size_of::<HandLandmarks>(),
            TopicKind::Angles => std::mem::size_of::<ArmAngles>(),
            TopicKind::Goals => std::mem::size_of::<MotorGoals>(),
            TopicKind::RobotState => std::mem::size_of::<RobotState>(),
            TopicKind::Control => std::mem::size_of::<StageEvent>(),
            TopicKind::Bridge => std::mem::size_of::<BridgeReceipt>(),
        }
    }
}

/// Marker for the plain-old-data samples whose bytes may be recorded and read back: every
/// field is an integer, a float or an array of them (flags and enums are stored as integers),
/// so every byte pattern of the right size is a valid value.
///
/// # Safety
/// Implement only for `#[repr(C)]` `Copy` types without padding-sensitive invariants,
/// pointers, `bool`s or Rust enums.
pub unsafe trait PlainSample: Copy + 'static {}
// SAFETY: see the trait; these types are defined that way in mimic_common::samples/transport.
unsafe impl PlainSample for FrameHeader {}
unsafe impl PlainSample for PoseLandmarks {}
unsafe impl PlainSample for HandLandmarks {}
unsafe impl PlainSample for ArmAngles {}
unsafe impl PlainSample for MotorGoals {}
unsafe impl PlainSample for RobotState {}
unsafe impl PlainSample for StageEvent {}
unsafe impl PlainSample for BridgeReceipt {}

/// The bytes of a sample as they are in shared memory.
pub fn sample_bytes<T: PlainSample>(value: &T) -> Vec<u8> {
    let size = std::mem::size_of::<T>();
    let mut out = vec![0u8; size];
    // SAFETY: T is plain data (PlainSample); we copy exactly its size into a buffer of that size.
    unsafe { std::ptr::copy_nonoverlapping(value as *const T as *const u8, out.as_mut_ptr(), size) };
    out
}

/// A sample from its recorded bytes; None when the size does not match.
pub fn sample_from_bytes<T: PlainSample>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length matches and every bit pattern is a valid T (PlainSample).
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const T) })
}

/// One recorded sample of any topic, decoded from its raw channel. Plain copies of the fixed
/// layouts (Copy, compared byte for byte): not boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnySample {
    Frame(FrameHeader),
    Pose(PoseLandmarks),
    Hands(HandLandmarks),
    Angles(ArmAngles),
    Goals(MotorGoals),
    RobotState(RobotState),
    Control(StageEvent),
    Bridge(BridgeReceipt),
}

impl AnySample {
    pub fn kind(&self) -> TopicKind {
        match self {
            AnySample::Frame(_) => TopicKind::Frames,
            AnySample::Pose(_) => TopicKind::Pose,
            AnySample::Hands(_) => TopicKind::Hands,
            AnySample::Angles(_) => TopicKind::Angles,
            AnySample::Goals(_) => TopicKind::Goals,
            AnySample::RobotState(_) => TopicKind::RobotState,
            AnySample::Control(_) => TopicKind::Control,
            AnySample::Bridge(_) => TopicKind::Bridge,
        }
    }

    pub fn meta(&self) -> mimic_common::SampleMeta {
        match self {
            AnySample::Frame(h) => h.meta(),
            AnySample::Pose(s) => *s.meta(),
            AnySample::Hands(s) => *s.meta(),
            AnySample::Angles(s) => *s.meta(),
            AnySample::Goals(s) => *s.meta(),
            AnySample::RobotState(s) => *s.meta(),
            AnySample::Control(s) => *s.meta(),
            AnySample::Bridge(s) => *s.meta(),
        }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        match self {
            AnySample::Frame(h) => sample_bytes(h),
            AnySample::Pose(s) => sample_bytes(s),
            AnySample::Hands(s) => sample_bytes(s),
            AnySample::Angles(s) => sample_bytes(s),
            AnySample::Goals(s) => sample_bytes(s),
            AnySample::RobotState(s) => sample_bytes(s),
            AnySample::Control(s) => sample_bytes(s),
            AnySample::Bridge(s) => sample_bytes(s),
        }
    }

    /// The sample of `kind` in `bytes`: the current layout, or the one recorded before media
    /// time existed (see [`upgrade_pre_media_time`]). None when the size matches neither.
    pub fn from_bytes(kind: TopicKind, bytes: &[u8]) -> Option<Self> {
        Self::from_current_bytes(kind, bytes)
            .or_else(|| upgrade_pre_media_time(kind, bytes).and_then(|b| Self::from_current_bytes(kind, &b)))
    }

    fn from_current_bytes(kind: TopicKind, bytes: &[u8]) -> Option<Self> {
        Some(match kind {
            TopicKind::Frames => AnySample::Frame(sample_from_bytes(bytes)?),
            TopicKind::Pose => AnySample::Pose(sample_from_bytes(bytes)?),
            TopicKind::Hands => AnySample::Hands(sample_from_bytes(bytes)?),
            TopicKind::Angles => AnySample::Angles(sample_from_bytes(bytes)?),
            TopicKind::Goals => AnySample::Goals(sample_from_bytes(bytes)?),
            TopicKind::RobotState => AnySample::RobotState(sample_from_bytes(bytes)?),
            TopicKind::Control => AnySample::Control(sample_from_bytes(bytes)?),
            TopicKind::Bridge => AnySample::Bridge(sample_from_bytes(bytes)?),
        })
    }
}

/// Bytes of SampleMeta before `media_ns` was appended to it (frame id and three stamps).
const PRE_MEDIA_TIME_META_LEN: usize = 32;

/// A sample recorded before samples carried media time, in the current layout, so that older
/// sessions still replay and profile. Then `SampleMeta` ended after `published_ns` (every
/// sample but the frame header starts with it) and `FrameHeader` after `source_jpeg_len`; the
/// media time they lack is their capture stamp, what the trackers ran on then. None when
/// `bytes` is not a sample of that older layout.
fn upgrade_pre_media_time(kind: TopicKind, bytes: &[u8]) -> Option<Vec<u8>> {
    if bytes.len() + 8 != kind.sample_size() {
        return None;
    }
    let capture_ns = bytes.get(8..16)?;
    let mut out = Vec::with_capacity(kind.sample_size());
    if kind == TopicKind::Frames {
        out.extend_from_slice(bytes);
        out.extend_from_slice(capture_ns);
    } else {
        out.extend_from_slice(&bytes[..PRE_MEDIA_TIME_META_LEN]);
        out.extend_from_slice(capture_ns);
        out.extend_from_slice(&bytes[PRE_MEDIA_TIME_META_LEN..]);
    }
    Some(out)
}

/// Parses `--topics a,b,c`.
pub fn parse_topics(list: &str) -> Result<Vec<TopicKind>, String> {
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            TopicKind::from_name(s).ok_or_else(|| {
                format!(
                    "unknown topic {s:?}; expected some of {}",
                    TopicKind::ALL.iter().map(|t| t.name()).collect::<Vec<_>>().join(", ")
                )
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_bytes_round_trip_exactly() {
        let mut pose = PoseLandmarks::default();
        pose.meta.frame_id = 5;
        pose.landmarks[3].x = f32::from_bits(0x7fc0_0001); // a NaN payload survives too
        let bytes = sample_bytes(&pose);
        assert_eq!(bytes.len(), TopicKind::Pose.sample_size());
        let back: PoseLandmarks = sample_from_bytes(&bytes).unwrap();
        assert_eq!(back.landmarks[3].x.to_bits(), 0x7fc0_0001);
        assert_eq!(sample_bytes(&back), bytes);
        assert!(sample_from_bytes::<PoseLandmarks>(&bytes[1..]).is_none());
    }

    /// Recordings made before media time: the frame header ended after `source_jpeg_len` (and
    /// before that field existed its bytes were reserved, zero); they read as frames without a
    /// source JPEG whose media time is their capture stamp.
    #[test]
    fn older_frame_headers_read_with_their_capture_stamp_as_media_time() {
        let header =
            FrameHeader { frame_id: 3, capture_ns: 77, width: 4, height: 2, stride: 12, ..FrameHeader::default() };
        let mut old = sample_bytes(&header)[..40].to_vec();
        old.push(1);
        old.extend_from_slice(&[0; 7]);
        let Some(AnySample::Frame(back)) = AnySample::from_bytes(TopicKind::Frames, &old) else {
            panic!("a 48-byte frame header is the older layout");
        };
        assert_eq!(
            (
                back.frame_id,
                back.capture_ns,
                back.media_ns,
                back.end_of_stream,
                back.source_jpeg_len,
                back.payload_len()
            ),
            (3, 77, 77, 1, 0, 24)
        );
    }

    /// The samples that start with SampleMeta: media time is inserted after the older meta's
    /// stamps and every later field keeps its value.
    #[test]
    fn older_samples_read_with_media_time_inserted_after_the_stamps() {
        let meta = mimic_common::SampleMeta {
            frame_id: 9,
            capture_ns: 1000,
            received_ns: 1100,
            published_ns: 1200,
            media_ns: 0,
        };
        let mut pose = PoseLandmarks { meta, person_present: 1, ..PoseLandmarks::default() };
        pose.landmarks[32] = mimic_common::Landmark::new(0.5, 0.25, -0.1);
        let current = sample_bytes(&pose);
        let mut old = current[..PRE_MEDIA_TIME_META_LEN].to_vec();
        old.extend_from_slice(&current[PRE_MEDIA_TIME_META_LEN + 8..]);
        let Some(AnySample::Pose(back)) = AnySample::from_bytes(TopicKind::Pose, &old) else {
            panic!("a pose 8 bytes short is the older layout");
        };
        assert_eq!(back.meta.media_ns, 1000);
        assert_eq!(PoseLandmarks { meta: mimic_common::SampleMeta { media_ns: 0, ..back.meta }, ..back }, pose);
        // Neither layout's size: not a sample.
        assert!(AnySample::from_bytes(TopicKind::Pose, &old[1..]).is_none());
    }

    #[test]
    fn topics_parse_with_a_clear_error() {
        assert_eq!(parse_topics("pose, hands").unwrap(), vec![TopicKind::Pose, TopicKind::Hands]);
        assert!(parse_topics("pose,legs").unwrap_err().contains("legs"));
    }
}
