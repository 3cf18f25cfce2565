//! The bridge's wire format: a fixed 64-byte header, then the sample's `#[repr(C)]` bytes as they
//! are in shared memory (frames: the [`FrameHeader`]'s bytes, then a JPEG of the pixels).
//!
//! The header says what follows (sample type, layout version) and who sent it (a random bridge
//! id, the boot of its host, its clocks when it sent), so that a receiver refuses what it would
//! misread (another layout version, another type, a wrong size) with an error that says why,
//! and maps the sender's stamps onto its own clock.
//!
//! ```text
//! offset size field
//!  0      4   magic b"MIMB"
//!  4      2   header version (HEADER_VERSION)
//!  6      2   layout version of the samples (mimic_common::SAMPLE_LAYOUT_VERSION)
//!  8      2   sample type (SampleType)
//! 10      2   reserved, 0
//! 12      4   payload bytes after the header
//! 16      8   sequence number of the sample on its key
//! 24      8   sender id (random per bridge process)
//! 32      8   sender's CLOCK_MONOTONIC when it sent, ns
//! 40      8   sender's CLOCK_REALTIME when it sent, ns
//! 48     16   sender's boot id (/proc/sys/kernel/random/boot_id), zero if unknown
//! ```
//! Every integer is little endian.

use mimic_common::{ArmAngles, FrameHeader, HandLandmarks, MotorGoals, PoseLandmarks, RobotState};

/// First bytes of every message.
pub const MAGIC: [u8; 4] = *b"MIMB";
/// Version of the header itself (this module's layout).
pub const HEADER_VERSION: u16 = 1;
/// Bytes of the header.
pub const HEADER_LEN: usize = 64;
/// The samples' layout version this build speaks.
pub const LAYOUT_VERSION: u16 = mimic_common::SAMPLE_LAYOUT_VERSION;

/// What a message carries: one of the pipeline's topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u16)]
pub enum SampleType {
    /// A [`FrameHeader`], then the frame as JPEG.
    Frame = 1,
    Pose = 2,
    Hands = 3,
    Angles = 4,
    Goals = 5,
    RobotState = 6,
}

impl SampleType {
    pub const ALL: [SampleType; 6] = [
        SampleType::Frame,
        SampleType::Pose,
        SampleType::Hands,
        SampleType::Angles,
        SampleType::Goals,
        SampleType::RobotState,
    ];

    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|t| *t as u16 == code)
    }

    /// The topic's name as config files write it (the keys of `[topics]` in pipeline.toml).
    pub fn name(self) -> &'static str {
        match self {
            SampleType::Frame => "frames",
            SampleType::Pose => "pose",
            SampleType::Hands => "hands",
            SampleType::Angles => "angles",
            SampleType::Goals => "goals",
            SampleType::RobotState => "robot_state",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes of the fixed-layout part after the header (frames: the frame header, then JPEG).
    pub fn sample_size(self) -> usize {
        match self {
            SampleType::Frame => std::mem::size_of::<FrameHeader>(),
            SampleType::Pose => std::mem::size_of::<PoseLandmarks>(),
            SampleType::Hands => std::mem::size_of::<HandLandmarks>(),
            SampleType::Angles => std::mem::size_of::<ArmAngles>(),
            SampleType::Goals => std::mem::size_of::<MotorGoals>(),
            SampleType::RobotState => std::mem::size_of::<RobotState>(),
        }
    }
}

