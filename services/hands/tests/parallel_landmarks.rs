//! `landmark_workers = 2` (a frame's second hand ROI on a worker thread with its own session of
//! the landmark model) gives exactly the hands of `landmark_workers = 1` (one ROI after the
//! other): every output bit, every ROI and presence flag, every tracked ROI, on the dev images
//! (static mode, palm path + hands from MediaPipe's pose) and the dev sequence (video mode,
//! tracking, hands from the frame's pose and ROIs seeded from it), whichever thread ran each ROI
//! (the caller takes back a job the worker has not started). Real models.
//!
//! Needs models/ (scripts/fetch-models.sh); fails with a message saying so when it is missing.

use mimic_vision::testing as support;

use std::path::Path;

use mimic_common::landmarks_jsonl::read_records;
use mimic_hands::config::LandmarkWorkers;
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};

fn pair(mode: RunMode) -> (HandEstimator, HandEstimator) {
    let make = |workers| {
        HandEstimator::new(&HandsConfig {
            mode,
            landmark_workers: LandmarkWorkers::Fixed(workers),
            ..HandsConfig::default()
        })
        .unwrap_or_else(|e| panic!("cannot load the hand models ({e}): run scripts/fetch-models.sh first"))
    };
    let (seq, par) = (make(1), make(2));
    assert_eq!((seq.landmark_threads(), par.landmark_threads()), (1, 2));
    (seq, par)
}

/// Runs `step` on both estimators for each record's image and compares everything they expose.
/// Returns how many frames ran two or more ROIs (the worker's share).
fn compare(
    dir: &Path,
    reference: &str,
    mode: RunMode,
    mut step: impl FnMut(usize, &mut HandEstimator, ImageView<'_>, &mimic_common::samples::PoseLandmarks) -> String,
) -> usize {
    let records = read_records(&dir.join(reference)).unwrap();
    assert!(!records.is_empty(), "{reference}");
    let (mut seq, mut par) = pair(mode);
    let (mut multi, mut by_worker) = (0, 0);
    for (k, r) in records.iter().enumerate() {
        let pose = r.pose_landmarks().unwrap();
        let (px, w, h) = support::load_rgb(&dir.join(&r.source));
        let view = ImageView::packed(&px, w, h).unwrap();
        let a = step(k, &mut seq, view, &pose);
        let b = step(k, &mut par, view, &pose);
        assert_eq!(a, b, "{}: hands differ", r.source);
        assert_eq!(seq.last_roi_flags(), par.last_roi_flags(), "{}: ROIs or flags differ", r.source);
        assert_eq!(seq.tracked_rois(), par.tracked_rois(), "{}: tracked ROIs differ", r.source);
        assert_eq!(seq.seeded_rois(), par.seeded_rois(), "{}: seeded ROIs differ", r.source);
        multi += (par.last_roi_flags().len() >= 2) as usize;
        by_worker += par.last_timing().worker_rois;
    }
    assert_eq!(par.landmark_threads(), 2, "the worker is still alive");
    // A job the worker has not started when the caller is done with its own ROI is run by the
    // caller; the worker gets ~7 ms to start, so on any machine it takes some.
    assert!(by_worker > 0, "the worker ran no ROI");
    eprintln!("{reference}: {multi} frames with 2+ ROIs, {by_worker} ROIs run by the worker");
    multi
}

#[test]
fn static_mode_parallel_landmarks_equal_sequential_on_dev_images() {
    let dir = mimic_common::config::shared_dir().join("data/dev");
    let multi = compare(&dir, "mediapipe_reference.jsonl", RunMode::Static, |_, est, view, pose| {
        // Palm path, then hands from the pose for the sides it missed (`mimic eval`'s inference).
        let mut hands = est.process_all(view).unwrap();
        let palm = format!("{hands:?}");
        est.add_hands_from_pose(view, pose, &mut hands).unwrap();
        format!("{palm}\n{hands:?}")
    });
    assert!(multi > 10, "only {multi} images with two hand ROIs: the worker was barely exercised");
}

#[test]
fn video_mode_parallel_landmarks_equal_sequential_on_dev_sequence() {
    let dir = mimic_common::config::shared_dir().join("data/dev-sequence");
    let multi = compare(&dir, "mediapipe_reference_video.jsonl", RunMode::Video, |k, est, view, pose| {
        let mut hands = est.process_all(view).unwrap();
        let palm = format!("{hands:?}");
        // Both ways the service uses a pose: the frame's own (hands join this frame) and an
        // earlier one (ROIs seeded for the next frame), alternating.
        if hands.len() < 2 {
            if k % 2 == 0 {
                est.add_hands_from_pose(view, pose, &mut hands).unwrap();
            } else {
                est.seed_from_pose(view, pose).unwrap();
            }
        }
        format!("{palm}\n{hands:?}\n{:?}", est.last_timing().rois)
    });
    assert!(multi > 10, "only {multi} frames with two hand ROIs: the worker was barely exercised");
}
