//! The accuracy the shipped configuration reaches, checked end to end: `mimic eval` with our own
//! inference (hands from the pose, the flip average) and its defaults (each body calibrated on its
//! frontal T-pose images, found without labels; the manifest's focal length for calibrated shoulder
//! pitch), read back from its results. On the development set; without the calibration; and held
//! out by body over the two development sets (`--cross-validate body`, six bodies), the figures
//! that stand for people the method has not seen. Needs models/ (scripts/fetch-models.sh) and
//! shared/data/dev, dev2 beside the repository.

use std::time::Duration;

use mimic_tests::Proc;

const JOINTS: [&str; 5] = ["shoulder_pitch", "shoulder_roll", "elbow_bend", "forearm_rotation", "wrist_bend"];

/// The paper's method on MediaPipe's own landmarks for the development set (pitch, roll, elbow,
/// forearm rotation, wrist), each joint's ceiling.
const PAPER_MAE_DEG: [f64; 5] = [6.6, 44.7, 39.9, 59.9, 30.6];
/// Issue 6's targets on the development set (pitch, roll, elbow, forearm rotation, wrist), for
/// the uncalibrated method.
const TARGET_MAE_DEG: [f64; 5] = [5.0, 20.0, 15.0, 30.0, 15.0];
/// The development set with the shipped configuration: what the method reaches (4.22 / 14.99 /
/// 4.79 / 25.67 / 14.73, mean 12.88, eval/RESULTS.md), a few tenths above as the ceiling.
const DEV_MAE_DEG: [f64; 5] = [4.5, 15.3, 5.5, 26.0, 15.0];
const DEV_MEAN_DEG: f64 = 13.2;
/// Held out by body over dev + dev2: 4.83 / 16.24 / 6.17 / 29.41 / 15.86, mean 14.50; the elbow's
/// ceiling is issue 26's target.
const HELD_OUT_MAE_DEG: [f64; 5] = [5.0, 16.6, 6.5, 29.8, 16.2];
const HELD_OUT_MEAN_DEG: f64 = 14.8;

fn manifest(set: &str) -> String {
    mimic_common::config::shared_dir().join(set).join("manifest.jsonl").to_str().unwrap().to_string()
}

/// `mimic eval` with our inference and `args`; the output folder's `file`, parsed.
fn eval(args: &[&str], file: &str) -> serde_json::Value {
    let out = tempfile::tempdir().unwrap();
    let mut all = vec!["eval", "--out-dir", out.path().to_str().unwrap(), "--quiet"];
    all.extend_from_slice(args);
    let mut eval = Proc::spawn("mimic", &all, &[]);
    let status = eval.wait(Duration::from_secs(900));
    assert!(status.success(), "mimic eval failed: {}", eval.log());
    serde_json::from_str(&std::fs::read_to_string(out.path().join(file)).unwrap()).unwrap()
}

/// (per-joint MAE, mean) of a results.json-like object's `mae` and `mean` fields.
fn figures(v: &serde_json::Value, mae: &str, mean: &str) -> (Vec<f64>, f64) {
    (JOINTS.iter().map(|j| v[mae][j].as_f64().expect(j)).collect(), v[mean].as_f64().unwrap())
}

/// `mimic eval` on the dev set with our inference and `extra` flags: (per-joint MAE, mean).
fn eval_dev(extra: &[&str]) -> (Vec<f64>, f64) {
    let dev = manifest("data/dev");
    let mut args = vec!["--manifest", dev.as_str()];
    args.extend_from_slice(extra);
    let results = eval(&args, "results.json");
    let (mae, mean) = figures(&results, "mae_vs_truth_deg", "mean_mae_vs_truth_deg");
    println!("our inference, improved {extra:?}: {mae:?}, mean {mean}");
    assert_eq!(results["detected_share"].as_f64(), Some(1.0), "every person is found");
    assert!(results["hand_used_share"].as_f64().unwrap() > 0.9, "hands from the pose cover the arms");
    for (j, (got, ceiling)) in JOINTS.iter().zip(mae.iter().zip(PAPER_MAE_DEG)) {
        assert!(*got < ceiling, "{j}: {got} is not below the paper's {ceiling}");
    }
    (mae, mean)
}

#[test]
fn default_pipeline_on_the_dev_set() {
    let (mae, mean) = eval_dev(&[]);
    for (k, ceiling) in DEV_MAE_DEG.iter().enumerate() {
        assert!(mae[k] <= *ceiling, "{}: {} above {ceiling}", JOINTS[k], mae[k]);
    }
    assert!(mean <= DEV_MEAN_DEG, "mean {mean} above {DEV_MEAN_DEG}");
}

#[test]
fn uncalibrated_pipeline_meets_every_target_but_pitch_on_the_dev_set() {
    let (mae, mean) = eval_dev(&["--no-calibration"]);
    for (k, target) in TARGET_MAE_DEG.iter().enumerate().skip(1) {
        assert!(mae[k] <= *target, "{}: {} above the target {target}", JOINTS[k], mae[k]);
    }
    assert!(mean <= 17.0, "mean {mean} above issue 6's 17");
}

/// Leave-one-body-out over the six bodies of dev and dev2: each fold scores a body with the
/// setting chosen on the other five (the shipped one, as the choice on all six), and the pooled
/// held-out figures stay within their ceilings.
#[test]
fn held_out_by_body_over_the_six_development_bodies() {
    let (dev, dev2) = (manifest("data/dev"), manifest("data/dev2"));
    let cv = eval(&["--manifest", &dev, "--manifest", &dev2, "--cross-validate", "body"], "cross_validation.json");
    let folds = cv["folds"].as_array().unwrap();
    let bodies: Vec<&str> = folds.iter().map(|f| f["held_out"].as_str().unwrap()).collect();
    assert_eq!(bodies, ["f152", "f168", "f174", "m170", "m183", "m194"]);
    let (mae, mean) = figures(&cv, "held_out_mae_vs_truth_deg", "held_out_mean_mae_vs_truth_deg");
    println!("held out by body: {mae:?}, mean {mean}; chosen on all: {}", cv["chosen_on_all"]);
    assert_eq!(cv["chosen_on_all"], cv["candidates"][0], "the choice on all six bodies is the shipped setting");
    for (k, ceiling) in HELD_OUT_MAE_DEG.iter().enumerate() {
        assert!(mae[k] <= *ceiling, "{}: {} above {ceiling}", JOINTS[k], mae[k]);
    }
    assert!(mean <= HELD_OUT_MEAN_DEG, "mean {mean} above {HELD_OUT_MEAN_DEG}");
}
