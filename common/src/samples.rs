//! Fixed-layout samples exchanged over shared memory (`mimic-transport`).
//!
//! Every type is `#[repr(C)]`, `Copy`, holds no pointer and has its size pinned at compile time,
//! so a publisher writes it in place in shared memory and every subscriber reads the same bytes.
//! Flags are `u8` (not `bool`) so that any byte pattern a dead process left behind is still a
//! valid value. Each sample carries [`SampleMeta`]: the frame it derives from, that frame's
//! capture stamp and this stage's received/published stamps, all in ns of
//! [`crate::clock::monotonic_ns`].

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

use crate::joints::{Arm, ArmJoint, NicoJoint};

pub const POSE_LANDMARK_COUNT: usize = 33;
/// Pose landmark pairs (MediaPipe's 33) that swap under a horizontal mirror image: the subject's
/// left and right (eyes, ears, mouth corners, then shoulders to feet).
pub const POSE_MIRROR_PAIRS: [(usize, usize); 16] = [
    (1, 4),
    (2, 5),
    (3, 6),
    (7, 8),
    (9, 10),
    (11, 12),
    (13, 14),
    (15, 16),
    (17, 18),
    (19, 20),
    (21, 22),
    (23, 24),
    (25, 26),
    (27, 28),
    (29, 30),
    (31, 32),
];
pub const HAND_LANDMARK_COUNT: usize = 21;
pub const MAX_HANDS: usize = 2;
pub const ARM_ANGLE_COUNT: usize = 6;
pub const NICO_ARM_JOINT_COUNT: usize = NicoJoint::COUNT;

/// MediaPipe Pose's skeleton edges (POSE_CONNECTIONS), arms and torso first.
pub const POSE_EDGES: [(usize, usize); 35] = [
    (11, 12),
    (11, 13),
    (13, 15),
    (15, 17),
    (15, 19),
    (15, 21),
    (17, 19),
    (12, 14),
    (14, 16),
    (16, 18),
    (16, 20),
    (16, 22),
    (18, 20),
    (11, 23),
    (12, 24),
    (23, 24),
    (23, 25),
    (24, 26),
    (25, 27),
    (26, 28),
    (27, 29),
    (28, 30),
    (29, 31),
    (30, 32),
    (27, 31),
    (28, 32),
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 7),
    (0, 4),
    (4, 5),
    (5, 6),
    (6, 8),
    (9, 10),
];

/// MediaPipe Hands' edges (HAND_CONNECTIONS).
pub const HAND_EDGES: [(usize, usize); 21] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 4),
    (0, 5),
    (5, 6),
    (6, 7),
    (7, 8),
    (5, 9),
    (9, 10),
    (10, 11),
    (11, 12),
    (9, 13),
    (13, 14),
    (14, 15),
    (15, 16),
    (13, 17),
    (0, 17),
    (17, 18),
    (18, 19),
    (19, 20),
];

/// Identity and timing carried by every sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::SampleMeta")]
#[repr(C)]
pub struct SampleMeta {
    /// Id of the camera frame this sample derives from (assigned by capture, monotonically increasing).
    pub frame_id: u64,
    /// When capture took the frame.
    pub capture_ns: u64,
    /// When this stage received its (last) input for the frame.
    pub received_ns: u64,
    /// When this stage published the sample.
    pub published_ns: u64,
    /// The frame's time in its source, what temporal filters and trackers run on: a camera's
    /// frame at its capture stamp, a file's at its place in the file ([`crate::clock::media_ns`]),
    /// a replayed one at its recorded time. Unlike the stamps above it does not depend on how
    /// fast the pipeline ran, so a file gives the same results however it is paced.
    pub media_ns: u64,
}

impl SampleMeta {
    /// Metadata of a sample derived from `upstream`, received now-ish at `received_ns`.
    pub fn derived(upstream: &SampleMeta, received_ns: u64) -> Self {
        Self { received_ns, published_ns: 0, ..*upstream }
    }
}

/// Pixel layouts a frame payload may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum PixelFormat {
    Rgb8 = 1,
    Bgr8 = 2,
    Gray8 = 3,
}

