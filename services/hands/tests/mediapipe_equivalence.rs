//! The equivalence criteria against MediaPipe 0.10.14's own output, with the real
//! models through the model runtime: static mode on the development images and the golden hand;
//! video mode on the 49-frame dev sequence. Hands are compared in MediaPipe's output order:
//! same count, same handedness, mean landmark distance per hand.
//!
//! Video mode is tested two ways.
//! * Re-synchronised (`video_mode_matches_mediapipe_frame_by_frame`): before each frame the
//!   tracker is given the ROIs MediaPipe tracks, i.e. `HandLandmarksToRect` + RectTransformation
//!   of MediaPipe's previous-frame landmarks; palm detection, the "fewer than max_num_hands
//!   tracked" rule, the association and the presence threshold run as ours. Every frame must
//!   match exactly: count, handedness, distance.
//! * Free-running (`video_mode_free_running_tracks_like_mediapipe`): our own ROIs chained from
//!   our own landmarks. Tracking is chaotic at the float level, so MediaPipe itself would not
//!   reproduce its own trajectory from a ROI a ten-thousandth of a pixel away: measured with
//!   MediaPipe's own ImageToTensor + TFLite/XNNPACK (the wheel's `handlandmarkcpu` calculators),
//!   moving dev-sequence frame 3's right-hand ROI by 1e-4 px changes 68 crop values by one
//!   uint8 level and moves its landmarks by up to 0.015 px; moving it by 0.1 px moves the
//!   presence flag from 0.498 to 0.482 / 0.519. Our model and crop on MediaPipe's own ROI give
//!   MediaPipe's flag (0.49843 vs 0.49843) and landmarks to 1e-4 px, and our landmarks -> ROI
//!   on MediaPipe's landmarks gives its next ROI to 1e-4 px, but the 1e-4 px differences of ONNX
//!   Runtime vs XNNPACK grow to ~0.1 px of ROI in three tracked frames (0.13 px on frame 3).
//!   On frame 3 the right hand's flag sits at the threshold (MediaPipe 0.498 -> dropped; ours
//!   0.556 on our ROI -> kept), and frame 4 follows from it: we track two hands, so palm
//!   detection is skipped, the fading track fails (0.197) and the hand is lost one frame later
//!   than in MediaPipe, which re-detected it by palm detection. So in free-running video mode
//!   a different hand count is accepted only where it is explained: on the first frame of a
//!   divergence the disputed hand's presence flag lies within `FLAG_MARGIN` of the threshold,
//!   and on the one frame after it, the palm detector decision differs because the previous
//!   counts did. Anything else fails, as does any handedness flip where MediaPipe's score is not
//!   within 0.05 of the 0.5 boundary, and any distance over 1 % of the diagonal.
//!
//! Needs models/ (scripts/fetch-models.sh); fails with a message saying so when it is missing.

use mimic_vision::testing as support;

use mimic_common::landmarks_jsonl::{read_records, HandRecord, LandmarkRecord};
use mimic_hands::pipeline::roi_from_landmarks;
use mimic_hands::{HandEstimator, HandResult, HandsConfig, ImageView, RunMode};

/// Free-running video mode: below this MediaPipe handedness score a label flip is the tracking
/// divergence at a decision boundary (an edge-on hand), reported, not failed.
const AMBIGUOUS_HANDEDNESS_SCORE: f32 = 0.55;

/// Free-running video mode: a count difference starts only where the disputed hand's presence
/// flag is this close to `min_tracking_confidence` (twice the 0.058 seen on frame 3, where the
/// ROIs differ by 0.13 px).
const FLAG_MARGIN: f32 = 0.1;

fn estimator(mode: RunMode) -> HandEstimator {
    HandEstimator::new(&HandsConfig { mode, ..HandsConfig::default() }).unwrap_or_else(|e| {
        panic!("cannot load the hand models ({e}). These tests need models/ and the ONNX Runtime library: run scripts/fetch-models.sh first")
    })
}

#[derive(Default)]
struct Stats {
    hands_compared: usize,
    worst: (f64, String),
    failures: Vec<String>,
    /// Reported, accepted differences (free-running video mode only).
    explained: Vec<String>,
}

