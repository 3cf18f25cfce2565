//! `config/nico.toml`: NICO's arm servos and how reconstructed angles map onto them.

use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

use mimic_common::config::{config_dir, finite, load_toml, ConfigError, FieldError, Validate};
use mimic_common::NicoJoint;

/// Dynamixel protocol of a bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Protocol {
    #[serde(rename = "1.0")]
    V1,
    #[serde(rename = "2.0")]
    V2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ServoModel {
    #[serde(rename = "MX-28")]
    Mx28,
    #[serde(rename = "MX-64")]
    Mx64,
}

impl ServoModel {
    /// Model number in the control table: Protocol 1.0 firmware / MX(2.0) firmware.
    pub fn model_number(self, protocol: Protocol) -> u16 {
        match (self, protocol) {
            (ServoModel::Mx28, Protocol::V1) => 29,
            (ServoModel::Mx28, Protocol::V2) => 30,
            (ServoModel::Mx64, Protocol::V1) => 310,
            (ServoModel::Mx64, Protocol::V2) => 311,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            ServoModel::Mx28 => "MX-28",
            ServoModel::Mx64 => "MX-64",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    Direct,
    Indirect,
}

impl Orientation {
    pub fn sign(self) -> f64 {
        match self {
            Orientation::Direct => 1.0,
            Orientation::Indirect => -1.0,
        }
    }
}

/// The serial bus the arm servos hang on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// Serial device (e.g. `/dev/ttyACM0`) or the link a `mimic servo-sim` created.
    pub port: String,
    pub baud: u32,
    pub protocol: Protocol,
}

/// One arm joint: its servo, NICO's limits and the paper's linear map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// NICO's joint name, e.g. `l_shoulder_y`.
    pub name: String,
    pub servo_id: u8,
    pub model: ServoModel,
    /// NICO joint angle limits [min, max] in degrees; no goal ever leaves them.
    pub limits_deg: [f64; 2],
    /// The paper's analytic interval [theta_min, theta_max] (degrees of the reconstructed angle).
    pub analytic_deg: [f64; 2],
    /// NICO joint angles m(theta_min), m(theta_max) in degrees (reversed endpoints reverse the map).
    pub motor_deg: [f64; 2],
    /// NICO's per-motor offset (degrees): joint = orientation * servo - offset.
    #[serde(default)]
    pub offset_deg: f64,
    #[serde(default = "default_orientation")]
    pub orientation: Orientation,
    /// Goal at start and the watchdog's neutral pose (NICO degrees).
    #[serde(default)]
    pub neutral_deg: f64,
    /// Where the motors stage parks the joint before it turns torque off (`on_exit = "park"`),
    /// NICO degrees; absent: `neutral_deg`.
    #[serde(default)]
    pub rest_deg: Option<f64>,
    /// Velocity limit for streamed goals (NICO degrees per second).
    #[serde(default = "default_max_velocity")]
    pub max_velocity_dps: f64,
}

fn default_orientation() -> Orientation {
    Orientation::Direct
}
fn default_max_velocity() -> f64 {
    120.0
}

/// Encoder resolution of MX servos: 4096 ticks per turn, pypot's conversion uses 4095.
pub const MX_TICKS_MAX: u32 = 4095;

impl JointConfig {
    pub fn joint(&self) -> Option<NicoJoint> {
        NicoJoint::from_name(&self.name)
    }

    /// The parking pose of the joint: `rest_deg`, else `neutral_deg`.
    pub fn rest_deg(&self) -> f64 {
        self.rest_deg.unwrap_or(self.neutral_deg)
    }

    /// Clamps a NICO joint angle to the joint limits.
    pub fn clamp_to_limits(&self, deg: f64) -> f64 {
        deg.clamp(self.limits_deg[0], self.limits_deg[1])
    }

    /// NICO joint degrees -> servo ticks (pypot's MX conversion, offset and orientation applied).
    pub fn deg_to_ticks(&self, joint_deg: f64) -> u32 {
        let servo_deg = self.orientation.sign() * (joint_deg + self.offset_deg);
        let t = (MX_TICKS_MAX as f64 * (180.0 + servo_deg) / 360.0).round();
        t.clamp(0.0, MX_TICKS_MAX as f64) as u32
    }

    /// Servo ticks -> NICO joint degrees (inverse of [`Self::deg_to_ticks`] up to rounding).
    pub fn ticks_to_deg(&self, ticks: u32) -> f64 {
        let servo_deg = 360.0 * ticks as f64 / MX_TICKS_MAX as f64 - 180.0;
        self.orientation.sign() * servo_deg - self.offset_deg
    }
}

/// The whole of `config/nico.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NicoConfig {
    pub bus: BusConfig,
    pub joints: Vec<JointConfig>,
}

