//! Hands from the pose against MediaPipe 0.10.14 Holistic's own output on the dev images
//! (static mode), with the real models. The goldens `tests/data/holistic_dev_hands.jsonl` were
//! written by `tools/holistic_hands_reference.py` (its docs give the command), whose graph is
//! Holistic's registered hand subgraphs and matches `mp.solutions.holistic` to 0 px. Holistic's
//! pose is MediaPipe Pose's (identical on these images), so the pose comes from
//! `shared/data/dev/mediapipe_reference.jsonl`.
//!
//! Per image: the same sides get a hand, with the same handedness label; both ROIs (from the pose,
//! after the re-crop model) and the landmarks agree.
//!
//! Needs models/ (scripts/fetch-models.sh); fails with a message saying so when it is missing.

use mimic_vision::testing as support;

use std::collections::HashMap;

use mimic_common::landmarks_jsonl::read_records;
use mimic_common::Arm;
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};
use mimic_vision::image_ops::NormRect;
use serde_json::Value;

fn rect_diff(a: &NormRect, b: &NormRect, w: u32, h: u32) -> (f32, f32) {
    let (w, h) = (w as f32, h as f32);
    let px = [
        (a.x_center - b.x_center) * w,
        (a.y_center - b.y_center) * h,
        (a.width - b.width) * w,
        (a.height - b.height) * h,
    ]
    .iter()
    .fold(0.0f32, |m, d| m.max(d.abs()));
    let dr = (a.rotation - b.rotation).sin().abs();
    (px, dr)
}

#[test]
fn hands_from_pose_match_holistic_on_dev_images() {
    let dir = mimic_common::config::shared_dir().join("data/dev");
    let poses: HashMap<String, _> = read_records(&dir.join("mediapipe_reference.jsonl"))
        .unwrap()
        .into_iter()
        .map(|r| (r.source.clone(), r.pose_landmarks().unwrap()))
        .collect();
    let golden = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/holistic_dev_hands.jsonl"))
        .expect("tests/data/holistic_dev_hands.jsonl");
    let mut est = HandEstimator::new(&HandsConfig { mode: RunMode::Static, ..HandsConfig::default() })
        .unwrap_or_else(|e| panic!("cannot load the hand models ({e}): run scripts/fetch-models.sh first"));
    let (mut hands, mut worst_roi_px, mut worst_lm) = (0, 0.0f32, (0.0f64, String::new()));
    let mut failures = Vec::new();
    for line in golden.lines() {
        let g: Value = serde_json::from_str(line).unwrap();
        let source = g["source"].as_str().unwrap();
        let (px, w, h) = support::load_rgb(&dir.join(source));
        let ours = est.hands_from_pose(ImageView::packed(&px, w, h).unwrap(), &poses[source], &[]).unwrap();
        let theirs = g["hands"].as_array().unwrap();
        let sides = |it: &mut dyn Iterator<Item = String>| it.collect::<Vec<_>>();
        let (a, b) = (
            sides(&mut ours.iter().map(|x| if x.arm == Arm::Left { "left".to_string() } else { "right".to_string() })),
            sides(&mut theirs.iter().map(|x| x["side"].as_str().unwrap().to_string())),
        );
        if a != b {
            failures.push(format!("{source}: sides {a:?}, Holistic {b:?}"));
            continue;
        }
        let diag = ((w as f64).powi(2) + (h as f64).powi(2)).sqrt();
        for (o, t) in ours.iter().zip(theirs) {
            hands += 1;
            let what = format!("{source} {:?}", o.arm);
            let label = o.hand.handedness().label();
            if label != t["label"].as_str().unwrap() {
                failures.push(format!("{what}: handedness {label}, Holistic {}", t["label"]));
            }
            for (name, ours_roi, key) in
                [("ROI from pose", &o.roi_from_pose, "roi_from_pose"), ("re-crop ROI", &o.hand.roi, "roi_from_recrop")]
            {
                let (dpx, drot) = rect_diff(ours_roi, &support::rect(&t[key]), w, h);
                worst_roi_px = worst_roi_px.max(dpx);
                // Sub-pixel: the ROI from the pose is arithmetic on the same landmarks; the
                // re-crop ROI passes a uint8 crop through ONNX Runtime instead of XNNPACK.
                if dpx > 0.5 || drot > 2e-3 {
                    failures.push(format!("{what}: {name} differs by {dpx:.3} px, sin(rotation) {drot:.4}"));
                }
            }
            let xy = t["xy"].as_array().unwrap();
            let d: f64 = o
                .hand
                .decoded
                .landmarks
                .iter()
                .zip(xy)
                .map(|(p, q)| {
                    let (qx, qy) = (support::f(&q[0]), support::f(&q[1]));
                    (((p[0] - qx) * w as f32) as f64).hypot(((p[1] - qy) * h as f32) as f64)
                })
                .sum::<f64>()
                / 21.0;
            if d / diag > worst_lm.0 {
                worst_lm = (d / diag, what.clone());
            }
            // The palm path's static criterion (mean distance under 0.5 % of the diagonal).
            if d / diag > 0.005 {
                failures.push(format!("{what}: mean landmark distance {d:.2} px"));
            }
        }
    }
    eprintln!(
        "hands from pose: {hands} hands compared, worst ROI difference {worst_roi_px:.4} px, worst mean landmark \
         distance {:.4}% of diagonal ({})",
        worst_lm.0 * 100.0,
        worst_lm.1
    );
    assert!(hands >= 100, "only {hands} hands compared");
    assert!(failures.is_empty(), "{} differences from Holistic:\n{}", failures.len(), failures.join("\n"));
}