/// The header of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub layout_version: u16,
    pub sample_type: SampleType,
    pub payload_len: u32,
    pub sequence: u64,
    pub sender_id: u64,
    pub sent_mono_ns: u64,
    pub sent_real_ns: u64,
    pub boot_id: [u8; 16],
}

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    #[error("{len} bytes: shorter than the bridge header ({HEADER_LEN} bytes)")]
    TooShort { len: usize },
    #[error("not a mimic-bridge message (first bytes {found:02x?}, expected {MAGIC:02x?})")]
    BadMagic { found: [u8; 4] },
    #[error(
        "bridge header version {theirs}, this bridge reads version {ours}: run the same mimic version on both hosts"
    )]
    HeaderVersion { ours: u16, theirs: u16 },
    #[error(
        "the peer's samples have layout version {theirs}, this bridge's have layout version {ours}: \
         refused (they would be misread); run the same mimic version on both hosts"
    )]
    LayoutMismatch { ours: u16, theirs: u16 },
    #[error("unknown sample type {code}")]
    UnknownType { code: u16 },
    #[error("{sample_type:?} sample of {found} bytes on the wire, this build's is {expected} bytes")]
    WrongSize { sample_type: SampleType, found: usize, expected: usize },
    #[error("{what} sample on the key of {expected:?}")]
    WrongType { what: &'static str, expected: SampleType },
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

impl Header {
    /// The header for a sample of `sample_type` with `payload_len` bytes after it, this build's
    /// layout version, stamped now.
    pub fn new(sample_type: SampleType, payload_len: usize, sequence: u64, sender: &SenderIdentity) -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            sample_type,
            payload_len: payload_len as u32,
            sequence,
            sender_id: sender.id,
            sent_mono_ns: mimic_common::clock::monotonic_ns(),
            sent_real_ns: realtime_ns(),
            boot_id: sender.boot_id,
        }
    }

    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&HEADER_VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.layout_version.to_le_bytes());
        b[8..10].copy_from_slice(&(self.sample_type as u16).to_le_bytes());
        b[12..16].copy_from_slice(&self.payload_len.to_le_bytes());
        b[16..24].copy_from_slice(&self.sequence.to_le_bytes());
        b[24..32].copy_from_slice(&self.sender_id.to_le_bytes());
        b[32..40].copy_from_slice(&self.sent_mono_ns.to_le_bytes());
        b[40..48].copy_from_slice(&self.sent_real_ns.to_le_bytes());
        b[48..64].copy_from_slice(&self.boot_id);
        b
    }

    /// Reads the header of `message` and checks that the rest is what it says: this build's
    /// header and layout versions, a known type, the type's size (frames: at least the frame
    /// header). Returns the header and the payload after it.
    pub fn decode(message: &[u8]) -> Result<(Header, &[u8]), HeaderError> {
        if message.len() < 8 {
            return Err(HeaderError::TooShort { len: message.len() });
        }
        let found: [u8; 4] = message[0..4].try_into().expect("4 bytes");
        if found != MAGIC {
            return Err(HeaderError::BadMagic { found });
        }
        // Versions first: a peer of another version may have another header length too.
        let header_version = u16_at(message, 4);
        if header_version != HEADER_VERSION {
            return Err(HeaderError::HeaderVersion { ours: HEADER_VERSION, theirs: header_version });
        }
        let layout_version = u16_at(message, 6);
        if layout_version != LAYOUT_VERSION {
            return Err(HeaderError::LayoutMismatch { ours: LAYOUT_VERSION, theirs: layout_version });
        }
        if message.len() < HEADER_LEN {
            return Err(HeaderError::TooShort { len: message.len() });
        }
        let code = u16_at(message, 8);
        let sample_type = SampleType::from_code(code).ok_or(HeaderError::UnknownType { code })?;
        let payload = &message[HEADER_LEN..];
        let payload_len = u32_at(message, 12);
        let expected = sample_type.sample_size();
        let size_ok = match sample_type {
            SampleType::Frame => payload.len() >= expected && payload.len() == payload_len as usize,
            _ => payload.len() == expected && payload_len as usize == expected,
        };
        if !size_ok {
            return Err(HeaderError::WrongSize { sample_type, found: payload.len(), expected });
        }
        let header = Header {
            layout_version,
            sample_type,
            payload_len,
            sequence: u64_at(message, 16),
            sender_id: u64_at(message, 24),
            sent_mono_ns: u64_at(message, 32),
            sent_real_ns: u64_at(message, 40),
            boot_id: message[48..64].try_into().expect("16 bytes"),
        };
        Ok((header, payload))
    }
}

