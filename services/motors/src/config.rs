//! `config/motors.toml`: how the motors service drives the servos.

use std::collections::HashSet;
use std::path::Path;

use mimic_common::config::{finite, load_toml, ConfigError, FieldError, Validate};
use mimic_common::NicoJoint;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionMode {
    /// Live imitation: goals streamed at frame rate, velocity-limited per joint.
    Tracking,
    /// The paper's predefined motion sequence: each new pose is executed group by group.
    Sequence,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WatchdogAction {
    /// Stop where the arm is.
    Hold,
    /// Go slowly (at `neutral_velocity_dps`) to each joint's `neutral_deg`.
    Neutral,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExitAction {
    /// Move slowly to each joint's rest pose (`rest_deg` of nico.toml), wait until the arms
    /// have settled there (or `park_timeout_ms`), then disable torque: nothing drops.
    Park,
    /// Disable torque at once: the arms go limp (and fall under their weight).
    TorqueOff,
    /// Keep torque on at the last goal.
    Hold,
}

/// One step of the motion sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceGroup {
    pub name: String,
    /// NICO joint names moved in this step.
    pub joints: Vec<String>,
    /// Settled when every joint is within this of its goal...
    pub tolerance_deg: f64,
    /// ... or after this long, whichever comes first.
    pub timeout_ms: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceConfig {
    pub groups: Vec<SequenceGroup>,
}

impl Default for SequenceConfig {
    /// Shoulders, then elbows, then wrists (the paper's order of execution).
    fn default() -> Self {
        let names = |suffixes: &[&str]| -> Vec<String> {
            ["l_", "r_"].iter().flat_map(|p| suffixes.iter().map(move |s| format!("{p}{s}"))).collect()
        };
        Self {
            groups: vec![
                SequenceGroup {
                    name: "shoulders".into(),
                    joints: names(&["shoulder_z", "shoulder_y", "arm_x"]),
                    tolerance_deg: 3.0,
                    timeout_ms: 2000,
                },
                SequenceGroup {
                    name: "elbows".into(),
                    joints: names(&["elbow_y"]),
                    tolerance_deg: 3.0,
                    timeout_ms: 1500,
                },
                SequenceGroup {
                    name: "wrists".into(),
                    joints: names(&["wrist_z", "wrist_x"]),
                    tolerance_deg: 3.0,
                    timeout_ms: 1500,
                },
            ],
        }
    }
}

/// The whole of `config/motors.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorsConfig {
    /// Start the servo emulator on a pty in-process and drive it through the real driver
    /// instead of opening `bus.port` of config/nico.toml.
    #[serde(default = "yes")]
    pub simulate: bool,
    #[serde(default = "default_mode")]
    pub mode: MotionMode,
    /// Control cycles per second (one sync write of all goals each).
    #[serde(default = "default_cycle_hz")]
    pub cycle_hz: f64,
    /// Read the servos' state back at most this often (0: every cycle).
    #[serde(default = "default_state_read_period_ms")]
    pub state_read_period_ms: u64,
    /// No fresh goal for this long triggers `watchdog_action`.
    #[serde(default = "default_watchdog_ms")]
    pub watchdog_ms: u64,
    #[serde(default = "default_watchdog_action")]
    pub watchdog_action: WatchdogAction,
    /// Speed of moves to the neutral pose (start-up and watchdog), NICO degrees per second.
    #[serde(default = "default_neutral_velocity")]
    pub neutral_velocity_dps: f64,
    /// How the arms get from where they are at start (their present positions) to the first
    /// goal: over this time, each joint at the speed that covers its own distance in it; 0: at
    /// `start_ramp_velocity_dps` instead. A servo whose hardware error clears ramps the same way.
    #[serde(default = "default_start_ramp_ms")]
    pub start_ramp_ms: u64,
    /// The ramp's speed when `start_ramp_ms` is 0, NICO degrees per second.
    #[serde(default = "default_start_ramp_velocity")]
    pub start_ramp_velocity_dps: f64,
    #[serde(default = "default_on_exit")]
    pub on_exit: ExitAction,
    /// Speed of the move to the rest pose when parking, NICO degrees per second.
    #[serde(default = "default_park_velocity")]
    pub park_velocity_dps: f64,
    /// Parked when every joint is within this of its rest pose...
    #[serde(default = "default_park_tolerance")]
    pub park_tolerance_deg: f64,
    /// ... or after this long (then torque goes off wherever the arms are).
    #[serde(default = "default_park_timeout_ms")]
    pub park_timeout_ms: u64,
    /// Servo-side velocity limit (Profile Velocity / Moving Speed), degrees per second; a
    /// backstop above the per-joint limits the controller applies. 0 = the servo's maximum.
    #[serde(default = "default_profile_velocity")]
    pub profile_velocity_dps: f64,
    /// Servo-side acceleration limit, degrees per second squared; 0 = unlimited.
    #[serde(default)]
    pub profile_acceleration_dps2: f64,
    /// Refuse to start unless every configured servo answers (else absent servos are reported
    /// and skipped).
    #[serde(default = "yes")]
    pub require_all_servos: bool,
    /// A servo that failed 3 reads in a row is retried only this often, so it cannot slow the
    /// control loop of the others.
    #[serde(default = "default_fault_retry_ms")]
    pub fault_retry_ms: u64,
    /// How long to wait for a servo's reply (the SDK's 34 ms is the default); a loaded host
    /// may need more.
    #[serde(default = "default_reply_timeout_ms")]
    pub reply_timeout_ms: u64,
    #[serde(default)]
    pub sequence: SequenceConfig,
}

fn yes() -> bool {
    true
}
fn default_mode() -> MotionMode {
    MotionMode::Tracking
}
fn default_cycle_hz() -> f64 {
    100.0
}
fn default_state_read_period_ms() -> u64 {
    0
}
fn default_watchdog_ms() -> u64 {
    500
}
fn default_watchdog_action() -> WatchdogAction {
    WatchdogAction::Hold
}
fn default_neutral_velocity() -> f64 {
    20.0
}
fn default_on_exit() -> ExitAction {
    ExitAction::Park
}
fn default_start_ramp_ms() -> u64 {
    3000
}
fn default_start_ramp_velocity() -> f64 {
    20.0
}
fn default_park_velocity() -> f64 {
    30.0
}
fn default_park_tolerance() -> f64 {
    3.0
}
fn default_park_timeout_ms() -> u64 {
    10_000
}

/// The longest park `mimic launch` waits for (it gives the motors stage 30 s after SIGTERM).
pub const MAX_PARK_TIMEOUT_MS: u64 = 20_000;
fn default_profile_velocity() -> f64 {
    240.0
}
fn default_reply_timeout_ms() -> u64 {
    34
}
fn default_fault_retry_ms() -> u64 {
    1000
}

impl Default for MotorsConfig {
    fn default() -> Self {
        Self {
            simulate: true,
            mode: default_mode(),
            cycle_hz: default_cycle_hz(),
            state_read_period_ms: default_state_read_period_ms(),
            watchdog_ms: default_watchdog_ms(),
            watchdog_action: default_watchdog_action(),
            neutral_velocity_dps: default_neutral_velocity(),
            start_ramp_ms: default_start_ramp_ms(),
            start_ramp_velocity_dps: default_start_ramp_velocity(),
            on_exit: default_on_exit(),
            park_velocity_dps: default_park_velocity(),
            park_tolerance_deg: default_park_tolerance(),
            park_timeout_ms: default_park_timeout_ms(),
            profile_velocity_dps: default_profile_velocity(),
            profile_acceleration_dps2: 0.0,
            require_all_servos: true,
            fault_retry_ms: default_fault_retry_ms(),
            reply_timeout_ms: default_reply_timeout_ms(),
            sequence: SequenceConfig::default(),
        }
    }
}

impl MotorsConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// `config/motors.toml` of this repository.
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&mimic_common::config::config_dir().join("motors.toml"))
    }
}

