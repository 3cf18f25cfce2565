//! Our hands over a sequence (or image set) given MediaPipe's pose for each frame, as the hands
//! service runs them when each frame's pose comes in time: a frame with fewer than
//! `max_num_hands` hands gets the hands from the pose (tracked from then on in video mode). Writes JSON-lines landmark
//! records (the given pose, our hands) for `mimic eval --landmarks`.
//!
//! ```sh
//! S=../shared/data/dev-sequence
//! cargo run --release -p mimic-hands --example hands_from_pose_run -- \
//!     $S/mediapipe_reference_video.jsonl video /tmp/seq-video-from-pose.jsonl [--no-from-pose]
//! mimic eval --manifest $S/manifest.jsonl --landmarks /tmp/seq-video-from-pose.jsonl --out /tmp/x
//! ```
//! Images are found beside the pose file, by each record's `source`.

use std::io::BufWriter;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use mimic_common::landmarks_jsonl::{read_records, write_record, LandmarkRecord};
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        bail!("usage: hands_from_pose_run POSE.jsonl static|video OUT.jsonl [--no-from-pose]");
    }
    let pose_file = PathBuf::from(&args[0]);
    let mode = match args[1].as_str() {
        "static" => RunMode::Static,
        "video" => RunMode::Video,
        m => bail!("mode must be static or video, got {m:?}"),
    };
    let from_pose = !args.iter().any(|a| a == "--no-from-pose");
    let mut cfg = HandsConfig { mode, ..HandsConfig::load_default()? };
    cfg.from_pose.enabled = from_pose;
    let mut est = HandEstimator::new(&cfg).context("hand models (scripts/fetch-models.sh)")?;
    let dir = pose_file.parent().map(PathBuf::from).unwrap_or_default();
    let mut out = BufWriter::new(std::fs::File::create(&args[2])?);
    let (mut added, mut frames) = (0, 0);
    for rec in read_records(&pose_file)? {
        let pose = rec.pose_landmarks().map_err(|(f, r)| anyhow::anyhow!("{f}: {r}"))?;
        let img = mimic_vision::image_ops::decode_image_file(&dir.join(&rec.source))?;
        let view: ImageView<'_> = img.view();
        let hands = if from_pose {
            // The service's path when the frame's own pose came in time.
            let mut hands = est.process_all(view)?;
            if pose.is_present() {
                added += est.add_hands_from_pose(view, &pose, &mut hands)?;
            }
            HandEstimator::sample(&hands, view.width(), view.height())
        } else {
            est.process(view, 0)?
        };
        frames += 1;
        let mode_name = if mode == RunMode::Static { "static" } else { "video" };
        let out_rec = LandmarkRecord::from_samples(
            rec.frame,
            &rec.source,
            mode_name,
            pose.is_present().then_some(&pose),
            Some(&hands),
        );
        write_record(&mut out, &out_rec)?;
    }
    eprintln!("{frames} frames, {added} hands from the pose");
    Ok(())
}
