//! Calibrating the angle -> motor map of `nico.toml`: the two reference poses of each joint in
//! words (the ends of its analytic interval, in the paper's conventions), the checks a measured
//! pair of endpoints must pass, and writing them back into the file with its comments and layout
//! kept (`toml_edit`), a backup beside it. `mimic servo calibrate` drives the servos; this module
//! knows the file and the conventions.

use std::path::{Path, PathBuf};

use mimic_common::config::{parse_toml, ConfigError};
use mimic_common::{ArmJoint, NicoJoint};

use crate::config::{JointConfig, NicoConfig};

/// The smallest span between the two endpoints: closer ones are two readings of one pose.
pub const MIN_SPAN_DEG: f64 = 2.0;

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("{joint}: both poses read {a:.1} and {b:.1} degrees, less than {MIN_SPAN_DEG} apart: the joint did not move between them")]
    NoSpan { joint: String, a: f64, b: f64 },
    #[error("{joint}: the measured endpoints [{new0:.1}, {new1:.1}] run the other way than nico.toml's [{old0:.1}, {old1:.1}]; this inverts the joint's sense (NICO would move it against the person): check the poses, or pass --allow-reverse if the servo is mounted the other way")]
    Reversed { joint: String, old0: f64, old1: f64, new0: f64, new1: f64 },
    #[error("{path}: not a TOML document")]
    Parse {
        path: PathBuf,
        #[source]
        source: toml_edit::TomlError,
    },
    #[error("{path}: no [[joints]] entry named {joint}")]
    NoSuchJoint { path: PathBuf, joint: String },
    #[error("{path}: joints.{joint}.motor_deg is not an array of two numbers")]
    NotAPair { path: PathBuf, joint: String },
    #[error("the calibrated nico.toml would be invalid")]
    Invalid(#[source] ConfigError),
    #[error("cannot write {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// One joint's new endpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Endpoints {
    pub joint: String,
    /// What nico.toml had: `motor_deg`.
    pub old_deg: [f64; 2],
    /// Measured at the two reference poses, NICO degrees, rounded to 0.1.
    pub new_deg: [f64; 2],
}

/// Checks a measured pair for `joint` (rounded to 0.1 degree): the two readings must differ, and
/// run the same way as the configured pair unless `allow_reverse`.
pub fn check_endpoints(
    joint: &JointConfig,
    measured_deg: [f64; 2],
    allow_reverse: bool,
) -> Result<Endpoints, CalibrationError> {
    let round = |v: f64| (v * 10.0).round() / 10.0;
    let new_deg = [round(measured_deg[0]), round(measured_deg[1])];
    let old_deg = joint.motor_deg;
    if (new_deg[1] - new_deg[0]).abs() < MIN_SPAN_DEG {
        return Err(CalibrationError::NoSpan { joint: joint.name.clone(), a: new_deg[0], b: new_deg[1] });
    }
    let old_sense = (old_deg[1] - old_deg[0]).signum();
    let new_sense = (new_deg[1] - new_deg[0]).signum();
    if old_sense != 0.0 && new_sense != old_sense && !allow_reverse {
        return Err(CalibrationError::Reversed {
            joint: joint.name.clone(),
            old0: old_deg[0],
            old1: old_deg[1],
            new0: new_deg[0],
            new1: new_deg[1],
        });
    }
    Ok(Endpoints { joint: joint.name.clone(), old_deg, new_deg })
}

/// `text` (a nico.toml) with each joint's `motor_deg` replaced, everything else (comments,
/// order, spacing) as it was; the result is validated like any nico.toml (`origin` names it in
/// errors).
pub fn write_endpoints(text: &str, origin: &Path, updates: &[Endpoints]) -> Result<String, CalibrationError> {
    let mut doc: toml_edit::DocumentMut =
        text.parse().map_err(|source| CalibrationError::Parse { path: origin.to_path_buf(), source })?;
    for update in updates {
        let no_joint = || CalibrationError::NoSuchJoint { path: origin.to_path_buf(), joint: update.joint.clone() };
        let joints = doc.get_mut("joints").and_then(|j| j.as_array_of_tables_mut()).ok_or_else(no_joint)?;
        let table = joints
            .iter_mut()
            .find(|t| t.get("name").and_then(|n| n.as_str()) == Some(update.joint.as_str()))
            .ok_or_else(no_joint)?;
        let pair =
            table.get_mut("motor_deg").and_then(|v| v.as_array_mut()).filter(|a| a.len() == 2).ok_or_else(|| {
                CalibrationError::NotAPair { path: origin.to_path_buf(), joint: update.joint.clone() }
            })?;
        pair.replace(0, update.new_deg[0]);
        pair.replace(1, update.new_deg[1]);
    }
    let out = doc.to_string();
    parse_toml::<NicoConfig>(&out, origin).map_err(CalibrationError::Invalid)?;
    Ok(out)
}

/// Writes `text` to `path` (a temporary file renamed over it, so a reader never sees half of
/// it); an existing file is first copied to `<path>.bak-<unix seconds>`, which is returned.
pub fn save_with_backup(path: &Path, text: &str) -> Result<Option<PathBuf>, CalibrationError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| CalibrationError::Io { path: p, source }
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let backup = if path.is_file() {
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        let mut name = path.as_os_str().to_owned();
        name.push(format!(".bak-{secs}"));
        let backup = PathBuf::from(name);
        std::fs::copy(path, &backup).map_err(io(&backup))?;
        Some(backup)
    } else {
        None
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, text).and_then(|_| std::fs::rename(&tmp, path)).map_err(io(path))?;
    Ok(backup)
}

