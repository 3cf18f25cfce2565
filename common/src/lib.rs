//! Shared vocabulary of NICO Mimic: the fixed-layout samples every process exchanges, the
//! identities of NICO's arm joints, configuration loading and validation, the MediaPipe
//! JSON-lines landmark format, the CPU's features and the landmark models' precision, and the one
//! monotonic clock all timestamps come from.
//!
//! What belongs here: types and pure functions that more than one stage needs and that carry
//! no transport. What does not: IPC (`mimic-transport`; the samples only implement iceoryx2's
//! `ZeroCopySend` marker, from its dependency-free traits crate, so that a pure crate such as
//! the reconstruction builds without iceoryx2), command-line parsing and logging set-up (the
//! binaries), NICO's servos and kinematics (`mimic-nico`), and any stage's logic.

pub mod clock;
pub mod config;
pub mod cpu;
pub mod inputs;
pub mod joints;
#[cfg(feature = "jpeg")]
pub mod jpeg;
pub mod landmarks_jsonl;
pub mod port;
pub mod precision;
pub mod samples;

pub use joints::{Arm, ArmJoint, NicoJoint};
pub use samples::*;
