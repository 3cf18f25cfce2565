//! `mimic render`: the paper's qualitative figure for one frame: the person's skeleton (from a
//! landmark JSON-lines file or a recording) beside NICO's arm pose, each panel titled. The
//! angles come from `mimic_reconstruct` and are mapped onto NICO's joints with config/nico.toml;
//! the drawing and forward kinematics live in `mimic_motors::{render, kinematics}`, the text in
//! `mimic_eval::plots` (the figures' font).

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_common::landmarks_jsonl::read_records;
use mimic_common::{ArmJoint, HandLandmarks, NicoJoint, PoseLandmarks};
use mimic_nico::NicoConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Landmarks: a JSON-lines file in MediaPipe's reference schema (e.g. `mimic landmarks`
    /// output) or a recording (.mcap, its pose and hands topics).
    #[arg(long)]
    landmarks: PathBuf,
    /// The frame to draw: a record's `frame` number in a .jsonl, the frame id in a recording.
    #[arg(long)]
    frame: u64,
    /// The PNG to write.
    #[arg(long, short, alias = "out")]
    output: PathBuf,
    /// NICO config (joint map and limits) [default: the user's calibrated nico.toml if it
    /// exists, else config/nico.toml].
    #[arg(long)]
    nico_config: Option<PathBuf>,
    /// The images are mirrored (selfie) views.
    #[arg(long)]
    mirrored: bool,
    /// TrueType font for the panel titles.
    #[arg(long, default_value = mimic_eval::plots::DEFAULT_FONT)]
    font: PathBuf,
}

/// The pose and hands of `frame` in a landmark file or a recording.
fn landmarks_of_frame(path: &Path, frame: u64) -> anyhow::Result<(PoseLandmarks, HandLandmarks)> {
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap")) {
        use mimic_recorder::{AnySample, TopicKind};
        let rec = mimic_recorder::reader::Recording::open(path)?;
        let of_frame = |kind| rec.of_kind(kind).map(|s| &s.sample).find(|s| s.meta().frame_id == frame);
        let Some(AnySample::Pose(pose)) = of_frame(TopicKind::Pose) else {
            let ids: Vec<u64> = rec.of_kind(TopicKind::Pose).map(|s| s.sample.meta().frame_id).collect();
            anyhow::bail!(
                "{} has no pose of frame {frame} ({} poses{})",
                path.display(),
                ids.len(),
                match (ids.first(), ids.last()) {
                    (Some(a), Some(b)) => format!(", frames {a} to {b}"),
                    _ => String::new(),
                }
            );
        };
        let hands = match of_frame(TopicKind::Hands) {
            Some(AnySample::Hands(h)) => *h,
            _ => HandLandmarks::default(),
        };
        return Ok((*pose, hands));
    }
    let records = read_records(path)?;
    let rec = records
        .iter()
        .find(|r| r.frame == frame)
        .with_context(|| format!("{} has no record with frame {frame} ({} records)", path.display(), records.len()))?;
    let field_error =
        |(field, reason): (String, String)| anyhow::anyhow!("{} frame {frame}: {field}: {reason}", path.display());
    Ok((rec.pose_landmarks().map_err(field_error)?, rec.hand_landmarks().map_err(field_error)?))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    use mimic_motors::render::PANEL_PX;
    let nico_path = args.nico_config.unwrap_or_else(mimic_nico::NicoConfig::in_effect_path);
    let nico = NicoConfig::load(&nico_path)?;
    let (pose, hands) = landmarks_of_frame(&args.landmarks, args.frame)?;
    let opts = mimic_reconstruct::ReconstructOptions { image_mirrored: args.mirrored, ..Default::default() };
    let angles = mimic_reconstruct::reconstruct(&pose, Some(&hands), &opts);
    let goals = mimic_reconstruct::GoalMapper::new(&nico)?.map(&angles);
    let joints = nico.by_index();
    let robot_deg: [f64; 12] = std::array::from_fn(|i| joints[i].clamp_to_limits(goals.goals[i].goal_deg as f64));
    if !pose.is_present() {
        tracing::warn!(frame = args.frame, "no person in this frame: drawing NICO at its neutral goals only");
    }
    let mut img = mimic_motors::render::render_figure(Some(&pose), Some(&hands), &robot_deg);
    let person = if pose.is_present() { "person (image landmarks)" } else { "person (none in this frame)" };
    let titles = [person, "NICO, front view", "NICO, from its right side"];
    let labels: Vec<(String, i32, i32, u32)> =
        titles.iter().enumerate().map(|(k, t)| (t.to_string(), (k as u32 * PANEL_PX) as i32 + 10, 8, 18)).collect();
    let (w, h) = img.dimensions();
    if let Err(e) = mimic_eval::plots::draw_labels(&mut img, w, h, &args.font, &labels) {
        tracing::warn!("panels drawn without titles: {e} (install fonts-dejavu-core or pass --font)");
    }
    img.save(&args.output).with_context(|| format!("writing {}", args.output.display()))?;
    println!("wrote {} (frame {})", args.output.display(), args.frame);
    println!("NICO degrees   {:>6} {:>6}", "left", "right");
    for joint in ArmJoint::ALL {
        let [l, r] = mimic_common::Arm::BOTH.map(|arm| robot_deg[NicoJoint::new(arm, joint).index()]);
        println!("{:<14} {l:>6.0} {r:>6.0}", joint.name());
    }
    Ok(())
}
