//! Issue 6's targets, checked end to end: `mimic eval` with our own inference (the shipped config:
//! hands from the pose, the flip average) and its defaults (each body calibrated on its frontal
//! T-pose images, found without labels; the manifest's focal length for calibrated shoulder
//! pitch) on the development set, read back from its results.json; and without the calibration,
//! where every joint but shoulder pitch still meets its target. Needs models/
//! (scripts/fetch-models.sh) and shared/data/dev beside the repository.

use std::time::Duration;

use mimic_tests::Proc;

/// The paper's method on MediaPipe's own landmarks for this set (the figures; pitch,
/// roll, elbow, forearm rotation, wrist), each joint's ceiling.
const PAPER_MAE_DEG: [f64; 5] = [6.6, 44.7, 39.9, 59.9, 30.6];
/// Issue 6's targets (pitch, roll, elbow, forearm rotation, wrist), and for the mean.
const TARGET_MAE_DEG: [f64; 5] = [5.0, 20.0, 15.0, 30.0, 15.0];
const TARGET_MEAN_DEG: f64 = 17.0;

/// `mimic eval` on the dev set with our inference and `extra` flags: (per-joint MAE, mean).
fn eval_dev(extra: &[&str]) -> (Vec<f64>, f64) {
    let manifest = mimic_common::config::shared_dir().join("data/dev/manifest.jsonl");
    let out = tempfile::tempdir().unwrap();
    let mut args = vec!["eval", "--manifest", manifest.to_str().unwrap(), "--out", out.path().to_str().unwrap()];
    args.extend_from_slice(extra);
    let mut eval = Proc::spawn("mimic", &args, &[]);
    let status = eval.wait(Duration::from_secs(600));
    assert!(status.success(), "mimic eval failed: {}", eval.log());
    let text = std::fs::read_to_string(out.path().join("results.json")).unwrap();
    let results: serde_json::Value = serde_json::from_str(&text).unwrap();
    let joints = ["shoulder_pitch", "shoulder_roll", "elbow_bend", "forearm_rotation", "wrist_bend"];
    let mae: Vec<f64> = joints.iter().map(|j| results["mae_vs_truth_deg"][j].as_f64().expect(j)).collect();
    let mean = results["mean_mae_vs_truth_deg"].as_f64().unwrap();
    println!("our inference, improved {extra:?}: {mae:?}, mean {mean}");
    assert_eq!(results["detected_share"].as_f64(), Some(1.0), "every person is found");
    assert!(results["hand_used_share"].as_f64().unwrap() > 0.9, "hands from the pose cover the arms");
    for (j, (got, ceiling)) in joints.iter().zip(mae.iter().zip(PAPER_MAE_DEG)) {
        assert!(*got < ceiling, "{j}: {got} is not below the paper's {ceiling}");
    }
    assert!(mean <= TARGET_MEAN_DEG, "mean {mean} above the target {TARGET_MEAN_DEG}");
    println!("method: {}", results["method"]);
    (mae, mean)
}

#[test]
fn default_pipeline_meets_every_target_on_the_dev_set() {
    let (mae, _) = eval_dev(&[]);
    for (k, target) in TARGET_MAE_DEG.iter().enumerate() {
        assert!(mae[k] <= *target, "joint {k}: {} above the target {target}", mae[k]);
    }
}

#[test]
fn uncalibrated_pipeline_meets_every_target_but_pitch_on_the_dev_set() {
    let (mae, _) = eval_dev(&["--no-calibration"]);
    for (k, target) in TARGET_MAE_DEG.iter().enumerate().skip(1) {
        assert!(mae[k] <= *target, "joint {k}: {} above the target {target}", mae[k]);
    }
}
