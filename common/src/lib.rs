//! Shared vocabulary of NICO Mimic: the fixed-layout samples every process exchanges over
//! iceoryx2, the identities of NICO's arm joints, configuration loading and the one monotonic
//! clock all timestamps come from. No stage logic lives here.

pub mod clock;
pub mod config;
pub mod cpu;
pub mod cpu_latency;
pub mod joints;
pub mod landmarks_jsonl;
pub mod precision;
pub mod samples;
pub mod service;
pub mod transport;

pub use joints::{Arm, ArmJoint, NicoJoint};
pub use samples::*;
