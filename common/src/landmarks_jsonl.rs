//! The JSON-lines landmark format written by MediaPipe's reference runner
//! (`shared/tools/mediapipe_reference.py`) and by `mimic landmarks`, so the two can be diffed and
//! `mimic angles` / `mimic eval` read either.

use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::Path;

use crate::samples::{
    Hand, HandLandmarks, Handedness, Landmark, PoseLandmarks, HAND_LANDMARK_COUNT, MAX_HANDS, POSE_LANDMARK_COUNT,
};

#[derive(Debug, thiserror::Error)]
pub enum JsonlError {
    #[error("cannot read {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}:{line}: not a landmark record: {source}")]
    Parse { path: String, line: usize, source: serde_json::Error },
    #[error("{path}:{line}: {field}: {reason}")]
    Invalid { path: String, line: usize, field: String, reason: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandednessRecord {
    pub label: String,
    pub score: f32,
    #[serde(default)]
    pub index: i32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label_unmirrored: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandRecord {
    pub handedness: HandednessRecord,
    /// 21 x [x, y, z], normalised image coordinates.
    pub landmarks: Vec<Vec<f32>>,
    /// 21 x [x, y, z], metres.
    #[serde(default)]
    pub world_landmarks: Vec<Vec<f32>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// 33 x [x, y, z, visibility, presence].
    pub landmarks: Vec<Vec<f32>>,
    /// 33 x [x, y, z, visibility, presence], metres.
    #[serde(default)]
    pub world_landmarks: Vec<Vec<f32>>,
}

/// One frame's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkRecord {
    pub frame: u64,
    pub source: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
    /// [width, height] in pixels.
    #[serde(default)]
    pub image_size: [u32; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp_us: Option<u64>,
    #[serde(default)]
    pub pose: Option<PoseRecord>,
    #[serde(default)]
    pub hands: Vec<HandRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing_ms: Option<serde_json::Value>,
    /// Set (and nothing else) when the frame could not be read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub debug: Option<serde_json::Value>,
}

fn landmark_from(v: &[f32], field: &str, i: usize) -> Result<Landmark, (String, String)> {
    if v.len() < 3 {
        return Err((format!("{field}[{i}]"), format!("needs at least 3 numbers, has {}", v.len())));
    }
    Ok(Landmark {
        x: v[0],
        y: v[1],
        z: v[2],
        visibility: v.get(3).copied().unwrap_or(1.0),
        presence: v.get(4).copied().unwrap_or(1.0),
    })
}

fn fill<const N: usize>(src: &[Vec<f32>], field: &str, out: &mut [Landmark; N]) -> Result<(), (String, String)> {
    if src.len() != N {
        return Err((field.to_string(), format!("expected {N} landmarks, found {}", src.len())));
    }
    for (i, v) in src.iter().enumerate() {
        out[i] = landmark_from(v, field, i)?;
    }
    Ok(())
}

impl LandmarkRecord {
    /// The samples' meta of this record: its frame, and its timestamp (when it has one) as the
    /// capture and media time.
    fn meta(&self) -> crate::samples::SampleMeta {
        let t = self.timestamp_us.map_or(0, |us| us * 1000);
        crate::samples::SampleMeta { frame_id: self.frame, capture_ns: t, media_ns: t, ..Default::default() }
    }

    /// The pose as a fixed-layout sample (`person_present` = 0 when the record has none).
    pub fn pose_landmarks(&self) -> Result<PoseLandmarks, (String, String)> {
        let mut out = PoseLandmarks {
            image_width: self.image_size[0],
            image_height: self.image_size[1],
            ..PoseLandmarks::default()
        };
        out.meta = self.meta();
        if let Some(p) = &self.pose {
            fill::<POSE_LANDMARK_COUNT>(&p.landmarks, "pose.landmarks", &mut out.landmarks)?;
            if !p.world_landmarks.is_empty() {
                fill::<POSE_LANDMARK_COUNT>(&p.world_landmarks, "pose.world_landmarks", &mut out.world_landmarks_m)?;
            }
            out.person_present = 1;
            out.detection_score = 1.0;
        }
        Ok(out)
    }

    /// The hands as a fixed-layout sample (at most [`MAX_HANDS`], in record order).
    pub fn hand_landmarks(&self) -> Result<HandLandmarks, (String, String)> {
        let mut out = HandLandmarks {
            image_width: self.image_size[0],
            image_height: self.image_size[1],
            ..HandLandmarks::default()
        };
        out.meta = self.meta();
        for (k, h) in self.hands.iter().take(MAX_HANDS).enumerate() {
            let mut hand = Hand::default();
            fill::<HAND_LANDMARK_COUNT>(&h.landmarks, &format!("hands[{k}].landmarks"), &mut hand.landmarks)?;
            if !h.world_landmarks.is_empty() {
                fill::<HAND_LANDMARK_COUNT>(
                    &h.world_landmarks,
                    &format!("hands[{k}].world_landmarks"),
                    &mut hand.world_landmarks_m,
                )?;
            }
            let handedness = Handedness::from_label(&h.handedness.label).ok_or_else(|| {
                (
                    format!("hands[{k}].handedness.label"),
                    format!("expected Left or Right, got {:?}", h.handedness.label),
                )
            })?;
            hand.handedness = handedness as u8;
            hand.handedness_score = h.handedness.score;
            hand.presence_score = 1.0;
            hand.present = 1;
            out.hands[k] = hand;
            out.hand_count = (k + 1) as u32;
        }
        Ok(out)
    }

    /// A record from fixed-layout samples (the inverse of the two accessors above).
    pub fn from_samples(
        frame: u64,
        source: &str,
        mode: &str,
        pose: Option<&PoseLandmarks>,
        hands: Option<&HandLandmarks>,
    ) -> Self {
        let lm5 = |l: &Landmark| vec![l.x, l.y, l.z, l.visibility, l.presence];
        let lm3 = |l: &Landmark| vec![l.x, l.y, l.z];
        let image_size = pose
            .map(|p| [p.image_width, p.image_height])
            .or(hands.map(|h| [h.image_width, h.image_height]))
            .unwrap_or([0, 0]);
        LandmarkRecord {
            frame,
            source: source.to_string(),
            mode: Some(mode.to_string()),
            image_size,
            timestamp_us: None,
            pose: pose.filter(|p| p.is_present()).map(|p| PoseRecord {
                landmarks: p.landmarks.iter().map(lm5).collect(),
                world_landmarks: p.world_landmarks_m.iter().map(lm5).collect(),
            }),
            hands: hands
                .map(|h| {
                    h.present_hands()
                        .map(|hand| HandRecord {
                            handedness: HandednessRecord {
                                label: hand.handedness().unwrap_or(Handedness::Left).label().to_string(),
                                score: hand.handedness_score,
                                index: hand.handedness as i32,
                                label_unmirrored: None,
                            },
                            landmarks: hand.landmarks.iter().map(lm3).collect(),
                            world_landmarks: hand.world_landmarks_m.iter().map(lm3).collect(),
                        })
                        .collect()
                })
                .unwrap_or_default(),
            timing_ms: None,
            error: None,
            debug: None,
        }
    }
}

/// Reads every record of a JSON-lines file; blank lines are skipped. Errors name the line and field.
pub fn read_records(path: &Path) -> Result<Vec<LandmarkRecord>, JsonlError> {
    let p = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| JsonlError::Io { path: p.clone(), source })?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| JsonlError::Io { path: p.clone(), source })?;
        if line.trim().is_empty() {
            continue;
        }
        let rec: LandmarkRecord =
            serde_json::from_str(&line).map_err(|source| JsonlError::Parse { path: p.clone(), line: i + 1, source })?;
        if rec.error.is_none() {
            // Validate shapes now so that consumers never meet a short landmark list.
            rec.pose_landmarks().and_then(|_| rec.hand_landmarks()).map_err(|(field, reason)| JsonlError::Invalid {
                path: p.clone(),
                line: i + 1,
                field,
                reason,
            })?;
        }
        out.push(rec);
    }
    Ok(out)
}

