//! The dataset manifest: one JSON record per image with the reference angles of both arms.
//!
//! Only what evaluation needs is read: `image` and `truth_deg` are required; `table_deg`,
//! `body`, `pose` and `view_deg` are optional so that users can evaluate their own recordings
//! (which have no paper-table pose). Other fields (`joints_3d_cam_m`, `camera`, ...) are ignored.
//! Every problem is reported with the line and the field that has it.

use mimic_common::{Arm, ArmJoint};
use serde_json::Value;
use std::path::Path;

use crate::EvalError;

/// Reference angles of one arm, degrees, indexed like [`ArmJoint::EVALUATED`]; `None` where the
/// dataset does not know the angle (JSON `null`).
pub type ArmReference = [Option<f64>; 5];

/// The label of an absent `body`, `pose` or `view_deg`.
pub const UNKNOWN: &str = "unknown";

/// One image of the dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct ManifestRecord {
    /// 1-based line in the manifest file.
    pub line: usize,
    /// Image path relative to the manifest's folder; the join key with landmark records' `source`.
    pub image: String,
    /// Participant / body id ("unknown" when absent).
    pub body: String,
    /// Pose label (the paper's table row for the development set; "unknown" when absent).
    pub pose: String,
    pub view_deg: Option<f64>,
    /// Angles from the true 3D joints, per arm ([`Arm::index`]).
    pub truth_deg: [ArmReference; 2],
    /// The paper's table angles, when the dataset has them.
    pub table_deg: Option<[ArmReference; 2]>,
    /// The camera's horizontal focal length in pixels (`camera.K[0][0]`), when the record has it.
    pub focal_px: Option<f64>,
}

impl ManifestRecord {
    /// Label of the record's view for grouping ("unknown" when absent).
    pub fn view_label(&self) -> String {
        match self.view_deg {
            Some(v) if v.fract() == 0.0 => format!("{}", v as i64),
            Some(v) => format!("{v}"),
            None => UNKNOWN.to_string(),
        }
    }
}

fn invalid(path: &str, line: usize, field: &str, reason: impl Into<String>) -> EvalError {
    EvalError::Manifest { path: path.to_string(), line, field: field.to_string(), reason: reason.into() }
}

fn label_field(obj: &serde_json::Map<String, Value>, key: &str, path: &str, line: usize) -> Result<String, EvalError> {
    match obj.get(key) {
        None | Some(Value::Null) => Ok(UNKNOWN.to_string()),
        Some(Value::String(s)) if !s.is_empty() => Ok(s.clone()),
        Some(Value::Number(n)) => Ok(n.to_string()),
        Some(other) => Err(invalid(path, line, key, format!("expected a string or a number, found {other}"))),
    }
}

fn arm_angles(v: &Value, field: &str, path: &str, line: usize) -> Result<[ArmReference; 2], EvalError> {
    let obj = v.as_object().ok_or_else(|| invalid(path, line, field, "expected an object with `left` and `right`"))?;
    let mut out = [[None; 5]; 2];
    for arm in Arm::BOTH {
        let arm_field = format!("{field}.{}", arm.name());
        let arm_obj = obj
            .get(arm.name())
            .ok_or_else(|| invalid(path, line, &arm_field, "missing"))?
            .as_object()
            .ok_or_else(|| invalid(path, line, &arm_field, "expected an object of angles"))?;
        for (k, joint) in ArmJoint::EVALUATED.iter().enumerate() {
            let joint_field = format!("{arm_field}.{}", joint.name());
            out[arm.index()][k] = match arm_obj.get(joint.name()) {
                None => return Err(invalid(path, line, &joint_field, "missing (use null when unknown)")),
                Some(Value::Null) => None,
                Some(Value::Number(n)) => match n.as_f64().filter(|x| x.is_finite()) {
                    Some(x) => Some(x),
                    None => return Err(invalid(path, line, &joint_field, "not a finite number")),
                },
                Some(other) => {
                    return Err(invalid(
                        path,
                        line,
                        &joint_field,
                        format!("expected degrees (a number), found {other}"),
                    ))
                }
            };
        }
    }
    Ok(out)
}