/// Overrides the user's config folder ([`user_config_dir`]); empty: no user folder (the tests
/// set it so, so that a calibration on the machine never changes what they check).
pub const USER_CONFIG_DIR_ENV: &str = "MIMIC_USER_CONFIG_DIR";

/// The user's own config folder, outside the repository, so that pulling a new version never
/// overwrites a calibration: `$MIMIC_USER_CONFIG_DIR`, else `$XDG_CONFIG_HOME/nico-mimic`, else
/// `~/.config/nico-mimic` (the XDG base directory rule). `None` when none can be named.
pub fn user_config_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os(USER_CONFIG_DIR_ENV) {
        return (!dir.is_empty()).then(|| PathBuf::from(dir));
    }
    let absolute = |v: std::ffi::OsString| Some(PathBuf::from(v)).filter(|p| p.is_absolute());
    if let Some(xdg) = std::env::var_os("XDG_CONFIG_HOME").and_then(absolute) {
        return Some(xdg.join("nico-mimic"));
    }
    std::env::var_os("HOME").and_then(absolute).map(|home| home.join(".config").join("nico-mimic"))
}

impl NicoConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }

    /// `config/nico.toml` of this repository: the shipped, uncalibrated map.
    pub fn shipped_path() -> PathBuf {
        config_dir().join("nico.toml")
    }

    /// `nico.toml` in the user's config folder (`mimic servo calibrate` writes it), whether it
    /// exists or not.
    pub fn user_path() -> Option<PathBuf> {
        user_config_dir().map(|d| d.join("nico.toml"))
    }

    /// The file the programs use when none is named: the user's calibrated `nico.toml` when it
    /// exists, else the shipped one.
    pub fn in_effect_path() -> PathBuf {
        Self::user_path().filter(|p| p.is_file()).unwrap_or_else(Self::shipped_path)
    }

    /// `config/nico.toml` of this repository (the shipped file, whatever the user calibrated).
    pub fn load_default() -> Result<Self, ConfigError> {
        Self::load(&Self::shipped_path())
    }

    pub fn joint(&self, joint: NicoJoint) -> Option<&JointConfig> {
        self.joints.iter().find(|j| j.joint() == Some(joint))
    }

    /// Joint configs in [`NicoJoint::index`] order (validation guarantees all twelve exist).
    pub fn by_index(&self) -> Vec<&JointConfig> {
        NicoJoint::all().filter_map(|j| self.joint(j)).collect()
    }
}