/// The reference pose at which the person holds `joint`'s angle at `theta_deg`, in words (the
/// paper's conventions, `config/nico.toml`'s header): what NICO's arm is to match there.
pub fn pose_description(joint: NicoJoint, theta_deg: f64) -> String {
    let arm = joint.arm.name();
    let t = theta_deg;
    match joint.joint {
        ArmJoint::ShoulderPitch => format!(
            "{arm} arm straight, raised forward in front of the body to {t:.0} degrees from hanging down \
             (0 = hanging down, 90 = pointing forward at shoulder height, 180 = straight up)"
        ),
        ArmJoint::ShoulderRoll => format!(
            "{arm} arm straight at shoulder height, swung in the horizontal plane to {t:.0} degrees \
             (90 = pointing straight forward, 180 = straight out to the side, above 180 = behind the line \
             of the shoulders)"
        ),
        ArmJoint::ShoulderYaw => format!(
            "{arm} upper arm turned about the vertical through the shoulder by {t:.0} degrees (0 = neutral); \
             the reconstruction holds this joint at its neutral, so these endpoints are not used"
        ),
        ArmJoint::ElbowBend => format!(
            "{arm} upper arm hanging at the side, elbow bent to an inner angle of {t:.0} degrees \
             (180 = straight, 90 = forearm pointing forward)"
        ),
        ArmJoint::ForearmRotation => format!(
            "{arm} arm straight out to the side (T-pose), forearm turned to {t:.0} degrees \
             (180 = palm down, 90 = palm facing forward, 270 = palm facing backward)"
        ),
        ArmJoint::WristBend => format!(
            "{arm} arm straight out to the side, palm down, hand bent at the wrist to {t:.0} degrees \
             (180 = in line with the forearm, less = bent toward the palm, more = toward the back of the hand)"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::config_dir;

    fn shipped() -> (String, NicoConfig) {
        let text = std::fs::read_to_string(config_dir().join("nico.toml")).unwrap();
        let cfg = parse_toml(&text, Path::new("nico.toml")).unwrap();
        (text, cfg)
    }

    #[test]
    fn endpoints_are_written_with_every_comment_kept_and_the_result_validated() {
        let (text, cfg) = shipped();
        let elbow = cfg.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
        let e = check_endpoints(elbow, [91.26, 3.04], false).unwrap();
        assert_eq!(e.new_deg, [91.3, 3.0]);
        let out = write_endpoints(&text, Path::new("nico.toml"), &[e]).unwrap();
        let back: NicoConfig = parse_toml(&out, Path::new("nico.toml")).unwrap();
        assert_eq!(back.joints.iter().find(|j| j.name == "l_elbow_y").unwrap().motor_deg, [91.3, 3.0]);
        // Only the one value pair changed; every comment line survives.
        let changed: Vec<(&str, &str)> = text.lines().zip(out.lines()).filter(|(a, b)| a != b).collect();
        assert_eq!(changed, [("motor_deg = [100.0, 0.0]", "motor_deg = [91.3, 3.0]")]);
        assert_eq!(text.lines().count(), out.lines().count());
        // The comment beside l_shoulder_y's endpoints is kept when they change.
        let pitch = cfg.joints.iter().find(|j| j.name == "l_shoulder_y").unwrap();
        let e = check_endpoints(pitch, [2.0, -170.0], false).unwrap();
        let out = write_endpoints(&text, Path::new("nico.toml"), &[e]).unwrap();
        assert!(out.contains("# Negative raises the arm forward"));
    }

    #[test]
    fn an_inversion_an_empty_span_or_an_invalid_result_is_refused() {
        let (text, cfg) = shipped();
        let elbow = cfg.joints.iter().find(|j| j.name == "l_elbow_y").unwrap();
        let err = check_endpoints(elbow, [0.0, 90.0], false).unwrap_err();
        assert!(
            matches!(err, CalibrationError::Reversed { .. }) && err.to_string().contains("--allow-reverse"),
            "{err}"
        );
        assert_eq!(check_endpoints(elbow, [0.0, 90.0], true).unwrap().new_deg, [0.0, 90.0]);
        assert!(matches!(check_endpoints(elbow, [10.0, 11.0], true), Err(CalibrationError::NoSpan { .. })));
        // Outside the joint's limits: nico.toml's own validation names the field.
        let e = Endpoints { joint: "l_elbow_y".into(), old_deg: [100.0, 0.0], new_deg: [120.0, 0.0] };
        let err = write_endpoints(&text, Path::new("user/nico.toml"), &[e]).unwrap_err();
        let CalibrationError::Invalid(inner) = &err else { panic!("{err}") };
        assert!(inner.to_string().contains("motor_deg[0]") && inner.to_string().contains("user/nico.toml"), "{inner}");
        let e = Endpoints { joint: "l_knee".into(), old_deg: [0.0, 1.0], new_deg: [0.0, 1.0] };
        assert!(matches!(write_endpoints(&text, Path::new("n"), &[e]), Err(CalibrationError::NoSuchJoint { .. })));
    }

    #[test]
    fn saving_keeps_a_backup_of_the_file_it_replaces() {
        let dir = std::env::temp_dir().join(format!("nico-calibration-save-{}", std::process::id()));
        let path = dir.join("sub").join("nico.toml");
        assert_eq!(save_with_backup(&path, "a = 1\n").unwrap(), None);
        let backup = save_with_backup(&path, "a = 2\n").unwrap().unwrap();
        assert_eq!(std::fs::read_to_string(&backup).unwrap(), "a = 1\n");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "a = 2\n");
        assert!(backup.file_name().unwrap().to_string_lossy().starts_with("nico.toml.bak-"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_joint_has_a_description_naming_the_angle() {
        for j in NicoJoint::all() {
            let d = pose_description(j, 135.0);
            assert!(d.contains("135 degrees") && d.starts_with(j.arm.name()), "{d}");
        }
    }
}
