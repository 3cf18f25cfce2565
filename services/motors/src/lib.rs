//! The motors stage of NICO Mimic: NICO's Dynamixel MX servos through Protocol 1.0 or 2.0, the
//! paper's motion sequence and a live tracking mode, safety, a servo emulator, and the figure
//! of a person beside NICO's arm pose ([`render`], `mimic render`).
//!
//! What belongs here: everything that drives or imitates the servos (packets, the bus, the
//! control table, motion and safety, the controller, the emulator). What does not: NICO's model
//! itself (joints, `config/nico.toml`'s types, forward kinematics: `mimic-nico`, which the
//! recorder and the reconstruction use without pulling in this driver).
//!
//! # API used by the motors service (`src/main.rs`)
//!
//! ```no_run
//! use mimic_nico::NicoConfig;
//! use mimic_motors::{MotorController, MotorsConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let nico = NicoConfig::load_default()?;
//! let cfg = MotorsConfig::load_default()?;          // config/motors.toml
//! let mut motors = MotorController::open(&nico, &cfg)?; // emulator on a pty when cfg.simulate
//! let period_ns = motors.cycle_period_ns();
//! # let goals = mimic_common::MotorGoals::default(); let now_ns = 0;
//! motors.submit_goals(&goals, now_ns);               // whenever MotorGoals arrive
//! let state = motors.step(now_ns)?;                  // every period_ns: publish `state`
//! motors.shutdown()?;                                // park, torque off or hold per cfg.on_exit
//! # Ok(()) }
//! ```
//!
//! One [`MotorController::step`] is one control cycle: pick targets (tracking: the latest goals;
//! sequence: the running group of the motion sequence; watchdog: hold or go slowly to
//! neutral), clamp to the joint limits, apply the per-joint velocity limit, sync-write the
//! twelve goal positions in one packet, and (every `state_read_period_ms`) read position,
//! velocity, load, voltage, temperature and hardware error status back (one Sync Read on 2.0).
//! A servo that fails is reported in [`mimic_common::RobotState`] (`fault_flags`,
//! `hardware_error`) and logged, and does not stop the others; one reporting a hardware error
//! (overload, overheating, voltage) is sent no goals until the error clears, rechecked every
//! `fault_retry_ms`. `step` only errs when the port itself fails; the service should then call
//! `shutdown` and exit.
//!
//! Safe start and stop: at start every joint ramps from its present position to its first goal
//! (`start_ramp_ms` or `start_ramp_velocity_dps`: no cycle moves a joint further than the ramp
//! allows), and again after the watchdog fired or a hardware error cleared; `shutdown` with
//! `on_exit = "park"` (the default) moves the arms slowly to their rest pose (`rest_deg` of
//! nico.toml), waits until they settle (or `park_timeout_ms`), then turns torque off.
//!
//! NICO's forward kinematics (the recorder's robot view, [`render`]) is `mimic_nico::kinematics`,
//! fed NICO joint degrees (e.g. [`controller::present_positions_deg`]).
//!
//! Protocol 2.0 uses `dynamixel2` 0.9.1 for the bus, ping, write and sync write, but parses
//! Read/Sync Read replies (and encodes writes whose parameters need byte stuffing) with
//! [`protocol::v2`]: that crate's stuffing misses `FF FF FD` preceded by a third `FF` in both
//! directions (e.g. a present velocity of -1 before a byte 0xFD), which a real servo, and the
//! strict emulator, reject. See [`bus::V2Bus`].
//!
//! Layers: [`protocol`] (packets, both protocols, both directions), [`bus`] (the
//! [`bus::ServoBus`] trait: 2.0 via `dynamixel2`, 1.0 via our packets over `serial2`),
//! [`control_table`], [`motion`] (pure safety and motion logic), [`controller`],
//! [`emulator`] (simulated servos on a pty; `mimic servo-sim`), [`stage`] (the service's control
//! loop behind a port: goals in, robot state out; the binary wires it to the transport).

pub mod bus;
pub mod config;
pub mod control_table;
pub mod controller;
pub mod emulator;
pub mod manual;
pub mod motion;
pub mod protocol;
pub mod render;
pub mod scan;
pub mod servo_info;
pub mod stage;

pub use config::{ExitAction, MotionMode, MotorsConfig, SequenceConfig, SequenceGroup, WatchdogAction};
pub use controller::{MotorController, MotorError};