impl Stats {
    fn report(&self, what: &str) {
        eprintln!(
            "{what}: {} hands compared, worst mean distance {:.4}% of diagonal ({})",
            self.hands_compared,
            self.worst.0 * 100.0,
            self.worst.1
        );
        eprintln!("{what}: explained differences: {:?}", self.explained);
        assert!(
            self.failures.is_empty(),
            "{what}: {} differences from MediaPipe:\n{}",
            self.failures.len(),
            self.failures.join("\n")
        );
    }
}

/// Same-count frame: handedness and mean landmark distance of each hand, in MediaPipe's order.
fn compare_hands(
    source: &str,
    ours: &[HandResult],
    theirs: &[HandRecord],
    (w, h): (u32, u32),
    max_fraction_of_diagonal: f64,
    allow_ambiguous_handedness: bool,
    stats: &mut Stats,
) {
    let diag = ((w as f64).powi(2) + (h as f64).powi(2)).sqrt();
    for (k, (a, b)) in ours.iter().zip(theirs).enumerate() {
        stats.hands_compared += 1;
        if a.handedness().label() != b.handedness.label {
            let what = format!(
                "{source} hand {k}: handedness {} ({:.3}) vs MediaPipe {} ({:.3})",
                a.handedness().label(),
                a.decoded.handedness_score(),
                b.handedness.label,
                b.handedness.score
            );
            if allow_ambiguous_handedness && b.handedness.score < AMBIGUOUS_HANDEDNESS_SCORE {
                stats.explained.push(what);
            } else {
                stats.failures.push(what);
            }
        }
        let d: f64 = a
            .decoded
            .landmarks
            .iter()
            .zip(&b.landmarks)
            .map(|(p, q)| (((p[0] - q[0]) * w as f32) as f64).hypot(((p[1] - q[1]) * h as f32) as f64))
            .sum::<f64>()
            / 21.0;
        if d / diag > stats.worst.0 {
            stats.worst = (d / diag, format!("{source} hand {k}"));
        }
        if d / diag > max_fraction_of_diagonal {
            stats
                .failures
                .push(format!("{source} hand {k}: mean distance {d:.2} px ({:.3}% of diagonal)", 100.0 * d / diag));
        }
    }
}

fn count_failure(rec: &LandmarkRecord, ours: usize) -> String {
    format!("{}: MediaPipe found {} hands, we found {ours}", rec.source, rec.hands.len())
}

fn landmarks_array(hand: &HandRecord) -> [[f32; 3]; 21] {
    let mut out = [[0.0f32; 3]; 21];
    for (o, l) in out.iter_mut().zip(&hand.landmarks) {
        o.copy_from_slice(&l[..3]);
    }
    out
}

#[test]
fn static_mode_matches_mediapipe_on_dev_images() {
    let dir = mimic_common::config::shared_dir().join("data/dev");
    let mut est = estimator(RunMode::Static);
    let mut stats = Stats::default();
    for rec in &read_records(&dir.join("mediapipe_reference.jsonl")).unwrap() {
        let (px, w, h) = support::load_rgb(&dir.join(&rec.source));
        let ours = est.process_all(ImageView::packed(&px, w, h).unwrap()).unwrap();
        if ours.len() != rec.hands.len() {
            stats.failures.push(count_failure(rec, ours.len()));
            continue;
        }
        compare_hands(&rec.source, &ours, &rec.hands, (w, h), 0.005, false, &mut stats);
    }
    stats.report("static, dev images");
}

#[test]
fn video_mode_matches_mediapipe_frame_by_frame() {
    let dir = mimic_common::config::shared_dir().join("data/dev-sequence");
    let recs = read_records(&dir.join("mediapipe_reference_video.jsonl")).unwrap();
    let mut est = estimator(RunMode::Video);
    let mut stats = Stats::default();
    let mut palm_runs = 0;
    for (i, rec) in recs.iter().enumerate() {
        let (px, w, h) = support::load_rgb(&dir.join(&rec.source));
        // MediaPipe's tracked ROIs for this frame: one per hand it output on the previous frame.
        let mp_tracked: Vec<_> = recs[..i]
            .last()
            .map_or(Vec::new(), |p| p.hands.iter().map(|hd| roi_from_landmarks(&landmarks_array(hd), w, h)).collect());
        est.set_tracked_rois(&mp_tracked);
        let ours = est.process_all(ImageView::packed(&px, w, h).unwrap()).unwrap();
        palm_runs += est.last_timing().palm_detector_ran as usize;
        if ours.len() != rec.hands.len() {
            stats.failures.push(count_failure(rec, ours.len()));
            continue;
        }
        compare_hands(&rec.source, &ours, &rec.hands, (w, h), 0.01, false, &mut stats);
    }
    eprintln!("palm detection ran on {palm_runs} of {} frames", recs.len());
    // The sequence exercises both paths: tracking alone and palm detection + association.
    assert!(palm_runs > 0 && palm_runs < recs.len(), "{palm_runs} palm detector runs");
    stats.report("video, re-synchronised on MediaPipe's ROIs");
}

