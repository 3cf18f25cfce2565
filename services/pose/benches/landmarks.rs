//! Per-frame latency of the pose stage alone on 1280x720 frames (the 66 development images and
//! the 49-frame dev sequence), static and video mode: median, p95 and min of wall-clock time and
//! of process CPU time (what one core spends; robust against a busy machine), with the split
//! into person detection and landmarks and how often the detector ran; first the hot-path image
//! operations alone. Inference runs on the calling thread (intra_threads = 1). MediaPipe on the
//! same frames, same format: `benches/mediapipe_bench.py --stage pose`. Both on one core, side by
//! side, alternating passes (the hands stage: `services/hands/benches/hands.rs`):
//!   sh services/pose/benches/run.sh            (pose and hands; `run.sh pose` for pose alone)
//! Prints figures; nothing is asserted (timings are not tests).

use mimic_pose::{PoseConfig, PoseEstimator, RunMode};
use mimic_vision::image_ops::{crop_to_tensor, letterbox, NormRect, RgbImage};
use mimic_vision::testing::{load_frame_sets, repeats, stats, timed};

/// The hot-path image operations alone, on a 1280x720 frame.
fn image_ops(img: &RgbImage) {
    let roi = NormRect { x_center: 0.5, y_center: 0.6, width: 0.9, height: 1.6, rotation: 0.2 };
    let mut det = vec![0.0; mimic_pose::pipeline::DETECTOR_INPUT.len()];
    let mut crop = vec![0.0; mimic_pose::pipeline::LANDMARK_INPUT.len()];
    let (mut lb, mut cr) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        lb.push(timed(|| letterbox(img.view(), &mimic_pose::pipeline::DETECTOR_INPUT, &mut det).unwrap()).2);
        cr.push(
            timed(|| crop_to_tensor(img.view(), Some(&roi), &mimic_pose::pipeline::LANDMARK_INPUT, &mut crop).unwrap())
                .2,
        );
    }
    println!(
        "image ops on 1280x720 (cpu ms): letterbox -> 224x224 {}, rotated crop -> 256x256 {}",
        stats(&lb),
        stats(&cr)
    );
}

fn main() {
    let frames = load_frame_sets();
    let repeats = repeats("POSE_BENCH_REPEATS");
    image_ops(&frames.seq[0]);
    let cases = [
        ("dev images (66), static", &frames.dev, RunMode::Static),
        ("dev sequence (49), static", &frames.seq, RunMode::Static),
        ("dev sequence (49), video", &frames.seq, RunMode::Video),
    ];
    for (name, frames, mode) in cases {
        let mut pose = PoseEstimator::new(&PoseConfig { mode, intra_threads: 1, ..PoseConfig::default() })
            .expect("pose models (run scripts/fetch-models.sh)");
        // Warm-up frame (first-run set-up of both sessions).
        pose.process(frames[0].view(), 1).unwrap();
        let (mut wall, mut cpu, mut det, mut lms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut detector_runs = 0usize;
        for _ in 0..repeats {
            pose.reset(); // each pass is a fresh track
            for (k, f) in frames.iter().enumerate() {
                // The legacy API's 30 fps clock (drives the video-mode filters).
                let (_, w, c) = timed(|| pose.process(f.view(), (k as u64 + 1) * 33_333_000).unwrap());
                wall.push(w);
                cpu.push(c);
                let t = pose.last_timing();
                det.push(t.detection_ms);
                lms.push(t.landmarks_ms);
                detector_runs += t.detector_ran as usize;
            }
        }
        let n = wall.len() as f64;
        println!(
            "{name:<27} pose wall {} cpu {} (ms) | detection {:.2} + landmarks {:.2} ms mean wall, detector ran {:.0}%",
            stats(&wall),
            stats(&cpu),
            det.iter().sum::<f64>() / n,
            lms.iter().sum::<f64>() / n,
            100.0 * detector_runs as f64 / n,
        );
    }
}
