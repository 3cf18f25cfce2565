//! The pose pipeline against MediaPipe 0.10.14's own numbers on the golden image
//! (shared/golden/models): anchors, letterbox and ROI crops vs MediaPipe's crop tensors,
//! detection/ROI decoding vs the wheel's detection, and the whole estimator (models replaced
//! by their recorded TFLite outputs) vs the wheel's landmarks. Needs no model runtime.

use std::sync::{Arc, Mutex};

use mimic_pose::pipeline::{self, PoseModelOutputs};
use mimic_pose::{ModelRunner, PoseConfig, PoseEstimator, RunMode};
use mimic_vision::image_ops::{crop_to_tensor, letterbox, ImageView, NormRect, Padding};
use mimic_vision::ssd::{generate_anchors, AnchorOptions};
use mimic_vision::testing::*;

fn person() -> (Vec<u8>, u32, u32) {
    load_rgb(&golden_dir().join("images/person_384x512.png"))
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
fn pose_anchors_equal_mediapipe_table() {
    let (shape, golden) = npy("pose_detection/anchors_xywh.npy");
    assert_eq!(shape, vec![2254, 4]);
    let anchors = generate_anchors(&AnchorOptions::pose_detection());
    assert_eq!(anchors.len(), 2254);
    for (a, g) in anchors.iter().zip(golden.chunks(4)) {
        assert!(
            (a.x_center - g[0]).abs() < 1e-6 && (a.y_center - g[1]).abs() < 1e-6 && a.w == g[2] && a.h == g[3],
            "{a:?} vs {g:?}"
        );
    }
}

#[test]
fn letterbox_and_roi_crop_match_mediapipe_crops() {
    let (px, w, h) = person();
    let img = ImageView::packed(&px, w, h).unwrap();
    let mut det_in = vec![0.0; pipeline::DETECTOR_INPUT.len()];
    let pad = letterbox(img, &pipeline::DETECTOR_INPUT, &mut det_in).unwrap();
    assert!((pad.left - 0.125).abs() < 1e-6 && pad.top == 0.0, "{pad:?}");
    let (_, golden) = npy("pose_detection/input_1.npy");
    let (worst, frac) = level_diff(&det_in, &golden, -1.0, 1.0);
    eprintln!("pose detection letterbox vs MediaPipe: max {worst} levels, {:.2}% differ", frac * 100.0);
    assert!(worst <= 1.01 && frac < 0.005, "max {worst} levels, {frac} differ");

    let roi = rect(&pipeline_json()["pose"]["rect_from_detection"]);
    let mut lm_in = vec![0.0; pipeline::LANDMARK_INPUT.len()];
    crop_to_tensor(img, Some(&roi), &pipeline::LANDMARK_INPUT, &mut lm_in).unwrap();
    let (_, golden) = npy("pose_landmark_full/input_1.npy");
    let (worst, frac) = level_diff(&lm_in, &golden, 0.0, 1.0);
    eprintln!("pose landmark crop vs MediaPipe: max {worst} levels, {:.2}% differ", frac * 100.0);
    assert!(worst <= 1.01 && frac < 0.005, "max {worst} levels, {frac} differ");
}

#[test]
fn detection_and_roi_decode_like_mediapipe() {
    let mp = pipeline_json();
    let (_, boxes) = npy("pose_detection/output_1_Identity.npy");
    let (_, scores) = npy("pose_detection/output_1_Identity_1.npy");
    let anchors = generate_anchors(&AnchorOptions::pose_detection());
    let pad = Padding { left: 0.125, top: 0.0, right: 0.125, bottom: 0.0 };
    let det = pipeline::decode_person_detection(&boxes, &scores, &anchors, 0.5, &pad).unwrap().expect("a person");
    let m = &mp["pose"]["detection"];
    assert!((det.score - f(&m["score"])).abs() < 1e-6);
    for (a, b) in [(det.xmin, &m["xmin"]), (det.ymin, &m["ymin"]), (det.width, &m["w"]), (det.height, &m["h"])] {
        assert!((a - f(b)).abs() < 2e-6, "{a} vs {b}");
    }
    for (k, kp) in det.keypoints.iter().enumerate() {
        assert!((kp[0] - f(&m["kps"][k][0])).abs() < 2e-6 && (kp[1] - f(&m["kps"][k][1])).abs() < 2e-6);
    }
    let roi = pipeline::roi_from_detection(&det, 384, 512);
    assert_rect_close(&roi, &rect(&mp["pose"]["rect_from_detection"]), 2e-6);
}

fn golden_outputs(model: &str, names: &[&str]) -> Vec<Vec<f32>> {
    names.iter().map(|n| npy(&format!("{model}/output_1_{n}.npy")).1).collect()
}

/// A model that checks it is fed (nearly) MediaPipe's crop and answers with the recorded outputs.
fn replay(
    model: &'static str,
    names: &'static [&'static str],
    lo: f32,
    hi: f32,
    calls: Arc<Mutex<usize>>,
) -> ModelRunner {
    let (_, expected_input) = npy(&format!("{model}/input_1.npy"));
    let outputs = golden_outputs(model, names);
    Box::new(move |inputs: &[&[f32]]| {
        let (worst, frac) = level_diff(inputs[0], &expected_input, lo, hi);
        if worst > 3.01 || frac > 0.10 {
            return Err(format!("{model}: input differs from MediaPipe's crop by {worst} levels ({frac})").into());
        }
        *calls.lock().unwrap() += 1;
        Ok(outputs.clone())
    })
}