impl PixelFormat {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Rgb8),
            2 => Some(Self::Bgr8),
            3 => Some(Self::Gray8),
            _ => None,
        }
    }
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Gray8 => 1,
        }
    }
}

/// User header of a frame; the pixels travel as the `[u8]` slice payload of the same sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::FrameHeader")]
#[repr(C)]
pub struct FrameHeader {
    pub frame_id: u64,
    pub capture_ns: u64,
    pub published_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Bytes per row of the payload.
    pub stride: u32,
    /// A [`PixelFormat`] discriminant.
    pub pixel_format: u32,
    /// 1 for the last frame of a finite source (file, folder, replay): downstream may drain and stop.
    pub end_of_stream: u8,
    pub _reserved: [u8; 3],
    /// Bytes of the source's own JPEG of this frame (an image file, an MJPEG camera's buffer),
    /// carried after the pixels so that the recorder stores it as it is instead of encoding the
    /// pixels again (no second lossy generation, no encoder on the CPU); 0 = none.
    pub source_jpeg_len: u32,
    /// The frame's time in its source ([`SampleMeta::media_ns`]).
    pub media_ns: u64,
}

impl FrameHeader {
    pub fn pixel_format(&self) -> Option<PixelFormat> {
        PixelFormat::from_u32(self.pixel_format)
    }
    /// Bytes of pixels at the start of the payload.
    pub fn pixels_len(&self) -> usize {
        self.stride as usize * self.height as usize
    }
    /// Payload length this header describes: the pixels, then the source JPEG if any.
    pub fn payload_len(&self) -> usize {
        self.pixels_len() + self.source_jpeg_len as usize
    }
    /// The pixels of `payload` (None if it is shorter than the header says).
    pub fn pixels<'a>(&self, payload: &'a [u8]) -> Option<&'a [u8]> {
        payload.get(..self.pixels_len())
    }
    /// The source JPEG carried in `payload` after the pixels (None when there is none, or the
    /// payload is shorter than the header says).
    pub fn source_jpeg<'a>(&self, payload: &'a [u8]) -> Option<&'a [u8]> {
        if self.source_jpeg_len == 0 {
            return None;
        }
        payload.get(self.pixels_len()..self.payload_len())
    }
    pub fn meta(&self) -> SampleMeta {
        SampleMeta {
            frame_id: self.frame_id,
            capture_ns: self.capture_ns,
            received_ns: self.capture_ns,
            published_ns: self.published_ns,
            media_ns: self.media_ns,
        }
    }
}

/// One landmark. Image landmarks: x, y normalised by image width/height (y down), z on the scale
/// of x. World landmarks: metres, origin between the hips. Hands have no visibility/presence
/// (MediaPipe does not give them): those are set to 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::Landmark")]
#[repr(C)]
pub struct Landmark {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub visibility: f32,
    pub presence: f32,
}

impl Landmark {
    pub fn new(x: f32, y: f32, z: f32) -> Self {
        Self { x, y, z, visibility: 1.0, presence: 1.0 }
    }
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
}

/// MediaPipe Pose output for one frame (one person).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::PoseLandmarks")]
#[repr(C)]
pub struct PoseLandmarks {
    pub meta: SampleMeta,
    pub image_width: u32,
    pub image_height: u32,
    /// Person detector score of the detection this pose came from.
    pub detection_score: f32,
    /// 1 when a person was found; the landmarks are meaningless otherwise.
    pub person_present: u8,
    pub _reserved: [u8; 3],
    #[serde(with = "BigArray")]
    pub landmarks: [Landmark; POSE_LANDMARK_COUNT],
    /// Metres, origin between the hips.
    #[serde(with = "BigArray")]
    pub world_landmarks_m: [Landmark; POSE_LANDMARK_COUNT],
}

impl Default for PoseLandmarks {
    fn default() -> Self {
        Self {
            meta: SampleMeta::default(),
            image_width: 0,
            image_height: 0,
            detection_score: 0.0,
            person_present: 0,
            _reserved: [0; 3],
            landmarks: [Landmark::default(); POSE_LANDMARK_COUNT],
            world_landmarks_m: [Landmark::default(); POSE_LANDMARK_COUNT],
        }
    }
}

