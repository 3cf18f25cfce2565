//! The hands pipeline against MediaPipe 0.10.14's own numbers on the golden drawn hand
//! (shared/golden/models): palm anchors, letterbox and ROI crops vs MediaPipe's crop tensors,
//! palm detection / ROI / landmarks / handedness / next ROI vs the wheel. No runtime needed.

use std::sync::{Arc, Mutex};

use mimic_common::Handedness;
use mimic_hands::pipeline;
use mimic_hands::{HandEstimator, HandsConfig, ModelRunner, RunMode};
use mimic_vision::image_ops::{crop_to_tensor, letterbox, ImageView, NormRect, Padding};
use mimic_vision::ssd::{generate_anchors, AnchorOptions};
use mimic_vision::testing::*;

fn hand_image() -> (Vec<u8>, u32, u32) {
    load_rgb(&golden_dir().join("images/synth_hand_480.png"))
}

fn assert_rect_close(a: &NormRect, b: &NormRect, tol: f32) {
    let d = [
        a.x_center - b.x_center,
        a.y_center - b.y_center,
        a.width - b.width,
        a.height - b.height,
        a.rotation - b.rotation,
    ];
    assert!(d.iter().all(|x| x.abs() <= tol), "{a:?} vs {b:?}");
}

#[test]
fn palm_anchors_equal_mediapipe_table() {
    let (shape, golden) = npy("palm_detection_full/anchors_xywh.npy");
    assert_eq!(shape, vec![2016, 4]);
    let anchors = generate_anchors(&AnchorOptions::palm_detection());
    for (a, g) in anchors.iter().zip(golden.chunks(4)) {
        assert!(
            (a.x_center - g[0]).abs() < 1e-6 && (a.y_center - g[1]).abs() < 1e-6 && a.w == g[2] && a.h == g[3],
            "{a:?} vs {g:?}"
        );
    }
    assert_eq!(anchors.len(), 2016);
}

#[test]
fn letterbox_and_roi_crop_match_mediapipe_crops() {
    let (px, w, h) = hand_image();
    let img = ImageView::packed(&px, w, h).unwrap();
    let mut palm_in = vec![0.0; pipeline::PALM_INPUT.len()];
    letterbox(img, &pipeline::PALM_INPUT, &mut palm_in).unwrap();
    let (worst, frac) = level_diff(&palm_in, &npy("palm_detection_full/input_1.npy").1, 0.0, 1.0);
    eprintln!("palm letterbox vs MediaPipe: max {worst} levels, {:.3}% differ", frac * 100.0);
    assert!(worst <= 1.01 && frac < 0.005, "max {worst} levels, {frac} differ");
    let roi = rect(&pipeline_json()["hands"]["rects_from_palm_detections"][0]);
    let mut lm_in = vec![0.0; pipeline::LANDMARK_INPUT.len()];
    crop_to_tensor(img, Some(&roi), &pipeline::LANDMARK_INPUT, &mut lm_in).unwrap();
    let (worst, frac) = level_diff(&lm_in, &npy("hand_landmark_full/input_1.npy").1, 0.0, 1.0);
    eprintln!("hand crop vs MediaPipe: max {worst} levels, {:.3}% differ", frac * 100.0);
    assert!(worst <= 1.01 && frac < 0.005, "max {worst} levels, {frac} differ");
}

#[test]
fn palm_detection_and_roi_decode_like_mediapipe() {
    let mp = pipeline_json();
    let anchors = generate_anchors(&AnchorOptions::palm_detection());
    let palms = pipeline::decode_palms(
        &npy("palm_detection_full/output_1_Identity.npy").1,
        &npy("palm_detection_full/output_1_Identity_1.npy").1,
        &anchors,
        0.5,
        &Padding::default(),
        2,
    )
    .unwrap();
    let expected = mp["hands"]["palm_detections"].as_array().unwrap();
    assert_eq!(palms.len(), expected.len());
    let (d, m) = (&palms[0], &expected[0]);
    assert!((d.score - f(&m["score"])).abs() < 1e-6);
    for (a, b) in [(d.xmin, &m["xmin"]), (d.ymin, &m["ymin"]), (d.width, &m["w"]), (d.height, &m["h"])] {
        assert!((a - f(b)).abs() < 2e-6, "{a} vs {b}");
    }
    for (k, kp) in d.keypoints.iter().enumerate() {
        assert!((kp[0] - f(&m["kps"][k][0])).abs() < 2e-6 && (kp[1] - f(&m["kps"][k][1])).abs() < 2e-6);
    }
    let roi = pipeline::roi_from_palm(d, 480, 480);
    assert_rect_close(&roi, &rect(&mp["hands"]["rects_from_palm_detections"][0]), 2e-6);
}