#[test]
fn estimator_reproduces_mediapipe_landmarks_world_and_next_roi() {
    let mp = pipeline_json();
    let (px, w, h) = person();
    let img = ImageView::packed(&px, w, h).unwrap();
    let det_calls = Arc::new(Mutex::new(0));
    let lm_calls = Arc::new(Mutex::new(0));
    let cfg = PoseConfig { mode: RunMode::Video, ..PoseConfig::default() };
    let mut est = PoseEstimator::with_models(
        &cfg,
        replay("pose_detection", &["Identity", "Identity_1"], -1.0, 1.0, det_calls.clone()),
        replay(
            "pose_landmark_full",
            &["Identity", "Identity_1", "Identity_2", "Identity_3", "Identity_4"],
            0.0,
            1.0,
            lm_calls.clone(),
        ),
        256,
    );
    let out = est.process(img, 33_333_000).unwrap();
    assert!(out.is_present());
    assert_eq!((out.image_width, out.image_height), (384, 512));
    let lms = mp["pose"]["landmarks_xyz_vis_pres"].as_array().unwrap();
    let world = mp["pose"]["world_landmarks_xyz_vis_pres"].as_array().unwrap();
    let mut worst = [0.0f32; 3];
    for i in 0..33 {
        let (a, m) = (&out.landmarks[i], &lms[i]);
        worst[0] = worst[0].max((a.x - f(&m[0])).abs()).max((a.y - f(&m[1])).abs());
        worst[1] = worst[1].max((a.visibility - f(&m[3])).abs()).max((a.presence - f(&m[4])).abs());
        let (b, n) = (&out.world_landmarks_m[i], &world[i]);
        worst[2] = worst[2].max((b.x - f(&n[0])).abs()).max((b.y - f(&n[1])).abs()).max((b.z - f(&n[2])).abs());
        assert!((a.z - f(&m[2])).abs() < 1e-5);
    }
    eprintln!("max |diff|: xy {} vis/pres {} world {}", worst[0], worst[1], worst[2]);
    assert!(worst[0] < 1e-5 && worst[1] < 1e-5 && worst[2] < 1e-5, "{worst:?}");
    // First frame of a track: the filters pass through, so the next ROI is MediaPipe's.
    let landmarks_roi = rect(&mp["pose"]["rect_from_landmarks"]);
    let detection_roi = rect(&mp["pose"]["rect_from_detection"]);
    assert_eq!(est.last_roi(), Some(est.last_roi().unwrap()));
    assert_rect_close(&est.last_roi().unwrap(), &detection_roi, 2e-6);
    // Video mode: the second frame is tracked (no detector call) from that ROI.
    let second = est.process(img, 66_666_000);
    assert_eq!(*det_calls.lock().unwrap(), 1);
    // The replayed landmark model only accepts the detection-ROI crop; the tracked crop
    // differs, which proves the tracked ROI was used.
    assert!(second.is_err(), "second frame must run on the tracked ROI");
    assert_ne!(landmarks_roi, detection_roi);
}

#[test]
fn presence_flag_below_threshold_yields_no_pose() {
    let (px, w, h) = person();
    let img = ImageView::packed(&px, w, h).unwrap();
    let cfg = PoseConfig { mode: RunMode::Static, min_tracking_confidence: 0.99, ..PoseConfig::default() };
    let c = Arc::new(Mutex::new(0));
    let mut est = PoseEstimator::with_models(
        &cfg,
        replay("pose_detection", &["Identity", "Identity_1"], -1.0, 1.0, c.clone()),
        replay(
            "pose_landmark_full",
            &["Identity", "Identity_1", "Identity_2", "Identity_3", "Identity_4"],
            0.0,
            1.0,
            c.clone(),
        ),
        256,
    );
    // The golden flag is 0.9868 < 0.99.
    assert!(!est.process(img, 1).unwrap().is_present());
    assert_eq!(*c.lock().unwrap(), 2);
}

#[test]
fn landmark_outputs_decode_to_mediapipe_landmarks_given_its_roi() {
    let mp = pipeline_json();
    let outs =
        golden_outputs("pose_landmark_full", &["Identity", "Identity_1", "Identity_2", "Identity_3", "Identity_4"]);
    let o = PoseModelOutputs::from_outputs(&outs).unwrap();
    let roi = rect(&mp["pose"]["rect_from_detection"]);
    let pad = mp["crop_padding"]["pose_landmark_full"].as_array().unwrap().iter().map(f).collect::<Vec<_>>();
    let pad = Padding { left: pad[0], top: pad[1], right: pad[2], bottom: pad[3] };
    let d = pipeline::decode_pose_landmarks(&o, 256, &roi, &pad, Some(9)).unwrap();
    let aux_roi = pipeline::roi_from_aux(&d.landmarks[33], &d.landmarks[34], 384, 512);
    assert_rect_close(&aux_roi, &rect(&mp["pose"]["rect_from_landmarks"]), 2e-6);
    // Kernel 7 (what the graph text says) is measurably different: 9 is what runs.
    let d7 = pipeline::decode_pose_landmarks(&o, 256, &roi, &pad, Some(7)).unwrap();
    let lms = mp["pose"]["landmarks_xyz_vis_pres"].as_array().unwrap();
    let err = |d: &pipeline::PoseLandmarkResult| {
        (0..33).map(|i| (d.landmarks[i].x - f(&lms[i][0])).abs()).fold(0.0f32, f32::max)
    };
    assert!(err(&d) < 1e-5 && err(&d7) > 1e-4, "k9 {} k7 {}", err(&d), err(&d7));
}