/// Writes one record as a line.
pub fn write_record<W: Write>(out: &mut W, rec: &LandmarkRecord) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, rec)?;
    out.write_all(b"\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_mediapipe_reference_and_round_trips() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dev/mediapipe_reference.jsonl");
        let recs = read_records(&path).expect("dev reference readable");
        assert_eq!(recs.len(), 66);
        let with_hands = recs.iter().find(|r| !r.hands.is_empty()).unwrap();
        let pose = with_hands.pose_landmarks().unwrap();
        let hands = with_hands.hand_landmarks().unwrap();
        assert!(pose.is_present());
        assert_eq!(pose.image_width, 1280);
        let back =
            LandmarkRecord::from_samples(with_hands.frame, &with_hands.source, "static", Some(&pose), Some(&hands));
        assert_eq!(back.pose.as_ref().unwrap().landmarks, with_hands.pose.as_ref().unwrap().landmarks);
        assert_eq!(back.hands.len(), with_hands.hands.len());
        assert_eq!(back.hands[0].landmarks, with_hands.hands[0].landmarks);
    }

    #[test]
    fn short_landmark_list_is_an_error_naming_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("bad.jsonl");
        std::fs::write(
            &f,
            "{\"frame\":0,\"source\":\"a\",\"image_size\":[10,10],\"pose\":{\"landmarks\":[[0,0,0]]},\"hands\":[]}\n",
        )
        .unwrap();
        let err = read_records(&f).unwrap_err().to_string();
        assert!(err.contains(":1:") && err.contains("pose.landmarks"), "{err}");
    }
}
