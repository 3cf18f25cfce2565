//! `mimic render`: the paper's qualitative figure for one frame: the person's skeleton (from a
//! landmark JSON-lines file) beside NICO's arm pose. The angles come from `mimic_reconstruct`
//! (the paper's method) and are mapped onto NICO's joints with config/nico.toml; the drawing
//! and forward kinematics live in `mimic_motors::{render, kinematics}`.

use std::path::PathBuf;

use anyhow::Context;
use mimic_common::landmarks_jsonl::read_records;
use mimic_nico::NicoConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Landmark records (MediaPipe reference JSON-lines schema, e.g. `mimic landmarks` output).
    #[arg(long)]
    landmarks: PathBuf,
    /// The record's `frame` number to draw.
    #[arg(long)]
    frame: u64,
    /// PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// NICO config (joint map and limits; default: the user's calibrated nico.toml if it exists,
    /// else config/nico.toml).
    #[arg(long)]
    nico_config: Option<PathBuf>,
    /// The images are mirrored (selfie) views.
    #[arg(long)]
    mirrored: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let nico_path = args.nico_config.unwrap_or_else(mimic_nico::NicoConfig::in_effect_path);
    let nico = NicoConfig::load(&nico_path)?;
    let records = read_records(&args.landmarks)?;
    let rec = records.iter().find(|r| r.frame == args.frame).with_context(|| {
        format!("{} has no record with frame {} ({} records)", args.landmarks.display(), args.frame, records.len())
    })?;
    let field_error = |(field, reason): (String, String)| {
        anyhow::anyhow!("{} frame {}: {field}: {reason}", args.landmarks.display(), args.frame)
    };
    let pose = rec.pose_landmarks().map_err(field_error)?;
    let hands = rec.hand_landmarks().map_err(field_error)?;
    let opts = mimic_reconstruct::ReconstructOptions { image_mirrored: args.mirrored, ..Default::default() };
    let angles = mimic_reconstruct::reconstruct(&pose, Some(&hands), &opts);
    let goals = mimic_reconstruct::GoalMapper::new(&nico)?.map(&angles);
    let joints = nico.by_index();
    let robot_deg: [f64; 12] = std::array::from_fn(|i| joints[i].clamp_to_limits(goals.goals[i].goal_deg as f64));
    if !pose.is_present() {
        tracing::warn!(frame = args.frame, "no person in this record: drawing NICO at its neutral goals only");
    }
    let img = mimic_motors::render::render_figure(Some(&pose), Some(&hands), &robot_deg);
    img.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let fmt = |v: &[f64]| v.iter().map(|d| format!("{d:.0}")).collect::<Vec<_>>().join(" ");
    println!(
        "wrote {} (NICO degrees, left arm: {}; right arm: {})",
        args.out.display(),
        fmt(&robot_deg[..6]),
        fmt(&robot_deg[6..])
    );
    Ok(())
}
