//! End-to-end metrics on a small hand-built dataset whose answers are worked out by hand:
//! circular differences across the 0/360 seam, an arm without a hand, an undetected person,
//! an image without any landmark record, and the hand-substitution ablation.

use mimic_common::{AngleSource, Arm, ArmAngles, ArmJoint, HandLandmarks, PoseLandmarks};
use mimic_eval::{EvalJob, LandmarkFile};
use serde_json::Value;
use std::path::Path;

fn arm_json(p: f64, r: f64, e: f64, f: f64, w: f64) -> String {
    format!(
        r#"{{"shoulder_pitch": {p}, "shoulder_roll": {r}, "elbow_bend": {e}, "forearm_rotation": {f}, "wrist_bend": {w}}}"#
    )
}

fn manifest_line(
    image: &str,
    pose: u32,
    view: u32,
    body: &str,
    left: String,
    right: String,
    table: Option<(String, String)>,
) -> String {
    let table = table.map(|(l, r)| format!(r#", "table_deg": {{"left": {l}, "right": {r}}}"#)).unwrap_or_default();
    format!(
        r#"{{"image": "{image}", "body": "{body}", "pose": {pose}, "view_deg": {view}, "truth_deg": {{"left": {left}, "right": {right}}}{table}}}"#
    )
}

/// A landmark record whose pose landmark 0 carries `code` in x (the fake method reads it) and
/// `hands` hand records.
fn landmark_line(source: &str, code: Option<f32>, hands: usize) -> String {
    let pose = match code {
        Some(c) => {
            let lms: Vec<String> = (0..33)
                .map(|i| if i == 0 { format!("[{c}, 0.5, 0, 1, 1]") } else { "[0.5, 0.5, 0, 1, 1]".into() })
                .collect();
            format!(r#"{{"landmarks": [{}]}}"#, lms.join(","))
        }
        None => "null".to_string(),
    };
    let hand = format!(
        r#"{{"handedness": {{"label": "Left", "score": 0.9}}, "landmarks": [{}]}}"#,
        vec!["[0.5, 0.5, 0]"; 21].join(",")
    );
    let hands: Vec<String> = (0..hands).map(|_| hand.clone()).collect();
    format!(
        r#"{{"frame": 0, "source": "{source}", "image_size": [1280, 720], "pose": {pose}, "hands": [{}]}}"#,
        hands.join(",")
    )
}

/// The method under test: predictions are a pure function of the code and of whether a hand
/// was given; with a hand only the LEFT arm is hand-substituted and its forearm rotation is 2
/// (pose only: 40).
fn fake_method(pose: &PoseLandmarks, hands: &HandLandmarks) -> ArmAngles {
    let code = pose.landmarks[0].x as f64;
    let mut out = ArmAngles::default();
    for arm in Arm::BOTH {
        let set = out.arm_mut(arm);
        let base = if arm == Arm::Left { code } else { code + 1.0 };
        set.set_rad(ArmJoint::ShoulderPitch, Some((90.0 + base).to_radians()));
        set.set_rad(ArmJoint::ShoulderRoll, Some(180f64.to_radians()));
        set.set_rad(ArmJoint::ElbowBend, Some((180.0 - base).to_radians()));
        let hand = hands.hand_count > 0 && arm == Arm::Left;
        set.set_rad(ArmJoint::ForearmRotation, Some(if hand { 2f64 } else { 40.0 }.to_radians()));
        // Wrist invalid for code 3 (degenerate palm): must be skipped, not counted as 0 error.
        set.set_rad(ArmJoint::WristBend, (code != 3.0).then(|| 180f64.to_radians()));
        set.source = if hand { AngleSource::HandSubstituted as u8 } else { AngleSource::PoseOnly as u8 };
    }
    out
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn approx(v: &Value, expected: f64) {
    let got = v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"));
    assert!((got - expected).abs() < 1e-3, "got {got}, expected {expected}");
}

#[test]
fn hand_built_dataset_gives_the_worked_answers() {
    let dir = tempfile::tempdir().unwrap();
    let truth = || arm_json(90.0, 180.0, 180.0, 358.0, 180.0);
    // Table differs from truth on roll only: 135.
    let table = || Some((arm_json(90.0, 135.0, 180.0, 358.0, 180.0), arm_json(90.0, 135.0, 180.0, 358.0, 180.0)));
    let manifest = [
        manifest_line("a.jpg", 1, 0, "b1", truth(), truth(), table()), // code 0, one hand
        manifest_line("b.jpg", 1, 30, "b1", truth(), truth(), table()), // undetected
        manifest_line("c.jpg", 2, 30, "b2", truth(), truth(), table()), // code 3, no hands
        manifest_line("d.jpg", 2, 0, "b2", truth(), truth(), table()), // no landmark record
    ]
    .join("\n");
    std::fs::write(dir.path().join("manifest.jsonl"), manifest).unwrap();
    let landmarks =
        [landmark_line("a.jpg", Some(0.0), 1), landmark_line("b.jpg", None, 0), landmark_line("c.jpg", Some(3.0), 0)]
            .join("\n");
    let lm_path = dir.path().join("lm.jsonl");
    std::fs::write(&lm_path, landmarks).unwrap();

    let lm = LandmarkFile::read(&lm_path).unwrap();
    let out_dir = dir.path().join("out");
    let job = EvalJob {
        manifest_label: "manifest.jsonl".into(),
        landmarks_label: "test".into(),
        method_name: "fake".into(),
        method: &fake_method,
        out_dir: out_dir.clone(),
        font: mimic_eval::plots::DEFAULT_FONT.into(),
    };
    let manifest = mimic_eval::read_manifest(&dir.path().join("manifest.jsonl")).unwrap();
    let observations: Vec<_> = manifest.iter().map(|rec| lm.observe(rec)).collect();
    let out = mimic_eval::run(&job, &manifest, &observations).unwrap();
    let j = read_json(&out.results_json);

    // 8 arms, 4 detected (a, c); 1 of 4 detected arms used a hand.
    approx(&j["detected_share"], 0.5);
    approx(&j["hand_used_share"], 0.25);
    assert_eq!(j["misses"].as_array().unwrap().len(), 2);
    let reasons: Vec<&str> = j["misses"].as_array().unwrap().iter().map(|m| m["reason"].as_str().unwrap()).collect();
    assert!(
        reasons.iter().any(|r| r.contains("no person")) && reasons.iter().any(|r| r.contains("no landmark record")),
        "{reasons:?}"
    );

    // Pitch errors: a.left 0, a.right 1, c.left 3, c.right 4 -> 2.0. Elbow the same.
    let t = &j["mae_vs_truth_deg"];
    approx(&t["shoulder_pitch"], 2.0);
    approx(&t["elbow_bend"], 2.0);
    approx(&t["shoulder_roll"], 0.0);
    // Forearm: a.left predicted 2 vs 358 -> 4 across the seam; others 40 vs 358 -> 42.
    approx(&t["forearm_rotation"], (4.0 + 42.0 * 3.0) / 4.0);
    // Wrist: only a's two arms are valid, both exact.
    approx(&t["wrist_bend"], 0.0);
    assert_eq!(j["valid_counts_vs_truth"], serde_json::json!([4, 4, 4, 4, 2]));
    approx(&j["mae_vs_table_deg"]["shoulder_roll"], 45.0);
    approx(&j["mae_vs_table_deg"]["shoulder_pitch"], 2.0);

    // Ablation: without hands every forearm is 40 -> 42.
    approx(&j["ablation"]["forearm_rotation_vs_truth_deg"]["pose_only"], 42.0);
    approx(&j["ablation"]["forearm_rotation_vs_truth_deg"]["hand_substituted"], 32.5);
    approx(&j["ablation"]["on_arms_with_a_hand"]["forearm_rotation_vs_truth_deg"]["hand_substituted"], 4.0);
    approx(&j["ablation"]["on_arms_with_a_hand"]["forearm_rotation_vs_truth_deg"]["pose_only"], 42.0);

    // Groups: pose 2 has one detected image (c): pitch (3 + 4) / 2.
    approx(&j["per_pose"]["2"]["mae_vs_truth_deg"]["shoulder_pitch"], 3.5);
    approx(&j["per_pose"]["2"]["detected_share"], 0.5);
    approx(&j["per_view"]["30"]["detected_share"], 0.5);
    approx(&j["per_body"]["b1"]["mae_vs_truth_deg"]["shoulder_pitch"], 0.5);
    approx(&j["per_arm"]["left"]["mae_vs_truth_deg"]["shoulder_pitch"], 1.5);
    approx(&j["per_arm"]["right"]["mae_vs_truth_deg"]["shoulder_pitch"], 2.5);
    approx(&j["per_arm"]["left"]["hand_used_share"], 0.5);
    assert_eq!(j["arms"].as_array().unwrap().len(), 8);

    let report = std::fs::read_to_string(&out.report_md).unwrap();
    assert!(
        report.contains("| pose |") && report.contains("b.jpg") && report.contains("no person detected"),
        "{report}"
    );
    if Path::new(mimic_eval::plots::DEFAULT_FONT).exists() {
        assert!(out.figure_error.is_none(), "{:?}", out.figure_error);
        assert_eq!(out.figures.len(), 4);
        for f in &out.figures {
            let img = image_dims(f);
            assert!(img.0 > 100 && img.1 > 100, "{f:?}");
        }
    } else {
        assert!(out.figure_error.is_some());
    }
}

/// PNG width and height from the IHDR chunk.
fn image_dims(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[1..4], b"PNG");
    (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
}

#[test]
fn malformed_manifest_is_rejected_naming_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let good =
        manifest_line("a.jpg", 1, 0, "b1", arm_json(1.0, 2.0, 3.0, 4.0, 5.0), arm_json(1.0, 2.0, 3.0, 4.0, 5.0), None);
    let bad = good.replace("a.jpg", "b.jpg").replace("\"forearm_rotation\": 4", "\"forearm_rotation\": [4]");
    std::fs::write(dir.path().join("m.jsonl"), format!("{good}\n{bad}\n")).unwrap();
    let err = mimic_eval::read_manifest(&dir.path().join("m.jsonl")).err().unwrap().to_string();
    assert!(err.contains("m.jsonl:2") && err.contains("truth_deg.left.forearm_rotation"), "{err}");
}

/// `mimic landmarks` writes its inputs as given, e.g. absolute paths; such a record still joins
/// the manifest's relative `image` when it names the same file (`observe_at`), and a plain text
/// match does not.
#[test]
fn records_naming_the_image_file_by_another_path_join_the_manifest() {
    let data = tempfile::tempdir().unwrap();
    std::fs::create_dir(data.path().join("images")).unwrap();
    std::fs::write(data.path().join("images/a.jpg"), b"").unwrap();
    let arm = arm_json(1.0, 2.0, 3.0, 4.0, 5.0);
    std::fs::write(
        data.path().join("manifest.jsonl"),
        manifest_line("images/a.jpg", 1, 0, "b1", arm.clone(), arm, None),
    )
    .unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let absolute = data.path().join("images/a.jpg").canonicalize().unwrap();
    let lm_path = elsewhere.path().join("lm.jsonl");
    std::fs::write(&lm_path, landmark_line(absolute.to_str().unwrap(), Some(0.0), 0)).unwrap();
    let lm = LandmarkFile::read(&lm_path).unwrap();
    let manifest = mimic_eval::read_manifest(&data.path().join("manifest.jsonl")).unwrap();
    let image = data.path().join(&manifest[0].image);
    assert!(matches!(lm.observe_at(&manifest[0], &image), mimic_eval::Observation::Detected { .. }));
    assert!(matches!(lm.observe(&manifest[0]), mimic_eval::Observation::Miss { .. }));
    // A different file on disk does not match.
    std::fs::write(data.path().join("images/b.jpg"), b"").unwrap();
    assert!(matches!(
        lm.observe_at(&manifest[0], &data.path().join("images/b.jpg")),
        mimic_eval::Observation::Miss { .. }
    ));
}