/// Parses one manifest line.
pub fn parse_record(text: &str, path: &str, line: usize) -> Result<ManifestRecord, EvalError> {
    let value: Value =
        serde_json::from_str(text).map_err(|e| invalid(path, line, "<record>", format!("not JSON: {e}")))?;
    let obj = value.as_object().ok_or_else(|| invalid(path, line, "<record>", "expected a JSON object"))?;
    let image = match obj.get("image") {
        Some(Value::String(s)) if !s.is_empty() => s.clone(),
        Some(other) => {
            return Err(invalid(path, line, "image", format!("expected a non-empty path string, found {other}")))
        }
        None => return Err(invalid(path, line, "image", "missing")),
    };
    let view_deg = match obj.get("view_deg") {
        None | Some(Value::Null) => None,
        Some(Value::Number(n)) => Some(n.as_f64().ok_or_else(|| invalid(path, line, "view_deg", "not a number"))?),
        Some(other) => {
            return Err(invalid(path, line, "view_deg", format!("expected degrees (a number), found {other}")))
        }
    };
    let truth_deg = arm_angles(
        obj.get("truth_deg").ok_or_else(|| invalid(path, line, "truth_deg", "missing"))?,
        "truth_deg",
        path,
        line,
    )?;
    let table_deg = match obj.get("table_deg") {
        None | Some(Value::Null) => None,
        Some(v) => Some(arm_angles(v, "table_deg", path, line)?),
    };
    let focal_px = match obj.get("camera").and_then(|c| c.get("K")) {
        None | Some(Value::Null) => None,
        Some(k) => match k.get(0).and_then(|row| row.get(0)).and_then(Value::as_f64) {
            Some(f) if f.is_finite() && f > 0.0 => Some(f),
            _ => return Err(invalid(path, line, "camera.K", "expected a 3x3 matrix with a positive K[0][0]")),
        },
    };
    Ok(ManifestRecord {
        line,
        image,
        body: label_field(obj, "body", path, line)?,
        pose: label_field(obj, "pose", path, line)?,
        view_deg,
        truth_deg,
        table_deg,
        focal_px,
    })
}

/// Parses manifest text (JSON lines; blank lines skipped). `path` only names the source in errors.
pub fn parse_manifest(text: &str, path: &str) -> Result<Vec<ManifestRecord>, EvalError> {
    let mut out: Vec<ManifestRecord> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let rec = parse_record(line, path, i + 1)?;
        if let Some(first) = out.iter().find(|r| r.image == rec.image) {
            return Err(invalid(
                path,
                i + 1,
                "image",
                format!("{:?} already listed on line {}", rec.image, first.line),
            ));
        }
        out.push(rec);
    }
    if out.is_empty() {
        return Err(invalid(path, 0, "<file>", "no records"));
    }
    Ok(out)
}

/// Reads and validates a manifest file.
pub fn read_manifest(path: &Path) -> Result<Vec<ManifestRecord>, EvalError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io { path: p.clone(), source })?;
    parse_manifest(&text, &p)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"image": "a.jpg", "body": "f1", "pose": 3, "view_deg": 30, "truth_deg": {"left": {"shoulder_pitch": 90, "shoulder_roll": 180, "elbow_bend": 90, "forearm_rotation": 90, "wrist_bend": 180}, "right": {"shoulder_pitch": 90.5, "shoulder_roll": 180, "elbow_bend": 90, "forearm_rotation": null, "wrist_bend": 180}}}"#;

    #[test]
    fn reads_the_development_manifest() {
        let path = mimic_common::config::shared_dir().join("data/dev/manifest.jsonl");
        let recs = read_manifest(&path).unwrap();
        assert_eq!(recs.len(), 66);
        assert!(recs.iter().all(|r| r.table_deg.is_some() && r.view_deg.is_some()));
        assert_eq!(recs[0].pose, "1");
        assert_eq!(recs[0].image, "images/f168_p01_v00.jpg");
        assert!(recs.iter().all(|r| r.focal_px.is_some_and(|f| (f - 710.792).abs() < 1e-3)));
    }

    #[test]
    fn optional_fields_and_null_angles() {
        let recs = parse_manifest(GOOD, "m").unwrap();
        let r = &recs[0];
        assert_eq!((r.body.as_str(), r.pose.as_str(), r.view_label().as_str()), ("f1", "3", "30"));
        assert_eq!(r.truth_deg[1][0], Some(90.5));
        assert_eq!(r.truth_deg[1][3], None);
        assert!(r.table_deg.is_none());
        assert!(r.focal_px.is_none());
    }

    #[test]
    fn malformed_records_name_line_and_field() {
        let cases = [
            (
                GOOD.replace(
                    "\"elbow_bend\": 90, \"forearm_rotation\": 90",
                    "\"elbow_bend\": \"x\", \"forearm_rotation\": 90",
                ),
                "truth_deg.left.elbow_bend",
            ),
            (GOOD.replace("\"image\": \"a.jpg\", ", ""), "image"),
            (GOOD.replace(", \"wrist_bend\": 180}}}", "}}}"), "truth_deg.right.wrist_bend"),
            (GOOD.replace("\"view_deg\": 30", "\"view_deg\": \"front\""), "view_deg"),
            (GOOD.replace("truth_deg", "truth"), "truth_deg"),
            (GOOD.replace("\"view_deg\": 30", "\"view_deg\": 30, \"camera\": {\"K\": [[-5, 0, 1]]}"), "camera.K"),
        ];
        for (bad, field) in cases {
            let text = format!("{GOOD}\n\n{}\n", bad.replace("a.jpg", "b.jpg"));
            let err = parse_manifest(&text, "m.jsonl").unwrap_err().to_string();
            assert!(err.contains("m.jsonl:3") && err.contains(field), "{err} should name line 3 and {field}");
        }
        let dup = format!("{GOOD}\n{GOOD}");
        let err = parse_manifest(&dup, "m.jsonl").unwrap_err().to_string();
        assert!(err.contains(":2") && err.contains("image") && err.contains("line 1"), "{err}");
        assert!(parse_manifest("{not json\n", "m").unwrap_err().to_string().contains("m:1"));
    }
}