impl Validate for NicoConfig {
    fn validate(&self) -> Result<(), FieldError> {
        if self.bus.port.trim().is_empty() {
            return Err(FieldError::new("bus.port", "must name a serial device or link"));
        }
        const BAUDS: [u32; 9] =
            [9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000, 10_500_000];
        if !BAUDS.contains(&self.bus.baud) {
            return Err(FieldError::new(
                "bus.baud",
                format!("{} is not a Dynamixel baud rate (one of {BAUDS:?})", self.bus.baud),
            ));
        }
        let mut names = HashSet::new();
        let mut ids = HashSet::new();
        for (i, j) in self.joints.iter().enumerate() {
            let f = |name: &str| format!("joints[{i}] ({}).{name}", j.name);
            if j.joint().is_none() {
                return Err(FieldError::new(
                    f("name"),
                    "not one of NICO's arm joints (l_/r_ + shoulder_z, shoulder_y, arm_x, elbow_y, wrist_z, wrist_x)",
                ));
            }
            if !names.insert(j.name.clone()) {
                return Err(FieldError::new(f("name"), "appears twice"));
            }
            if j.servo_id > 252 {
                return Err(FieldError::new(f("servo_id"), "must be 0..=252 (253+ are reserved by the protocol)"));
            }
            if !ids.insert(j.servo_id) {
                return Err(FieldError::new(f("servo_id"), format!("{} is used by another joint", j.servo_id)));
            }
            for (k, v) in j.limits_deg.iter().chain(&j.analytic_deg).chain(&j.motor_deg).enumerate() {
                let which = [
                    "limits_deg[0]",
                    "limits_deg[1]",
                    "analytic_deg[0]",
                    "analytic_deg[1]",
                    "motor_deg[0]",
                    "motor_deg[1]",
                ][k];
                finite(&f(which), *v)?;
            }
            finite(&f("offset_deg"), j.offset_deg)?;
            finite(&f("neutral_deg"), j.neutral_deg)?;
            if j.limits_deg[0] >= j.limits_deg[1] {
                return Err(FieldError::new(f("limits_deg"), "min must be below max"));
            }
            if j.analytic_deg[0] >= j.analytic_deg[1] {
                return Err(FieldError::new(f("analytic_deg"), "theta_min must be below theta_max"));
            }
            for (k, m) in j.motor_deg.iter().enumerate() {
                if *m < j.limits_deg[0] || *m > j.limits_deg[1] {
                    return Err(FieldError::new(
                        f(&format!("motor_deg[{k}]")),
                        format!("{m} lies outside limits_deg {:?}", j.limits_deg),
                    ));
                }
            }
            if j.neutral_deg < j.limits_deg[0] || j.neutral_deg > j.limits_deg[1] {
                return Err(FieldError::new(
                    f("neutral_deg"),
                    format!("{} lies outside limits_deg {:?}", j.neutral_deg, j.limits_deg),
                ));
            }
            if let Some(rest) = j.rest_deg {
                finite(&f("rest_deg"), rest)?;
                if rest < j.limits_deg[0] || rest > j.limits_deg[1] {
                    return Err(FieldError::new(
                        f("rest_deg"),
                        format!("{rest} lies outside limits_deg {:?}", j.limits_deg),
                    ));
                }
            }
            if !(j.max_velocity_dps.is_finite() && j.max_velocity_dps > 0.0) {
                return Err(FieldError::new(f("max_velocity_dps"), "must be a positive number"));
            }
        }
        for joint in NicoJoint::all() {
            if !names.contains(&joint.name()) {
                return Err(FieldError::new("joints", format!("joint {} is missing", joint.name())));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    fn default_text() -> String {
        std::fs::read_to_string(config_dir().join("nico.toml")).unwrap()
    }

    #[test]
    fn repository_nico_toml_is_valid_and_complete() {
        let cfg = NicoConfig::load_default().unwrap();
        assert_eq!(cfg.by_index().len(), 12);
        let l_pitch = cfg.joint(NicoJoint::from_name("l_shoulder_y").unwrap()).unwrap();
        assert_eq!(l_pitch.servo_id, 2);
    }

    #[test]
    fn bad_fields_are_named() {
        let text = default_text().replacen("servo_id = 2\n", "servo_id = 4\n", 1);
        let err = parse_toml::<NicoConfig>(&text, Path::new("nico.toml")).unwrap_err().to_string();
        assert!(err.contains("servo_id") && err.contains("l_arm_x") && err.contains("used by another joint"), "{err}");

        let text = default_text().replacen("baud = 1000000", "baud = 12345", 1);
        let err = parse_toml::<NicoConfig>(&text, Path::new("nico.toml")).unwrap_err().to_string();
        assert!(err.contains("bus.baud"), "{err}");

        let text = default_text().replacen("protocol = \"2.0\"", "protocol = \"3.0\"", 1);
        let err = parse_toml::<NicoConfig>(&text, Path::new("nico.toml")).unwrap_err().to_string();
        assert!(err.contains("protocol"), "{err}");

        let text = default_text().replacen("[[joints]]", "[[joints]]\nbogus = 1", 1);
        let err = parse_toml::<NicoConfig>(&text, Path::new("nico.toml")).unwrap_err().to_string();
        assert!(err.contains("bogus"), "{err}");
    }

    #[test]
    fn the_users_file_overrides_the_shipped_one_only_when_it_exists() {
        // One test touches the environment, so no other test here sees it change.
        let before = std::env::var_os(USER_CONFIG_DIR_ENV);
        let dir = std::env::temp_dir().join(format!("nico-user-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::env::set_var(USER_CONFIG_DIR_ENV, &dir);
        assert_eq!(NicoConfig::user_path(), Some(dir.join("nico.toml")));
        assert_eq!(NicoConfig::in_effect_path(), NicoConfig::shipped_path());
        std::fs::write(dir.join("nico.toml"), default_text()).unwrap();
        assert_eq!(NicoConfig::in_effect_path(), dir.join("nico.toml"));
        std::env::set_var(USER_CONFIG_DIR_ENV, "");
        assert_eq!(NicoConfig::user_path(), None);
        assert_eq!(NicoConfig::in_effect_path(), NicoConfig::shipped_path());
        match before {
            Some(v) => std::env::set_var(USER_CONFIG_DIR_ENV, v),
            None => std::env::remove_var(USER_CONFIG_DIR_ENV),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ticks_conversion_follows_pypot() {
        let mut j = NicoConfig::load_default().unwrap().joints[0].clone();
        j.offset_deg = 0.0;
        j.orientation = Orientation::Direct;
        assert_eq!(j.deg_to_ticks(0.0), 2048); // round(4095 * 0.5) = 2048 (2047.5 rounds away from zero)
        assert_eq!(j.deg_to_ticks(-180.0), 0);
        assert_eq!(j.deg_to_ticks(180.0), 4095);
        assert_eq!(j.deg_to_ticks(500.0), 4095);
        j.offset_deg = 32.0;
        let t = j.deg_to_ticks(10.0);
        assert!((j.ticks_to_deg(t) - 10.0).abs() < 360.0 / 4095.0);
        j.orientation = Orientation::Indirect;
        let t = j.deg_to_ticks(10.0);
        assert!((j.ticks_to_deg(t) - 10.0).abs() < 360.0 / 4095.0);
    }
}
