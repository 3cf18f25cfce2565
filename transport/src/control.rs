//! The control topic: every process announces its life-cycle there ([`StageEvent`]: ready, end
//! of stream, drained; the reconstruct stage also its T-pose calibration), and `mimic launch`,
//! the processing stages and the live viewer listen.

use iceoryx2::prelude::*;
use mimic_common::SampleMeta;

use crate::error::Result;
use crate::ports::SamplePublisher;
use crate::sample::impl_meta_sample;
use crate::MetaSample;

/// Stage life-cycle event on the control topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[type_name("mimic::StageEvent")]
#[repr(C)]
pub struct StageEvent {
    pub meta: SampleMeta,
    /// A [`Stage`] discriminant.
    pub stage: u8,
    /// A [`StageEventKind`] discriminant.
    pub kind: u8,
    pub _reserved: [u8; 6],
    /// Process id of the stage (to tell a restarted process from its predecessor).
    pub pid: u32,
    pub _reserved2: u32,
}
impl_meta_sample!(StageEvent);

/// The processes of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Stage {
    Capture = 1,
    Pose = 2,
    Hands = 3,
    Reconstruct = 4,
    Motors = 5,
    Recorder = 6,
    Replay = 7,
    /// The live viewer (`mimic-live`): serves the topics to Foxglove over WebSocket.
    Live = 8,
    /// `mimic-bridge`: topics to and from other hosts.
    Bridge = 9,
}

impl Stage {
    pub const ALL: [Stage; 9] = [
        Stage::Capture,
        Stage::Pose,
        Stage::Hands,
        Stage::Reconstruct,
        Stage::Motors,
        Stage::Recorder,
        Stage::Replay,
        Stage::Live,
        Stage::Bridge,
    ];
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u8 == v)
    }
    pub fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Pose => "pose",
            Stage::Hands => "hands",
            Stage::Reconstruct => "reconstruct",
            Stage::Motors => "motors",
            Stage::Recorder => "recorder",
            Stage::Replay => "replay",
            Stage::Live => "live",
            Stage::Bridge => "bridge",
        }
    }
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StageEventKind {
    /// Every port is created: the stage takes input from now on.
    Ready = 1,
    /// A finite source published its last frame; `meta.frame_id` is that frame.
    EndOfStream = 2,
    /// The stage has published its output for the last frame (`meta.frame_id`).
    Drained = 3,
    /// The reconstruct stage calibrated on the person's T-pose at frame `meta.frame_id`.
    Calibrated = 4,
    /// The reconstruct stage forgot the calibration (the person was gone).
    CalibrationCleared = 5,
}

impl StageEventKind {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            1 => Some(Self::Ready),
            2 => Some(Self::EndOfStream),
            3 => Some(Self::Drained),
            4 => Some(Self::Calibrated),
            5 => Some(Self::CalibrationCleared),
            _ => None,
        }
    }
}

impl StageEvent {
    pub fn new(stage: Stage, kind: StageEventKind, frame_id: u64) -> Self {
        Self {
            meta: SampleMeta { frame_id, ..SampleMeta::default() },
            stage: stage as u8,
            kind: kind as u8,
            pid: std::process::id(),
            ..Self::default()
        }
    }
    pub fn stage(&self) -> Option<Stage> {
        Stage::from_u8(self.stage)
    }
    pub fn kind(&self) -> Option<StageEventKind> {
        StageEventKind::from_u8(self.kind)
    }
}

/// Publishes this process's [`StageEvent`]s.
pub struct ControlPublisher {
    pub(crate) stage: Stage,
    pub(crate) publisher: SamplePublisher<StageEvent>,
}

impl ControlPublisher {
    pub fn send(&self, kind: StageEventKind, frame_id: u64) -> Result<()> {
        self.publisher.publish(&StageEvent::new(self.stage, kind, frame_id)).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_events_round_trip() {
        let ev = StageEvent::new(Stage::Reconstruct, StageEventKind::Drained, 12);
        assert_eq!(ev.stage(), Some(Stage::Reconstruct));
        assert_eq!(ev.kind(), Some(StageEventKind::Drained));
        assert_eq!(Stage::from_name("motors"), Some(Stage::Motors));
        assert_eq!(StageEventKind::from_u8(9), None);
        assert_eq!(
            StageEventKind::from_u8(StageEventKind::CalibrationCleared as u8),
            Some(StageEventKind::CalibrationCleared)
        );
        assert_eq!(ev.meta().frame_id, 12);
    }
}