impl PoseLandmarks {
    pub fn is_present(&self) -> bool {
        self.person_present != 0
    }
}

/// Handedness as MediaPipe labels it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Handedness {
    Left = 0,
    Right = 1,
}

impl Handedness {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Left),
            1 => Some(Self::Right),
            _ => None,
        }
    }
    pub fn from_label(label: &str) -> Option<Self> {
        match label {
            "Left" | "left" => Some(Self::Left),
            "Right" | "right" => Some(Self::Right),
            _ => None,
        }
    }
    pub fn label(self) -> &'static str {
        match self {
            Self::Left => "Left",
            Self::Right => "Right",
        }
    }
    pub fn flipped(self) -> Self {
        match self {
            Self::Left => Self::Right,
            Self::Right => Self::Left,
        }
    }
}

/// One detected hand.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::Hand")]
#[repr(C)]
pub struct Hand {
    /// 1 when this slot holds a hand.
    pub present: u8,
    /// A [`Handedness`] discriminant, as MediaPipe's legacy graph labels it (mirrored-image
    /// convention: on a non-mirrored camera the label is the other anatomical hand).
    pub handedness: u8,
    pub _reserved: [u8; 2],
    pub handedness_score: f32,
    /// Hand-presence score of the landmark model.
    pub presence_score: f32,
    pub landmarks: [Landmark; HAND_LANDMARK_COUNT],
    /// Metres, origin near the hand's centre.
    pub world_landmarks_m: [Landmark; HAND_LANDMARK_COUNT],
}

impl Default for Hand {
    fn default() -> Self {
        Self {
            present: 0,
            handedness: 0,
            _reserved: [0; 2],
            handedness_score: 0.0,
            presence_score: 0.0,
            landmarks: [Landmark::default(); HAND_LANDMARK_COUNT],
            world_landmarks_m: [Landmark::default(); HAND_LANDMARK_COUNT],
        }
    }
}

impl Hand {
    pub fn is_present(&self) -> bool {
        self.present != 0
    }
    pub fn handedness(&self) -> Option<Handedness> {
        Handedness::from_u8(self.handedness)
    }
}

/// MediaPipe Hands output for one frame: up to two hands.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::HandLandmarks")]
#[repr(C)]
pub struct HandLandmarks {
    pub meta: SampleMeta,
    pub image_width: u32,
    pub image_height: u32,
    /// Number of leading slots of `hands` that are filled.
    pub hand_count: u32,
    /// The hands stage's stride when it published this: it runs the landmark models on every
    /// `frame_stride`-th frame (the next one it takes has an id of at least frame_id +
    /// frame_stride), shedding work when it cannot keep up; 0 and 1 mean every frame.
    pub frame_stride: u32,
    pub hands: [Hand; MAX_HANDS],
}

impl HandLandmarks {
    pub fn present_hands(&self) -> impl Iterator<Item = &Hand> {
        self.hands.iter().take(self.hand_count.min(MAX_HANDS as u32) as usize).filter(|h| h.is_present())
    }
}

/// Where an arm's wrist/palm points came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum AngleSource {
    PoseOnly = 0,
    HandSubstituted = 1,
}

impl AngleSource {
    pub fn from_u8(v: u8) -> Self {
        if v == 1 {
            Self::HandSubstituted
        } else {
            Self::PoseOnly
        }
    }
}

/// The six angles of one arm, in radians, indexed by [`ArmJoint::index`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::ArmAngleSet")]
#[repr(C)]
pub struct ArmAngleSet {
    pub angles_rad: [f32; ARM_ANGLE_COUNT],
    /// 1 where the angle is valid; an invalid angle's value is meaningless (and set to 0).
    pub valid: [u8; ARM_ANGLE_COUNT],
    /// An [`AngleSource`] discriminant.
    pub source: u8,
    /// With hand-substituted points: how many frames before this one the hand landmarks were
    /// measured (0 = on this very frame; more = carried forward with the pose's wrist while the
    /// hands stage skipped frames).
    pub hand_age_frames: u8,
}