impl Validate for MotorsConfig {
    fn validate(&self) -> Result<(), FieldError> {
        finite("cycle_hz", self.cycle_hz)?;
        if !(1.0..=1000.0).contains(&self.cycle_hz) {
            return Err(FieldError::new("cycle_hz", format!("{} is outside 1..=1000", self.cycle_hz)));
        }
        if self.watchdog_ms == 0 {
            return Err(FieldError::new("watchdog_ms", "must be positive"));
        }
        finite("neutral_velocity_dps", self.neutral_velocity_dps)?;
        if self.neutral_velocity_dps <= 0.0 {
            return Err(FieldError::new("neutral_velocity_dps", "must be positive"));
        }
        if self.start_ramp_ms > 60_000 {
            return Err(FieldError::new("start_ramp_ms", "must be at most 60000 (a minute)"));
        }
        for (field, v) in [
            ("start_ramp_velocity_dps", self.start_ramp_velocity_dps),
            ("park_velocity_dps", self.park_velocity_dps),
            ("park_tolerance_deg", self.park_tolerance_deg),
        ] {
            finite(field, v)?;
            if v <= 0.0 {
                return Err(FieldError::new(field, "must be positive"));
            }
        }
        if !(1..=MAX_PARK_TIMEOUT_MS).contains(&self.park_timeout_ms) {
            return Err(FieldError::new(
                "park_timeout_ms",
                format!(
                    "must be within 1..={MAX_PARK_TIMEOUT_MS} (mimic launch waits 30 s for the motors stage to stop)"
                ),
            ));
        }
        finite("profile_velocity_dps", self.profile_velocity_dps)?;
        if !(0.0..=1000.0).contains(&self.profile_velocity_dps) {
            return Err(FieldError::new("profile_velocity_dps", "must be within 0..=1000 (0 = servo maximum)"));
        }
        finite("profile_acceleration_dps2", self.profile_acceleration_dps2)?;
        if self.profile_acceleration_dps2 < 0.0 {
            return Err(FieldError::new("profile_acceleration_dps2", "must not be negative (0 = unlimited)"));
        }
        if !(1..=1000).contains(&self.reply_timeout_ms) {
            return Err(FieldError::new("reply_timeout_ms", "must be within 1..=1000"));
        }
        if self.sequence.groups.is_empty() {
            return Err(FieldError::new("sequence.groups", "needs at least one group"));
        }
        let mut seen = HashSet::new();
        for (g, group) in self.sequence.groups.iter().enumerate() {
            let f = |name: &str| format!("sequence.groups[{g}] ({}).{name}", group.name);
            if group.joints.is_empty() {
                return Err(FieldError::new(f("joints"), "is empty"));
            }
            for name in &group.joints {
                if NicoJoint::from_name(name).is_none() {
                    return Err(FieldError::new(f("joints"), format!("`{name}` is not one of NICO's arm joints")));
                }
                if !seen.insert(name.clone()) {
                    return Err(FieldError::new(f("joints"), format!("`{name}` is in more than one group")));
                }
            }
            finite(&f("tolerance_deg"), group.tolerance_deg)?;
            if group.tolerance_deg <= 0.0 {
                return Err(FieldError::new(f("tolerance_deg"), "must be positive"));
            }
            if group.timeout_ms == 0 {
                return Err(FieldError::new(f("timeout_ms"), "must be positive"));
            }
        }
        if let Some(missing) = NicoJoint::all().find(|j| !seen.contains(&j.name())) {
            return Err(FieldError::new(
                "sequence.groups",
                format!("joint {missing} is in no group (every arm joint must move in some step)"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    #[test]
    fn repository_motors_toml_is_valid() {
        let cfg = MotorsConfig::load_default().unwrap();
        assert_eq!(cfg.sequence.groups.len(), 3);
        MotorsConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_fields_are_named() {
        let err = parse_toml::<MotorsConfig>("bogus = 1", Path::new("m.toml")).unwrap_err().to_string();
        assert!(err.contains("bogus"), "{err}");
        let err = parse_toml::<MotorsConfig>("mode = \"dance\"", Path::new("m.toml")).unwrap_err().to_string();
        assert!(err.contains("mode") || err.contains("dance"), "{err}");
        let err = parse_toml::<MotorsConfig>("cycle_hz = 0.0", Path::new("m.toml")).unwrap_err().to_string();
        assert!(err.contains("cycle_hz"), "{err}");
        let text = "[sequence]\n[[sequence.groups]]\nname = \"all\"\njoints = [\"l_elbow_y\"]\ntolerance_deg = 2.0\ntimeout_ms = 100\n";
        let err = parse_toml::<MotorsConfig>(text, Path::new("m.toml")).unwrap_err().to_string();
        assert!(err.contains("sequence.groups") && err.contains("in no group"), "{err}");
        let text = text.replace("l_elbow_y", "l_knee");
        let err = parse_toml::<MotorsConfig>(&text, Path::new("m.toml")).unwrap_err().to_string();
        assert!(err.contains("l_knee"), "{err}");
    }
}
