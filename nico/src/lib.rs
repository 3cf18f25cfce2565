//! NICO's arms as a model, for every crate that needs to know the robot without driving it: the
//! motors stage (limits, servo ids, ticks), the reconstruct stage's angle -> motor map, and the
//! recorder's 3D robot view.
//!
//! What belongs here: the identities of NICO's twelve arm joints (re-exported from
//! `mimic-common`, where the samples index by them), `config/nico.toml`'s types ([`config`]:
//! servo ids and models, joint limits, the paper's analytic interval and motor endpoints,
//! offsets, neutral pose, velocity limits, the bus), and NICO's forward kinematics from its URDF
//! ([`kinematics`]). What does not: the servo driver (Dynamixel protocols, the bus, the
//! emulator: `mimic-motors`) and the mapping of reconstructed angles onto goals
//! (`mimic-reconstruct`). No I/O beyond reading the config file.

pub mod calibration;
pub mod config;
pub mod kinematics;

pub use config::{
    user_config_dir, BusConfig, JointConfig, NicoConfig, Orientation, Protocol, ServoModel, MX_TICKS_MAX,
    USER_CONFIG_DIR_ENV,
};
pub use mimic_common::{Arm, ArmJoint, NicoJoint};