impl ArmAngleSet {
    pub fn get_rad(&self, joint: ArmJoint) -> Option<f32> {
        (self.valid[joint.index()] != 0).then(|| self.angles_rad[joint.index()])
    }
    pub fn get_deg(&self, joint: ArmJoint) -> Option<f64> {
        self.get_rad(joint).map(|r| (r as f64).to_degrees())
    }
    pub fn set_rad(&mut self, joint: ArmJoint, value: Option<f64>) {
        match value.filter(|v| v.is_finite()) {
            Some(v) => {
                self.angles_rad[joint.index()] = v as f32;
                self.valid[joint.index()] = 1;
            }
            None => {
                self.angles_rad[joint.index()] = 0.0;
                self.valid[joint.index()] = 0;
            }
        }
    }
    pub fn source(&self) -> AngleSource {
        AngleSource::from_u8(self.source)
    }
    /// How fresh the hand data behind this arm's angles is.
    pub fn hand_data(&self) -> HandData {
        match (self.source(), self.hand_age_frames) {
            (AngleSource::PoseOnly, _) => HandData::None,
            (AngleSource::HandSubstituted, 0) => HandData::Fresh,
            (AngleSource::HandSubstituted, _) => HandData::Tracked,
        }
    }
}

/// How fresh the hand data behind an arm's angles (or a goal) is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum HandData {
    /// No hand landmarks: wrist and forearm from the pose alone.
    None = 0,
    /// Hand landmarks of an earlier frame, moved with the pose's wrist.
    Tracked = 1,
    /// Hand landmarks measured on this very frame.
    Fresh = 2,
}

impl HandData {
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Tracked => "tracked",
            Self::Fresh => "fresh",
        }
    }
}

/// Both arms' angles for one frame; `arms[Arm::index()]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::ArmAngles")]
#[repr(C)]
pub struct ArmAngles {
    pub meta: SampleMeta,
    pub arms: [ArmAngleSet; 2],
}

impl ArmAngles {
    pub fn arm(&self, arm: Arm) -> &ArmAngleSet {
        &self.arms[arm.index()]
    }
    pub fn arm_mut(&mut self, arm: Arm) -> &mut ArmAngleSet {
        &mut self.arms[arm.index()]
    }
    /// The freshest hand data either arm used.
    pub fn hand_data(&self) -> HandData {
        self.arms.iter().map(ArmAngleSet::hand_data).max().unwrap_or(HandData::None)
    }
}

/// The goal of one NICO arm servo.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::MotorGoal")]
#[repr(C)]
pub struct MotorGoal {
    /// NICO joint angle (degrees, NICO's convention, offset/orientation applied in ticks).
    pub goal_deg: f32,
    /// Servo position in encoder ticks (0..=4095 for MX servos).
    pub goal_ticks: u32,
    pub servo_id: u8,
    /// 1 when the goal was computed from a valid angle this frame; 0 when it is a held previous goal.
    pub fresh: u8,
    /// A [`HandData`] discriminant (0 none, 1 tracked, 2 fresh): the hand data behind the arm
    /// this servo belongs to.
    pub hand_data: u8,
    pub _reserved: u8,
}

impl MotorGoal {
    pub fn hand_data(&self) -> HandData {
        match self.hand_data {
            2 => HandData::Fresh,
            1 => HandData::Tracked,
            _ => HandData::None,
        }
    }
}

/// Goals for all twelve arm servos, indexed by [`NicoJoint::index`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::MotorGoals")]
#[repr(C)]
pub struct MotorGoals {
    pub meta: SampleMeta,
    pub goals: [MotorGoal; NICO_ARM_JOINT_COUNT],
}

impl MotorGoals {
    pub fn goal(&self, joint: NicoJoint) -> &MotorGoal {
        &self.goals[joint.index()]
    }
}