/// Video mode: on a T-pose seen frontally (palms down, edge-on: the palm detector finds no hand)
/// the pose seeds both hands' ROIs, and the next frame tracks both hands there.
#[test]
fn video_mode_seeds_missing_hands_from_the_pose() {
    let dir = mimic_common::config::shared_dir().join("data/dev");
    let source = "images/f168_p01_v00.jpg";
    let rec = read_records(&dir.join("mediapipe_reference.jsonl")).unwrap().into_iter().find(|r| r.source == source);
    let rec = rec.expect("the dev set's frontal T-pose");
    let pose = rec.pose_landmarks().unwrap();
    let (px, w, h) = support::load_rgb(&dir.join(source));
    let view = ImageView::packed(&px, w, h).unwrap();
    let mut est = HandEstimator::new(&HandsConfig { mode: RunMode::Video, ..HandsConfig::default() })
        .unwrap_or_else(|e| panic!("cannot load the hand models ({e}): run scripts/fetch-models.sh first"));
    // The palm path alone, twice: no hand, nothing tracked.
    assert_eq!(est.process_all(view).unwrap().len(), 0);
    assert!(est.tracked_rois().is_empty());
    assert_eq!(est.process_all(view).unwrap().len(), 0);
    assert_eq!(est.seed_from_pose(view, &pose).unwrap(), 2);
    // Seeding again adds nothing: both sides are covered by the seeded ROIs.
    assert_eq!(est.seed_from_pose(view, &pose).unwrap(), 0);
    assert!(est.tracked_rois().is_empty() && est.seeded_rois().len() == 2);
    let hands = est.process_all(view).unwrap();
    // Seeded ROIs are not tracked hands: palm detection still ran (and found nothing).
    assert!(est.last_timing().palm_detector_ran);
    assert_eq!(hands.len(), 2, "both seeded hands found");
    assert!(est.seeded_rois().is_empty() && est.tracked_rois().len() == 2, "and tracked from then on");
    for arm in Arm::BOTH {
        let wrist = pose.landmarks[mimic_hands::from_pose::pose_palm_indices(arm)[0]];
        let nearest = hands
            .iter()
            .map(|hd| {
                let l = hd.decoded.landmarks[0];
                ((l[0] - wrist.x) * w as f32).hypot((l[1] - wrist.y) * h as f32)
            })
            .fold(f32::INFINITY, f32::min);
        // Within a hand's length (about 10 % of the image width here) of the pose wrist.
        assert!(nearest < 0.05 * w as f32, "{arm:?}: nearest hand wrist {nearest:.1} px from the pose wrist");
    }
    // They keep being tracked from their own landmarks, without palm detection.
    assert_eq!(est.process_all(view).unwrap().len(), 2);
    assert!(!est.last_timing().palm_detector_ran);
}

/// Video mode, the frame's own pose in time: the hands from the pose join the frame and are
/// tracked from the next frame on; a hand already found is not added twice.
#[test]
fn video_mode_adds_and_tracks_hands_from_the_frames_pose() {
    let dir = mimic_common::config::shared_dir().join("data/dev");
    let source = "images/f168_p01_v00.jpg";
    let rec = read_records(&dir.join("mediapipe_reference.jsonl")).unwrap().into_iter().find(|r| r.source == source);
    let pose = rec.expect("the dev set's frontal T-pose").pose_landmarks().unwrap();
    let (px, w, h) = support::load_rgb(&dir.join(source));
    let view = ImageView::packed(&px, w, h).unwrap();
    let mut est = HandEstimator::new(&HandsConfig { mode: RunMode::Video, ..HandsConfig::default() })
        .unwrap_or_else(|e| panic!("cannot load the hand models ({e}): run scripts/fetch-models.sh first"));
    let mut hands = est.process_all(view).unwrap();
    assert!(hands.is_empty(), "the palm detector finds no hand on this image");
    assert_eq!(est.add_hands_from_pose(view, &pose, &mut hands).unwrap(), 2);
    assert_eq!((hands.len(), est.tracked_rois().len()), (2, 2));
    // The same hands again: each side is covered by the hand already found.
    assert_eq!(est.hands_from_pose(view, &pose, &hands).unwrap().len(), 0);
    let next = est.process_all(view).unwrap();
    assert!(!est.last_timing().palm_detector_ran, "two tracked hands: no palm detection");
    assert_eq!(next.len(), 2);
    let sample = HandEstimator::sample(&next, w, h);
    assert_eq!(sample.hand_count, 2);
}