fn replay(model: &'static str, names: &'static [&'static str], calls: Arc<Mutex<usize>>) -> ModelRunner {
    let expected_input = npy(&format!("{model}/input_1.npy")).1;
    let outputs: Vec<Vec<f32>> = names.iter().map(|n| npy(&format!("{model}/output_1_{n}.npy")).1).collect();
    Box::new(move |inputs: &[&[f32]]| {
        let (worst, frac) = level_diff(inputs[0], &expected_input, 0.0, 1.0);
        if worst > 1.01 || frac > 0.005 {
            return Err(format!("{model}: input differs from MediaPipe's crop by {worst} levels ({frac})").into());
        }
        *calls.lock().unwrap() += 1;
        Ok(outputs.clone())
    })
}

fn estimator(mode: RunMode, calls: &Arc<Mutex<usize>>) -> HandEstimator {
    HandEstimator::with_models(
        &HandsConfig { mode, ..HandsConfig::default() },
        replay("palm_detection_full", &["Identity", "Identity_1"], calls.clone()),
        replay("hand_landmark_full", &["Identity", "Identity_1", "Identity_2", "Identity_3"], calls.clone()),
        224,
    )
}

#[test]
fn estimator_reproduces_mediapipe_hand_landmarks_handedness_and_next_roi() {
    let mp = pipeline_json();
    let (px, w, h) = hand_image();
    let img = ImageView::packed(&px, w, h).unwrap();
    let calls = Arc::new(Mutex::new(0));
    let mut est = estimator(RunMode::Video, &calls);
    let hands = est.process_all(img).unwrap();
    assert_eq!(hands.len(), 1);
    let hand = &hands[0];
    // MediaPipe: [["Right", 0.7203, 1]].
    assert_eq!(hand.handedness(), Handedness::Right);
    assert!((hand.decoded.handedness_score() - f(&mp["hands"]["handedness"][0][0][1])).abs() < 1e-6);
    let lms = mp["hands"]["landmarks_xyz"][0].as_array().unwrap();
    let world = mp["hands"]["world_landmarks_xyz"][0].as_array().unwrap();
    let mut worst = 0.0f32;
    for i in 0..21 {
        for k in 0..3 {
            worst = worst.max((hand.decoded.landmarks[i][k] - f(&lms[i][k])).abs());
            worst = worst.max((hand.decoded.world[i][k] - f(&world[i][k])).abs());
        }
    }
    eprintln!("hand landmarks/world max |diff| {worst}");
    assert!(worst < 1e-5, "{worst}");
    let sample = est.last_timing();
    assert!(sample.palm_detector_ran && sample.rois == 1);
    // The next ROI from the landmarks is MediaPipe's hand_rects_from_landmarks.
    let next = pipeline::roi_from_landmarks(&hand.decoded.landmarks, w, h);
    assert_rect_close(&next, &rect(&mp["hands"]["rects_from_landmarks"][0]), 2e-6);
    // Video mode with max 2 hands and one tracked: palm detection runs again; its ROI overlaps
    // the tracked one (IoU > 0.5), which replaces it: one landmark run on the tracked ROI. The
    // replayed landmark model only accepts the palm-ROI crop, so that run fails.
    assert!(est.process_all(img).is_err());
    assert_eq!(*calls.lock().unwrap(), 3);
    assert_eq!(est.last_timing().rois, 1);
}

#[test]
fn sample_conversion_keeps_two_hands_and_labels() {
    let (px, w, h) = hand_image();
    let img = ImageView::packed(&px, w, h).unwrap();
    let calls = Arc::new(Mutex::new(0));
    let mut est = estimator(RunMode::Static, &calls);
    let s = est.process(img, 33_333_000).unwrap();
    assert_eq!(s.hand_count, 1);
    let hand = &s.hands[0];
    assert!(hand.is_present() && hand.handedness() == Some(Handedness::Right));
    assert!(hand.presence_score > 0.9 && hand.landmarks[0].visibility == 1.0);
    // Static mode detects again on the next frame (and gets the same answer).
    assert_eq!(est.process(img, 66_666_000).unwrap().hand_count, 1);
    assert_eq!(*calls.lock().unwrap(), 4);
}