/// Bits of [`ServoState::fault_flags`].
pub mod fault {
    pub const TIMEOUT: u8 = 1 << 0;
    pub const CHECKSUM: u8 = 1 << 1;
    /// The servo's hardware error status is non-zero (see `hardware_error`).
    pub const HARDWARE: u8 = 1 << 2;
    /// The servo did not answer a ping or had the wrong model at start.
    pub const ABSENT: u8 = 1 << 3;
    pub const OTHER: u8 = 1 << 7;
}

/// What one servo reported (or failed to report) in the last read.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::ServoState")]
#[repr(C)]
pub struct ServoState {
    pub present_position_deg: f32,
    pub present_velocity_dps: f32,
    /// Present load (Protocol 1.0) or current (2.0), in per cent of the maximum.
    pub present_load_pct: f32,
    pub voltage_v: f32,
    pub goal_deg: f32,
    pub present_ticks: u32,
    pub temperature_c: u8,
    /// The servo's hardware error status byte (overload, overheating, voltage, ...).
    pub hardware_error: u8,
    /// [`fault`] bits seen since the last state.
    pub fault_flags: u8,
    pub torque_enabled: u8,
    pub servo_id: u8,
    /// 1 when the fields above come from a successful read this cycle.
    pub fresh: u8,
    pub _reserved: [u8; 2],
}

/// Motion execution mode reported in [`RobotState`].
pub mod robot_mode {
    pub const IDLE: u8 = 0;
    pub const TRACKING: u8 = 1;
    pub const SEQUENCE: u8 = 2;
    /// The watchdog fired: holding or moving to neutral.
    pub const WATCHDOG_HOLD: u8 = 3;
    pub const STOPPED: u8 = 4;
}

/// The robot as the motors service last saw it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::RobotState")]
#[repr(C)]
pub struct RobotState {
    pub meta: SampleMeta,
    pub servos: [ServoState; NICO_ARM_JOINT_COUNT],
    /// A [`robot_mode`] value.
    pub mode: u8,
    pub _reserved: [u8; 7],
}

/// A sample that crossed hosts: what the bridge that imported it (`mimic-bridge`) knows of its
/// trip, published on the bridge topic beside the sample itself, so that the recording keeps
/// both hosts' stamps and the profile can show the network hop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("mimic::BridgeReceipt")]
#[repr(C)]
pub struct BridgeReceipt {
    /// The imported sample's frame id; `capture_ns` = its capture stamp on this host's clock;
    /// `received_ns` = when this host's bridge took it off the network; `published_ns` = when
    /// it was published here.
    pub meta: SampleMeta,
    /// The sample's capture stamp as the sender had it (the sender's monotonic clock).
    pub sender_capture_ns: u64,
    /// When the sender's stage published the sample (the sender's clock).
    pub sender_published_ns: u64,
    /// When the sender's bridge put it on the network (the sender's clock).
    pub sender_sent_ns: u64,
    /// This host's monotonic clock minus the sender's: 0 when both run on one host (the same
    /// boot), else estimated from both hosts' wall clocks (as good as their synchronisation).
    pub clock_offset_ns: i64,
    /// The sender's number for the sample on its key (consecutive while nothing is lost).
    pub sequence: u64,
    /// Random id of the sending bridge process.
    pub sender_id: u64,
    /// Which topic (the bridge's wire code: 1 frames, 2 pose, 3 hands, 4 angles, 5 goals,
    /// 6 robot state).
    pub sample_type: u16,
    /// 1 when the sender runs on this host (same boot id): the stamps need no mapping.
    pub same_host: u8,
    pub _reserved: [u8; 5],
}

/// Version of the samples' byte layouts as they travel between hosts: the bridge refuses a peer
/// whose samples have another. Raise it with any change to a `#[repr(C)]` type above (a field
/// added, moved, resized or given another meaning, a reserved byte put to use), together with
/// the size pins below and this list.
///
/// Version 2 covers the layouts pinned below: `SampleMeta` (40 bytes, with `media_ns`),
/// `FrameHeader` (56, with `media_ns`),
/// `Landmark` (20), `PoseLandmarks`, `Hand` and `HandLandmarks` with `frame_stride` in its
/// former reserved bytes, `ArmAngleSet` (32) with `hand_age_frames` in a former reserved byte,
/// `ArmAngles`, `MotorGoal` (12) with `hand_data` in a former reserved byte, `MotorGoals`,
/// `ServoState` (32), `RobotState` and `BridgeReceipt`.
/// (Version 1: `SampleMeta` of 32 bytes and `FrameHeader` of 48, before media time.)
pub const SAMPLE_LAYOUT_VERSION: u16 = 2;

