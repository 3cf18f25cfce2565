//! The paper's method on MediaPipe's own landmarks for the development set: the figures the
//! accuracy issue quotes (pitch 6.6, roll 44.7, elbow 39.9, forearm 59.9, wrist 30.6 vs truth).

use mimic_eval::ablation::AblationSetup;
use mimic_eval::{evaluate, EvalJob, LandmarkFile, Observation, ReconstructMethod};
use mimic_reconstruct::improved::BodyCalibration;
use mimic_reconstruct::ReconstructOptions;
use std::collections::HashMap;

#[test]
fn paper_method_on_mediapipe_reference_reproduces_the_issue_figures() {
    let dev = mimic_common::config::shared_dir().join("data/dev");
    let lm = LandmarkFile::read(&dev.join("mediapipe_reference.jsonl")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let method = ReconstructMethod(ReconstructOptions::paper());
    let job = EvalJob {
        manifest_label: "manifest.jsonl".into(),
        landmarks_label: "mediapipe_reference.jsonl".into(),
        method_name: "paper".into(),
        method: &method,
        out_dir: dir.path().to_path_buf(),
        font: mimic_eval::plots::DEFAULT_FONT.into(),
    };
    let manifest = mimic_eval::read_manifest(&dev.join("manifest.jsonl")).unwrap();
    let observations: Vec<_> = manifest.iter().map(|r| lm.observe(r)).collect();
    let out = mimic_eval::run(&job, &manifest, &observations).unwrap();
    let mae = &out.summary.overall.vs_truth;
    let expected = [6.6, 44.7, 39.9, 59.9, 30.6];
    for (k, e) in expected.iter().enumerate() {
        let got = mae.mae_deg(k).unwrap();
        assert!((got - e).abs() < 0.05, "joint {k}: {got:.2} vs the issue's {e}");
    }
    assert_eq!(out.summary.overall.detected_share(), Some(1.0));
    let hands = out.summary.overall.hand_used_share().unwrap();
    assert!((0.75..0.9).contains(&hands), "hand share {hands}");
}

#[test]
fn improved_method_beats_the_paper_on_the_dev_set() {
    let dev = mimic_common::config::shared_dir().join("data/dev");
    let lm = LandmarkFile::read(&dev.join("mediapipe_reference.jsonl")).unwrap();
    let manifest = mimic_eval::read_manifest(&dev.join("manifest.jsonl")).unwrap();
    let variants = vec![
        ("paper".to_string(), mimic_reconstruct::improved::Ingredients::none()),
        ("improved".to_string(), mimic_reconstruct::improved::Ingredients::default()),
    ];
    let observations: Vec<_> = manifest.iter().map(|r| lm.observe(r)).collect();
    let setup = AblationSetup {
        opts: ReconstructOptions::default(),
        calibration_by_body: HashMap::new(),
        manifest_focal: false,
        focal_px: None,
        track_signs_fps: None,
    };
    let rows = mimic_eval::ablation::run(&manifest, &observations, &variants, &setup);
    let (paper, ours) = (&rows[0].1.overall.vs_truth, &rows[1].1.overall.vs_truth);
    // The ingredient-free variant is the paper's method.
    assert!((paper.mean_of_joints_deg().unwrap() - 36.3).abs() < 0.05);
    // Mean at most 2/3 of the paper's, and no joint worse than the paper's by more than 0.1 degree.
    assert!(ours.mean_of_joints_deg().unwrap() < 0.7 * paper.mean_of_joints_deg().unwrap());
    for k in 0..5 {
        assert!(ours.mae_deg(k).unwrap() <= paper.mae_deg(k).unwrap() + 0.1, "joint {k}");
    }
    // The figures of eval/RESULTS.md (pitch, roll, elbow, forearm rotation, wrist).
    let got: Vec<f64> = (0..5).map(|k| ours.mae_deg(k).unwrap()).collect();
    eprintln!("improved on the dev set: {got:.3?}, mean {:.3}", ours.mean_of_joints_deg().unwrap());
    for (k, want) in IMPROVED_DEV_MAE_DEG.iter().enumerate() {
        assert!((got[k] - want).abs() < 0.05, "joint {k}: {:.3} vs pinned {want}", got[k]);
    }
}

/// The improved method's MAE vs truth on the dev set with MediaPipe's reference landmarks.
const IMPROVED_DEV_MAE_DEG: [f64; 5] = [6.406, 16.695, 4.852, 37.567, 17.205];

/// A set's manifest and landmark file, observed once, and its per-body T-pose calibrations as
/// `mimic eval` finds them by default (with the images used).
struct Calibrated {
    manifest: Vec<mimic_eval::ManifestRecord>,
    observations: Vec<Observation>,
    calibrations: HashMap<String, BodyCalibration>,
    used: Vec<String>,
}

fn calibrated(set: &str, landmarks: &str) -> Calibrated {
    let dir = mimic_common::config::shared_dir().join(set);
    let lm = LandmarkFile::read(&dir.join(landmarks)).unwrap();
    let manifest = mimic_eval::read_manifest(&dir.join("manifest.jsonl")).unwrap();
    let observations: Vec<Observation> = manifest.iter().map(|r| lm.observe(r)).collect();
    let c = mimic_eval::variant::t_pose_calibrations(&manifest, &observations);
    let (calibrations, used) = (c.by_body, c.images);
    Calibrated { manifest, observations, calibrations, used }
}

impl Calibrated {
    /// The default improved method's MAE vs truth with these calibrations (or none), the
    /// manifest's focal length for calibrated pitch.
    fn mae_deg(&self, calibrated: bool) -> Vec<f64> {
        let method = mimic_eval::variant::ImprovedVariant {
            opts: ReconstructOptions::default(),
            ingredients: Default::default(),
            calibration_by_body: if calibrated { self.calibrations.clone() } else { HashMap::new() },
            manifest_focal: true,
        };
        let outcomes = evaluate(&self.manifest, &self.observations, &method);
        let s = mimic_eval::Summary::new("", "", "", &outcomes);
        (0..5).map(|k| s.overall.vs_truth.mae_deg(k).unwrap()).collect()
    }
}

/// The same, calibrated as `mimic eval` does by default: each body on its records that look
/// like a frontal T-pose (found without the pose labels), shoulder pitch of the calibrated
/// bodies under perspective with the manifest's focal length.
#[test]
fn calibrated_improved_method_on_the_dev_set() {
    let c = calibrated("data/dev", "mediapipe_reference.jsonl");
    // Frontal straight arms out sideways: the T-pose, and the three poses whose straight arms point
    // 45 degrees forward, which perspective spreads as wide at this camera distance.
    let candidates: Vec<String> =
        ["f168", "m183"].iter().flat_map(|b| [1, 6, 7, 8].map(|p| format!("images/{b}_p{p:02}_v00.jpg"))).collect();
    assert!(c.used.iter().all(|u| candidates.contains(u)), "{:?}", c.used);
    assert!(c.used.contains(&candidates[0]) && c.used.contains(&candidates[4]), "both T-poses: {:?}", c.used);
    assert!(c.calibrations.values().all(|c| (0.0..0.08).contains(&c.shoulder_drop_per_torso)), "{:?}", c.calibrations);
    let got = c.mae_deg(true);
    eprintln!("calibrated improved on the dev set: {got:.3?}");
    for (k, want) in CALIBRATED_DEV_MAE_DEG.iter().enumerate() {
        assert!((got[k] - want).abs() < 0.05, "joint {k}: {:.3} vs pinned {want}", got[k]);
        assert!(got[k] <= IMPROVED_DEV_MAE_DEG[k], "joint {k}: calibrated {:.3} worse than uncalibrated", got[k]);
    }
}

/// [`calibrated_improved_method_on_the_dev_set`]'s MAE vs truth.
const CALIBRATED_DEV_MAE_DEG: [f64; 5] = [4.961, 16.577, 4.588, 36.679, 17.050];

/// The dev sequence shows its body only turned (view 30): the calibration falls back to the
/// frames nearest to facing the camera among those whose arms look like a T-pose; on MediaPipe's
/// static landmarks shoulder pitch (what it corrects) improves by 0.9 degree, roll by 0.3, the
/// mean by 0.9, and no joint gets worse by more than a twentieth of a degree (the elbow: 5.58 ->
/// 5.61).
#[test]
fn a_body_seen_only_turned_calibrates_on_its_most_frontal_t_pose_frames() {
    let c = calibrated("data/dev-sequence", "mediapipe_reference_static.jsonl");
    assert_eq!(c.calibrations.len(), 1, "{:?}", c.used);
    assert!(!c.used.is_empty() && c.used.len() < 5, "{:?}", c.used);
    let (uncalibrated, calibrated) = (c.mae_deg(false), c.mae_deg(true));
    eprintln!("dev sequence, MediaPipe's static landmarks: {uncalibrated:.2?} -> {calibrated:.2?} ({:?})", c.used);
    assert!(calibrated[0] < uncalibrated[0] - 0.5, "pitch: {calibrated:?} vs {uncalibrated:?}");
    assert!(calibrated[1] < uncalibrated[1] - 0.1, "roll: {calibrated:?} vs {uncalibrated:?}");
    for k in 0..5 {
        assert!(calibrated[k] < uncalibrated[k] + 0.05, "joint {k}: {calibrated:?} vs {uncalibrated:?}");
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / 5.0;
    assert!(mean(&calibrated) < mean(&uncalibrated) - 0.5, "{calibrated:?} vs {uncalibrated:?}");
}

/// Records without a body label name nobody: no calibration is made for them.
#[test]
fn records_without_a_body_are_not_calibrated() {
    let mut c = calibrated("data/dev", "mediapipe_reference.jsonl");
    for r in c.manifest.iter_mut() {
        r.body = mimic_eval::manifest::UNKNOWN.to_string();
    }
    let cal = mimic_eval::variant::t_pose_calibrations(&c.manifest, &c.observations);
    assert!(cal.by_body.is_empty() && cal.images.is_empty(), "{:?}", cal.images);
}

/// `mimic eval --cross-validate body` over dev and dev2 (MediaPipe's landmarks): one fold per
/// body, six in all; the held-out predictions it writes as results.json are each fold's choice on
/// its own body (its per-body figures are the folds'), and their pooled figures the table's.
#[test]
fn cross_validation_over_the_two_sets_holds_out_each_of_the_six_bodies() {
    let data = mimic_common::config::shared_dir().join("data");
    let out = tempfile::tempdir().unwrap();
    let cmd = mimic_eval::command::EvalCommand {
        manifests: vec![data.join("dev/manifest.jsonl"), data.join("dev2/manifest.jsonl")],
        landmarks: vec![data.join("dev/mediapipe_reference.jsonl"), data.join("dev2/mediapipe_reference.jsonl")],
        observer_label: String::new(),
        method: mimic_reconstruct::Method::Improved,
        landmark_source: mimic_reconstruct::LandmarkSource::Image,
        use_hands: true,
        out_dir: out.path().to_path_buf(),
        font: mimic_eval::plots::DEFAULT_FONT.into(),
        focal_px: None,
        manifest_focal: true,
        calibration: mimic_eval::command::CalibrationSource::TPoses,
        filter: None,
        fps: 30.0,
        track_signs: false,
        hands_every: None,
        ablation: false,
        cross_validate: Some(mimic_eval::cross_validate::CrossValidateBy::Body),
        show_progress: false,
    };
    let text = mimic_eval::command::run(&cmd, |_, _| Observation::Miss { reason: "unused".into() }).unwrap();
    eprintln!("{text}");
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.path().join(name)).unwrap()).unwrap()
    };
    let (cv, results) = (read("cross_validation.json"), read("results.json"));
    let folds = cv["folds"].as_array().unwrap();
    let bodies: Vec<&str> = folds.iter().map(|f| f["held_out"].as_str().unwrap()).collect();
    assert_eq!(bodies, ["f152", "f168", "f174", "m170", "m183", "m194"]);
    for f in folds {
        let body = f["held_out"].as_str().unwrap();
        assert_eq!(f["held_out_mae_vs_truth_deg"], results["per_body"][body]["mae_vs_truth_deg"], "{body}");
    }
    assert_eq!(cv["held_out_mae_vs_truth_deg"], results["mae_vs_truth_deg"]);
    assert_eq!(results["arms"].as_array().unwrap().len(), 2 * (66 + 132));
}
