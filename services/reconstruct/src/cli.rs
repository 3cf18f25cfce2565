//! `mimic angles`: the geometry and the NICO mapping on MediaPipe-style landmark records
//! (JSON lines), one output line (or table) per record.

use mimic_common::config::ConfigError;
use mimic_common::landmarks_jsonl::{read_records, JsonlError, LandmarkRecord};
use mimic_common::samples::{ArmAngles, HandLandmarks, MotorGoals, PoseLandmarks, SampleMeta};
use mimic_common::{AngleSource, Arm, ArmJoint, NicoJoint};
use mimic_nico::NicoConfig;
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};
use std::io::Write;
use std::path::PathBuf;
use std::str::FromStr;

use crate::mapping::{GoalMapper, MissingJoint};
use crate::stage::ReconstructStage;
use crate::{reconstruct, LandmarkSource, Method, ParseNameError, ReconstructConfig, ReconstructOptions};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OutputFormat {
    /// One JSON object per line.
    #[default]
    Json,
    /// A table per record, for people.
    Table,
}

impl FromStr for OutputFormat {
    type Err = ParseNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "json" => Ok(Self::Json),
            "table" => Ok(Self::Table),
            _ => Err(ParseNameError { what: "format", value: s.to_string(), expected: "json, table" }),
        }
    }
}