#[test]
fn video_mode_free_running_tracks_like_mediapipe() {
    let dir = mimic_common::config::shared_dir().join("data/dev-sequence");
    let recs = read_records(&dir.join("mediapipe_reference_video.jsonl")).unwrap();
    let mut est = estimator(RunMode::Video);
    let threshold = est.config().min_tracking_confidence;
    let max_hands = est.config().max_num_hands;
    let mut stats = Stats::default();
    // (ours, MediaPipe's) hand count of the previous frame, and whether it was the first frame
    // of a divergence (a knock-on frame is accepted once per divergence: palm detection reruns
    // on the next frame on the side that tracks fewer hands).
    let mut previous: Option<(usize, usize)> = None;
    let mut previous_started_divergence = false;
    for rec in &recs {
        let (px, w, h) = support::load_rgb(&dir.join(&rec.source));
        let ours = est.process_all(ImageView::packed(&px, w, h).unwrap()).unwrap();
        let (n_ours, n_mp) = (ours.len(), rec.hands.len());
        let mut started_divergence = false;
        if n_ours == n_mp {
            compare_hands(&rec.source, &ours, &rec.hands, (w, h), 0.01, true, &mut stats);
        } else {
            let flags = est.last_roi_flags();
            let near = |f: f32| (f - threshold).abs() <= FLAG_MARGIN;
            let previous_matched = previous.is_none_or(|(a, b)| a == b);
            // First frame of a divergence: a kept (or dropped) hand right at the threshold.
            let at_threshold = previous_matched
                && if n_ours > n_mp {
                    flags.iter().any(|&(_, f)| f > threshold && near(f))
                } else {
                    flags.iter().any(|&(_, f)| f <= threshold && near(f))
                };
            // The frame after: the previous counts differed across max_num_hands, so the palm
            // detector ran on one side only (it runs while fewer than max_num_hands are tracked).
            let knock_on = previous_started_divergence
                && previous.is_some_and(|(a, b)| {
                    (a < max_hands) != (b < max_hands) && (a < max_hands) == est.last_timing().palm_detector_ran
                });
            let flags_text: Vec<String> = flags.iter().map(|(_, f)| format!("{f:.3}")).collect();
            let what = format!("{} (presence flags {})", count_failure(rec, n_ours), flags_text.join(", "));
            if at_threshold {
                started_divergence = true;
                stats.explained.push(format!("{what}: a presence flag within {FLAG_MARGIN} of the threshold"));
            } else if knock_on {
                stats.explained.push(format!("{what}: the palm detector ran on one side only"));
            } else {
                stats.failures.push(what);
            }
        }
        previous = Some((n_ours, n_mp));
        previous_started_divergence = started_divergence;
    }
    stats.report("video, free-running");
}

#[test]
fn static_mode_matches_mediapipe_on_golden_hand() {
    let mp = support::pipeline_json();
    let (px, w, h) = support::load_rgb(&support::golden_dir().join("images/synth_hand_480.png"));
    let hands = estimator(RunMode::Static).process_all(ImageView::packed(&px, w, h).unwrap()).unwrap();
    assert_eq!(hands.len(), 1);
    assert_eq!(hands[0].handedness().label(), mp["hands"]["handedness"][0][0][0].as_str().unwrap());
    let lms = mp["hands"]["landmarks_xyz"][0].as_array().unwrap();
    let d: f32 = hands[0]
        .decoded
        .landmarks
        .iter()
        .zip(lms)
        .map(|(p, q)| ((p[0] - support::f(&q[0])) * w as f32).hypot((p[1] - support::f(&q[1])) * h as f32))
        .sum::<f32>()
        / 21.0;
    eprintln!("golden hand: mean distance {d:.3} px");
    assert!(d / (w as f32).hypot(h as f32) <= 0.005, "{d} px");
}