/// Who this bridge is on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SenderIdentity {
    /// Random per process: a restarted bridge is a new sender.
    pub id: u64,
    /// The host's boot id: equal boot ids share one CLOCK_MONOTONIC.
    pub boot_id: [u8; 16],
}

impl SenderIdentity {
    /// A fresh random id and this host's boot id.
    pub fn this_process() -> Self {
        Self { id: random_u64(), boot_id: boot_id() }
    }
}

/// A random u64 (std's hasher keys are seeded from the OS's randomness per process).
fn random_u64() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(mimic_common::clock::monotonic_ns());
    h.write_u32(std::process::id());
    h.finish()
}

/// This host's boot id (Linux), zero if it cannot be read: then no peer counts as the same host.
pub fn boot_id() -> [u8; 16] {
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .ok()
        .and_then(|s| parse_uuid(s.trim()))
        .unwrap_or([0; 16])
}

fn parse_uuid(text: &str) -> Option<[u8; 16]> {
    let hex: String = text.chars().filter(|c| *c != '-').collect();
    if hex.len() != 32 {
        return None;
    }
    let mut out = [0u8; 16];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(hex.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// CLOCK_REALTIME in ns (the wall clock: the only clock two hosts can share, through NTP/PTP).
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// How a sender's monotonic stamps map onto this host's monotonic clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockMapping {
    /// Local monotonic minus the sender's.
    pub offset_ns: i64,
    /// Both on one host (one boot): the clocks are the same, the offset is 0 exactly.
    pub same_host: bool,
}

impl ClockMapping {
    /// From a received header and this host's clocks read when it arrived. Another host's
    /// monotonic clock has another origin; both hosts' wall clocks give the difference (each
    /// side's wall - monotonic is its clock's origin on the wall clock, and at one instant
    /// local - sender monotonic = sender origin - local origin), as exact as the hosts' wall
    /// clocks agree; the transit time does not enter.
    pub fn for_header(header: &Header, local_boot_id: &[u8; 16], local_mono_ns: u64, local_real_ns: u64) -> Self {
        let same_host = header.boot_id != [0; 16] && header.boot_id == *local_boot_id;
        if same_host {
            return Self { offset_ns: 0, same_host };
        }
        let local_origin = local_real_ns as i128 - local_mono_ns as i128;
        let sender_origin = header.sent_real_ns as i128 - header.sent_mono_ns as i128;
        let offset = (sender_origin - local_origin).clamp(i64::MIN as i128, i64::MAX as i128) as i64;
        Self { offset_ns: offset, same_host }
    }

    /// A sender's stamp on this host's clock (0 stays 0: "not stamped").
    pub fn to_local(&self, sender_ns: u64) -> u64 {
        if sender_ns == 0 {
            return 0;
        }
        (sender_ns as i128 + self.offset_ns as i128).max(0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sender() -> SenderIdentity {
        SenderIdentity { id: 0x1234_5678_9abc_def0, boot_id: [7; 16] }
    }

    fn message(header: &Header, payload: &[u8]) -> Vec<u8> {
        let mut m = header.encode().to_vec();
        m.extend_from_slice(payload);
        m
    }

    #[test]
    fn header_round_trips_with_the_payload() {
        let size = SampleType::Goals.sample_size();
        let h = Header::new(SampleType::Goals, size, 41, &sender());
        let payload: Vec<u8> = (0..size).map(|i| i as u8).collect();
        let m = message(&h, &payload);
        let (back, rest) = Header::decode(&m).unwrap();
        assert_eq!(back, h);
        assert_eq!(rest, &payload[..]);
        assert_eq!(back.sequence, 41);
        assert_eq!(back.sender_id, 0x1234_5678_9abc_def0);
    }

    #[test]
    fn another_layout_version_is_refused_naming_both() {
        let size = SampleType::Goals.sample_size();
        let mut h = Header::new(SampleType::Goals, size, 0, &sender());
        h.layout_version = LAYOUT_VERSION + 1;
        let err = Header::decode(&message(&h, &vec![0; size])).unwrap_err();
        assert_eq!(err, HeaderError::LayoutMismatch { ours: LAYOUT_VERSION, theirs: LAYOUT_VERSION + 1 });
        let text = err.to_string();
        assert!(text.contains(&format!("layout version {}", LAYOUT_VERSION + 1)), "{text}");
        assert!(text.contains(&format!("layout version {LAYOUT_VERSION}")), "{text}");
        // Checked before the size: a peer of another version may have other sizes.
        let err = Header::decode(&message(&h, &[0; 3])).unwrap_err();
        assert!(matches!(err, HeaderError::LayoutMismatch { .. }), "{err}");
    }

    #[test]
    fn malformed_messages_are_refused_with_the_reason() {
        let size = SampleType::Pose.sample_size();
        let h = Header::new(SampleType::Pose, size, 0, &sender());
        let good = message(&h, &vec![0; size]);
        assert!(matches!(Header::decode(&good[..5]), Err(HeaderError::TooShort { len: 5 })));
        assert!(matches!(Header::decode(&good[..40]), Err(HeaderError::TooShort { len: 40 })));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(matches!(Header::decode(&bad), Err(HeaderError::BadMagic { .. })));
        let mut bad = good.clone();
        bad[4] = 9;
        assert!(matches!(Header::decode(&bad), Err(HeaderError::HeaderVersion { ours: 1, theirs: 9 })));
        let mut bad = good.clone();
        bad[8] = 77;
        assert!(matches!(Header::decode(&bad), Err(HeaderError::UnknownType { code: 77 })));
        assert!(matches!(
            Header::decode(&good[..good.len() - 1]),
            Err(HeaderError::WrongSize { sample_type: SampleType::Pose, .. })
        ));
        // Frames: the frame header, then any JPEG, as long as the header says.
        let fh = SampleType::Frame.sample_size();
        let frame = message(&Header::new(SampleType::Frame, fh + 10, 0, &sender()), &vec![0; fh + 10]);
        assert!(Header::decode(&frame).is_ok());
        assert!(Header::decode(&frame[..frame.len() - 1]).is_err());
    }

    #[test]
    fn names_and_codes_cover_every_topic() {
        for t in SampleType::ALL {
            assert_eq!(SampleType::from_code(t as u16), Some(t));
            assert_eq!(SampleType::from_name(t.name()), Some(t));
        }
        assert_eq!(SampleType::from_name("control"), None);
    }

    #[test]
    fn clocks_map_exactly_on_one_host_and_by_wall_clocks_across_hosts() {
        let mut h = Header::new(SampleType::Goals, 0, 0, &sender());
        let same = ClockMapping::for_header(&h, &[7; 16], 5, 6);
        assert_eq!(same, ClockMapping { offset_ns: 0, same_host: true });
        assert_eq!(same.to_local(1_000), 1_000);
        // Another host whose monotonic origin is 3 s after ours on a shared wall clock: its
        // stamp t is our t + 3 s.
        h.sent_mono_ns = 10_000_000_000;
        h.sent_real_ns = 1_700_000_013_000_000_000;
        let local_mono = 13_000_000_500; // the message took 500 ns
        let local_real = 1_700_000_013_000_000_500;
        let m = ClockMapping::for_header(&h, &[1; 16], local_mono, local_real);
        assert!(!m.same_host);
        assert_eq!(m.offset_ns, 3_000_000_000);
        assert_eq!(m.to_local(h.sent_mono_ns), 13_000_000_000);
        assert_eq!(m.to_local(0), 0);
        // An unknown boot id is never "the same host".
        h.boot_id = [0; 16];
        assert!(!ClockMapping::for_header(&h, &[0; 16], 1, 1).same_host);
    }

    #[test]
    fn boot_ids_parse_from_the_kernels_text() {
        let id = parse_uuid("0f1e2d3c-4b5a-6978-8796-a5b4c3d2e1f0").unwrap();
        assert_eq!(id[0], 0x0f);
        assert_eq!(id[15], 0xf0);
        assert_eq!(parse_uuid("nope"), None);
        if std::path::Path::new("/proc/sys/kernel/random/boot_id").exists() {
            assert_ne!(boot_id(), [0; 16]);
        }
    }
}
