//! A perfect detector: landmarks made from the development set's true 3D joints, projected
//! with its pinhole camera. What is left is the error of the geometry itself (perspective, the
//! scaled-orthographic assumption), not of MediaPipe.

use mimic_common::samples::{Hand, HandLandmarks, Handedness, Landmark, PoseLandmarks};
use mimic_eval::{evaluate, read_manifest, Observation, Reconstructor};
use mimic_reconstruct::improved::{self, Ingredients};
use mimic_reconstruct::ReconstructOptions;
use serde_json::Value;
use std::collections::HashMap;

struct Joints {
    cam: HashMap<String, [f64; 3]>,
    focal_px: f64,
    centre: [f64; 2],
    size: [u32; 2],
}

fn read_joints() -> HashMap<String, Joints> {
    let path = mimic_common::config::shared_dir().join("data/dev/manifest.jsonl");
    let mut out = HashMap::new();
    for line in std::fs::read_to_string(path).unwrap().lines().filter(|l| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line).unwrap();
        let cam = v["joints_3d_cam_m"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, p)| (k.clone(), [p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()]))
            .collect();
        let k = &v["camera"]["K"];
        out.insert(
            v["image"].as_str().unwrap().to_string(),
            Joints {
                cam,
                focal_px: k[0][0].as_f64().unwrap(),
                centre: [k[0][2].as_f64().unwrap(), k[1][2].as_f64().unwrap()],
                size: [v["camera"]["width"].as_u64().unwrap() as u32, v["camera"]["height"].as_u64().unwrap() as u32],
            },
        );
    }
    out
}

/// MediaPipe-like samples of the true joints: image landmarks by the pinhole projection (z: depth
/// relative to the hips in image-width units at the hips' scale), world landmarks relative to
/// the hips, hands with wrist / index / middle / pinky knuckles.
fn observation(j: &Joints) -> Observation {
    let (w, h) = (j.size[0] as f64, j.size[1] as f64);
    let hip = |k: usize| (j.cam["left_hip"][k] + j.cam["right_hip"][k]) / 2.0;
    let z_hips = hip(2);
    let image = |p: &[f64; 3]| {
        let x = (j.centre[0] + j.focal_px * p[0] / p[2]) / w;
        let y = (j.centre[1] + j.focal_px * p[1] / p[2]) / h;
        Landmark::new(x as f32, y as f32, (j.focal_px * (p[2] - z_hips) / z_hips / w) as f32)
    };
    let world = |p: &[f64; 3]| Landmark::new((p[0] - hip(0)) as f32, (p[1] - hip(1)) as f32, (p[2] - hip(2)) as f32);
    let mut pose = PoseLandmarks {
        image_width: j.size[0],
        image_height: j.size[1],
        person_present: 1,
        detection_score: 1.0,
        ..Default::default()
    };
    let hips_mid = [hip(0), hip(1), hip(2)];
    for i in 0..33 {
        pose.landmarks[i] = image(&hips_mid);
        pose.world_landmarks_m[i] = world(&hips_mid);
    }
    let names = [
        (11, "left_shoulder"),
        (12, "right_shoulder"),
        (13, "left_elbow"),
        (14, "right_elbow"),
        (15, "left_wrist"),
        (16, "right_wrist"),
        (17, "left_pinky_mcp"),
        (18, "right_pinky_mcp"),
        (19, "left_index_mcp"),
        (20, "right_index_mcp"),
        (21, "left_middle_mcp"),
        (22, "right_middle_mcp"),
        (23, "left_hip"),
        (24, "right_hip"),
    ];
    for (i, n) in names {
        pose.landmarks[i] = image(&j.cam[n]);
        pose.world_landmarks_m[i] = world(&j.cam[n]);
    }
    let mut hands =
        HandLandmarks { image_width: j.size[0], image_height: j.size[1], hand_count: 2, ..Default::default() };
    for (slot, side) in ["left", "right"].into_iter().enumerate() {
        let p = |n: &str| j.cam[&format!("{side}_{n}")];
        let (wr, ix, mi, pk) = (p("wrist"), p("index_mcp"), p("middle_mcp"), p("pinky_mcp"));
        let mut hand = Hand { present: 1, handedness_score: 1.0, presence_score: 1.0, ..Default::default() };
        // Legacy label: the other anatomical hand on a plain (non-mirrored) view.
        hand.handedness = if side == "left" { Handedness::Right } else { Handedness::Left } as u8;
        for k in 0..21 {
            let q = match k {
                0 => wr,
                5..=8 => ix,
                9..=12 => mi,
                13..=16 => [(mi[0] + pk[0]) / 2.0, (mi[1] + pk[1]) / 2.0, (mi[2] + pk[2]) / 2.0],
                17..=20 => pk,
                _ => [(wr[0] + ix[0]) / 2.0, (wr[1] + ix[1]) / 2.0, (wr[2] + ix[2]) / 2.0],
            };
            let mut l = image(&q);
            // Hand image z is relative to the hand's wrist.
            l.z -= image(&wr).z;
            hand.landmarks[k] = l;
            hand.world_landmarks_m[k] =
                Landmark::new((q[0] - mi[0]) as f32, (q[1] - mi[1]) as f32, (q[2] - mi[2]) as f32);
        }
        hands.hands[slot] = hand;
    }
    Observation::Detected { pose, hands }
}