/// What `mimic angles` was asked; flags override the config file.
#[derive(Debug, Clone, Default)]
pub struct AnglesRequest {
    pub landmarks: PathBuf,
    pub method: Option<Method>,
    /// Use world landmarks (else the config's source).
    pub world: bool,
    /// The images are mirrored (else the config's setting).
    pub mirrored: bool,
    /// Ignore hand landmarks.
    pub no_hands: bool,
    pub format: OutputFormat,
    /// `config/nico.toml` by default.
    pub nico_config: Option<PathBuf>,
    /// `config/reconstruct.toml` by default.
    pub config: Option<PathBuf>,
    /// The records as one stream, in order, as the reconstruct service takes a video's frames
    /// (T-pose calibration, depth-sign tracking, the angle filter, hands carried to frames
    /// without their own, all in the records' media time): the angles the pipeline commands.
    /// Else each record on its own.
    pub stream: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum AnglesError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Records(#[from] JsonlError),
    #[error(transparent)]
    Nico(#[from] MissingJoint),
    #[error("record {frame} ({source_name}): {field}: {reason}")]
    Record { frame: u64, source_name: String, field: String, reason: String },
    #[error("writing the output: {0}")]
    Output(#[from] std::io::Error),
}

/// Counts for a closing log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AnglesSummary {
    pub records: usize,
    pub records_with_person: usize,
    pub arms_with_hand: usize,
}

impl AnglesRequest {
    /// The reconstruction config: the file (default or `--config`), then the flags.
    pub fn config(&self) -> Result<ReconstructConfig, ConfigError> {
        let mut cfg = match &self.config {
            Some(p) => ReconstructConfig::load(p)?,
            None => ReconstructConfig::load_default()?,
        };
        if let Some(m) = self.method {
            cfg.method = m;
        }
        if self.world {
            cfg.landmark_source = LandmarkSource::World;
        }
        if self.mirrored {
            cfg.image_mirrored = true;
        }
        if self.no_hands {
            cfg.use_hands = false;
        }
        Ok(cfg)
    }

    /// The reconstruction options of [`Self::config`].
    pub fn options(&self) -> Result<ReconstructOptions, ConfigError> {
        Ok(self.config()?.options())
    }
}

/// Runs `mimic angles`, writing to `out`.
pub fn run_angles<W: Write>(req: &AnglesRequest, out: &mut W) -> Result<AnglesSummary, AnglesError> {
    let cfg = req.config()?;
    let opts = cfg.options();
    let nico = match &req.nico_config {
        Some(p) => NicoConfig::load(p)?,
        None => NicoConfig::load_default()?,
    };
    let mut mapper = GoalMapper::new(&nico)?;
    let mut stream = match req.stream {
        true => Some(ReconstructStage::new(&cfg, &nico, std::time::Duration::ZERO, 1)?),
        false => None,
    };
    let records = read_records(&req.landmarks)?;
    let mut summary = AnglesSummary::default();
    for (index, rec) in records.iter().enumerate() {
        let (angles, goals) = match stream.as_mut() {
            Some(stage) => stream_record(stage, rec, index)?,
            None => angles_for_record(rec, &opts, &mut mapper)?,
        };
        summary.records += 1;
        if rec.pose.is_some() {
            summary.records_with_person += 1;
        }
        summary.arms_with_hand +=
            Arm::BOTH.iter().filter(|a| angles.arm(**a).source() == AngleSource::HandSubstituted).count();
        match req.format {
            OutputFormat::Json => {
                serde_json::to_writer(&mut *out, &RecordOut::new(rec, &angles, &goals, &mapper))
                    .map_err(std::io::Error::from)?;
                out.write_all(b"\n")?;
            }
            OutputFormat::Table => write_table(out, rec, &angles, &goals)?,
        }
    }
    Ok(summary)
}

/// Angles and goals of the `index`-th record of a stream (frame id `index`, media time the
/// record's timestamp, else its place at 30 fps, as `mimic landmarks` stamps): a record without
/// hands has none of its own.
pub fn stream_record(
    stage: &mut ReconstructStage,
    rec: &LandmarkRecord,
    index: usize,
) -> Result<(ArmAngles, MotorGoals), AnglesError> {
    let meta = SampleMeta {
        frame_id: index as u64,
        media_ns: rec.timestamp_us.map_or(mimic_common::clock::media_ns(index as u64, 30.0), |us| us * 1000),
        ..SampleMeta::default()
    };
    let (mut pose, mut hands) = record_samples(rec)?;
    pose.meta = meta;
    hands.meta = meta;
    let out = stage.process_frame(&pose, Some(&hands), 0);
    Ok((out.angles, out.goals))
}

/// Angles and goals of one record (the mapper keeps held goals across records).
pub fn angles_for_record(
    rec: &LandmarkRecord,
    opts: &ReconstructOptions,
    mapper: &mut GoalMapper,
) -> Result<(ArmAngles, MotorGoals), AnglesError> {
    let (pose, hands) = record_samples(rec)?;
    let angles = reconstruct(&pose, Some(&hands), opts);
    let goals = mapper.map(&angles);
    Ok((angles, goals))
}

/// A record's pose and hands as the stages' samples; a malformed field names its record.
fn record_samples(rec: &LandmarkRecord) -> Result<(PoseLandmarks, HandLandmarks), AnglesError> {
    let err = |(field, reason): (String, String)| AnglesError::Record {
        frame: rec.frame,
        source_name: rec.source.clone(),
        field,
        reason,
    };
    Ok((rec.pose_landmarks().map_err(err)?, rec.hand_landmarks().map_err(err)?))
}

/// Degrees rounded to 1e-4 (the f32 radians carry about 1e-5 degree).
fn deg_out(angles: &ArmAngles, arm: Arm, joint: ArmJoint) -> Option<f64> {
    angles.arm(arm).get_deg(joint).map(|d| (d * 1e4).round() / 1e4)
}

#[derive(Serialize)]
struct ArmOut {
    shoulder_pitch: Option<f64>,
    shoulder_roll: Option<f64>,
    elbow_bend: Option<f64>,
    forearm_rotation: Option<f64>,
    wrist_bend: Option<f64>,
    shoulder_yaw: Option<f64>,
    hand_used: bool,
}

impl ArmOut {
    fn new(angles: &ArmAngles, arm: Arm) -> Self {
        let d = |j| deg_out(angles, arm, j);
        Self {
            shoulder_pitch: d(ArmJoint::ShoulderPitch),
            shoulder_roll: d(ArmJoint::ShoulderRoll),
            elbow_bend: d(ArmJoint::ElbowBend),
            forearm_rotation: d(ArmJoint::ForearmRotation),
            wrist_bend: d(ArmJoint::WristBend),
            shoulder_yaw: d(ArmJoint::ShoulderYaw),
            hand_used: angles.arm(arm).source() == AngleSource::HandSubstituted,
        }
    }
}

#[derive(Serialize)]
struct GoalOut {
    deg: f64,
    ticks: u32,
    /// False when the goal is held from an earlier frame (or the neutral start).
    fresh: bool,
}

/// NICO joint name -> goal, in joint order.
struct GoalsOut(Vec<(String, GoalOut)>);

impl Serialize for GoalsOut {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

#[derive(Serialize)]
struct RecordOut<'a> {
    frame: u64,
    source: &'a str,
    left: ArmOut,
    right: ArmOut,
    goals: GoalsOut,
}

impl<'a> RecordOut<'a> {
    fn new(rec: &'a LandmarkRecord, angles: &ArmAngles, goals: &MotorGoals, mapper: &GoalMapper) -> Self {
        let goals = GoalsOut(
            NicoJoint::all()
                .zip(mapper.joints())
                .map(|(j, cfg)| {
                    let g = goals.goal(j);
                    (cfg.name.clone(), GoalOut { deg: g.goal_deg as f64, ticks: g.goal_ticks, fresh: g.fresh != 0 })
                })
                .collect(),
        );
        Self {
            frame: rec.frame,
            source: &rec.source,
            left: ArmOut::new(angles, Arm::Left),
            right: ArmOut::new(angles, Arm::Right),
            goals,
        }
    }
}

const TABLE_JOINTS: [ArmJoint; 6] = [
    ArmJoint::ShoulderPitch,
    ArmJoint::ShoulderRoll,
    ArmJoint::ElbowBend,
    ArmJoint::ForearmRotation,
    ArmJoint::WristBend,
    ArmJoint::ShoulderYaw,
];

fn write_table<W: Write>(
    out: &mut W,
    rec: &LandmarkRecord,
    angles: &ArmAngles,
    goals: &MotorGoals,
) -> std::io::Result<()> {
    let person = if rec.pose.is_some() { "" } else { "  (no person)" };
    writeln!(out, "frame {}  {}{}", rec.frame, rec.source, person)?;
    writeln!(
        out,
        "  {:<17}{:>9}{:>9}   {:<13}{:>6}{:>6}   {:<13}{:>6}{:>6}",
        "angle (deg)", "left", "right", "NICO joint", "deg", "ticks", "NICO joint", "deg", "ticks"
    )?;
    let fmt_angle = |v: Option<f64>| v.map(|d| format!("{d:.1}")).unwrap_or_else(|| "-".into());
    let fmt_goal = |j: NicoJoint| {
        let g = goals.goal(j);
        let held = if g.fresh != 0 { " " } else { "*" };
        (j.name(), format!("{:.0}{held}", g.goal_deg), g.goal_ticks)
    };
    for joint in TABLE_JOINTS {
        let (ln, ld, lt) = fmt_goal(NicoJoint::new(Arm::Left, joint));
        let (rn, rd, rt) = fmt_goal(NicoJoint::new(Arm::Right, joint));
        writeln!(
            out,
            "  {:<17}{:>9}{:>9}   {:<13}{:>6}{:>6}   {:<13}{:>6}{:>6}",
            joint.name(),
            fmt_angle(deg_out(angles, Arm::Left, joint)),
            fmt_angle(deg_out(angles, Arm::Right, joint)),
            ln,
            ld,
            lt,
            rn,
            rd,
            rt
        )?;
    }
    let hand = |a: Arm| if angles.arm(a).source() == AngleSource::HandSubstituted { "yes" } else { "no" };
    writeln!(
        out,
        "  {:<17}{:>9}{:>9}   (* = goal held: angle invalid this frame)",
        "hand_used",
        hand(Arm::Left),
        hand(Arm::Right)
    )?;
    writeln!(out)
}