// Sizes are part of the wire contract between processes: pin them.
const _: () = assert!(core::mem::size_of::<SampleMeta>() == 40);
const _: () = assert!(core::mem::size_of::<FrameHeader>() == 56);
const _: () = assert!(core::mem::size_of::<Landmark>() == 20);
const _: () = assert!(core::mem::size_of::<PoseLandmarks>() == 40 + 16 + 2 * 33 * 20);
const _: () = assert!(core::mem::size_of::<Hand>() == 12 + 2 * 21 * 20);
const _: () = assert!(core::mem::size_of::<HandLandmarks>() == 40 + 16 + 2 * (12 + 2 * 21 * 20));
const _: () = assert!(core::mem::size_of::<ArmAngleSet>() == 32);
const _: () = assert!(core::mem::size_of::<ArmAngles>() == 40 + 64);
const _: () = assert!(core::mem::size_of::<MotorGoal>() == 12);
const _: () = assert!(core::mem::size_of::<MotorGoals>() == 40 + 12 * 12);
const _: () = assert!(core::mem::size_of::<ServoState>() == 32);
const _: () = assert!(core::mem::size_of::<RobotState>() == 40 + 12 * 32 + 8);
const _: () = assert!(core::mem::size_of::<BridgeReceipt>() == 40 + 6 * 8 + 8);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_through_json() {
        let mut pose = PoseLandmarks::default();
        pose.meta.frame_id = 7;
        pose.person_present = 1;
        pose.landmarks[32] = Landmark::new(0.5, 0.25, -0.1);
        let json = serde_json::to_string(&pose).unwrap();
        let back: PoseLandmarks = serde_json::from_str(&json).unwrap();
        assert_eq!(back, pose);

        let mut angles = ArmAngles::default();
        angles.arm_mut(Arm::Right).set_rad(ArmJoint::ElbowBend, Some(1.0));
        angles.arm_mut(Arm::Right).set_rad(ArmJoint::WristBend, Some(f64::NAN));
        assert_eq!(angles.arm(Arm::Right).get_rad(ArmJoint::ElbowBend), Some(1.0));
        assert_eq!(angles.arm(Arm::Right).get_rad(ArmJoint::WristBend), None);
        let back: ArmAngles = serde_json::from_str(&serde_json::to_string(&angles).unwrap()).unwrap();
        assert_eq!(back, angles);
    }

    #[test]
    fn hand_iteration_respects_count_and_presence() {
        let mut hands = HandLandmarks::default();
        hands.hands[0].present = 1;
        hands.hands[1].present = 1;
        hands.hand_count = 1;
        assert_eq!(hands.present_hands().count(), 1);
        hands.hand_count = 200; // garbage count never reads past the array
        assert_eq!(hands.present_hands().count(), 2);
    }

    #[test]
    fn frame_payload_holds_pixels_then_the_source_jpeg() {
        let mut h = FrameHeader { width: 2, height: 2, stride: 6, ..FrameHeader::default() };
        let payload: Vec<u8> = (0..30).collect();
        assert_eq!((h.pixels_len(), h.payload_len()), (12, 12));
        assert_eq!(h.pixels(&payload), Some(&payload[..12]));
        assert_eq!(h.source_jpeg(&payload), None);
        h.source_jpeg_len = 5;
        assert_eq!(h.payload_len(), 17);
        assert_eq!(h.source_jpeg(&payload), Some(&payload[12..17]));
        // A payload shorter than the header says has neither.
        assert_eq!(h.source_jpeg(&payload[..16]), None);
        assert_eq!(h.pixels(&payload[..11]), None);
    }
}