struct Variant(Ingredients);
impl Reconstructor for Variant {
    fn reconstruct(&self, pose: &PoseLandmarks, hands: &HandLandmarks) -> mimic_common::ArmAngles {
        improved::reconstruct_with(pose, Some(hands), &ReconstructOptions::default(), &self.0)
    }
}

fn mae(ing: Ingredients) -> [f64; 5] {
    let manifest = read_manifest(&mimic_common::config::shared_dir().join("data/dev/manifest.jsonl")).unwrap();
    let joints = read_joints();
    let observations: Vec<Observation> = manifest.iter().map(|r| observation(&joints[&r.image])).collect();
    let outcomes = evaluate(&manifest, &observations, &Variant(ing));
    let s = mimic_eval::Summary::new("", "", "", &outcomes);
    std::array::from_fn(|k| s.overall.vs_truth.mae_deg(k).unwrap())
}

/// Scaled orthography leaves perspective error on perfect landmarks, but far less than the
/// paper's formulas, whose branch switches flip on perfect input (forearm rotation).
#[test]
fn improved_formulations_beat_the_papers_on_perfect_landmarks() {
    let orthographic = mae(Ingredients::default());
    let paper = mae(Ingredients::none());
    eprintln!("perfect landmarks, MAE vs truth: paper {paper:.2?}, improved {orthographic:.2?}");
    let mean = |a: &[f64; 5]| a.iter().sum::<f64>() / 5.0;
    assert!(mean(&orthographic) < 0.7 * mean(&paper), "{orthographic:?} vs {paper:?}");
    assert!(paper[3] > 2.0 * orthographic[3]);
}

#[test]
fn calibrated_pitch_is_exact_under_perspective_on_perfect_landmarks() {
    // Perfect landmarks sit on the joints: the frontal T-pose measures no shoulder offset, and
    // with it the focal length makes shoulder pitch's own lift perspective.
    let joints = read_joints();
    let Observation::Detected { pose, .. } = observation(&joints["images/f168_p01_v00.jpg"]) else { panic!() };
    assert!(improved::BodyCalibration::is_t_pose(&pose));
    let c = improved::BodyCalibration::from_t_pose(&pose).unwrap();
    assert!(c.shoulder_drop_per_torso.abs() < 1e-3, "{c:?}");
    let focal = joints.values().next().unwrap().focal_px;
    let calibrated = mae(Ingredients { calibration: Some(c), focal_px: Some(focal), ..Ingredients::default() });
    let uncalibrated = mae(Ingredients { focal_px: Some(focal), ..Ingredients::default() });
    let orthographic = mae(Ingredients::default());
    eprintln!(
        "perfect landmarks, pitch MAE: calibrated + focal {:.2}, focal alone {:.2}, orthographic {:.2}",
        calibrated[0], uncalibrated[0], orthographic[0]
    );
    assert!(calibrated[0] < 0.5, "{calibrated:?}");
    // Uncalibrated, the focal length is not used: the scaled-orthographic pitch.
    assert!((uncalibrated[0] - orthographic[0]).abs() < 1e-9 && orthographic[0] > 1.0, "{uncalibrated:?}");
    // The other angles stay scaled-orthographic.
    for k in 1..5 {
        assert!((calibrated[k] - orthographic[k]).abs() < 0.05, "{calibrated:?} vs {orthographic:?}");
    }
}
