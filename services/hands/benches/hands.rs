//! Per-frame latency of the hands stage alone on 1280x720 frames (the 66 development images and
//! the 49-frame dev sequence), static and video mode: median, p95 and min of wall-clock time and
//! of process CPU time (what one core spends; robust against a busy machine), with the split
//! into palm detection and landmarks and how often palm detection ran. Inference runs on the
//! calling thread (intra_threads = 1). MediaPipe on the same frames, same format:
//! `services/pose/benches/mediapipe_bench.py --stage hands`. Both on one core, side by side,
//! alternating passes:
//!   sh services/hands/benches/run.sh           (= services/pose/benches/run.sh hands)
//! Prints figures; nothing is asserted (timings are not tests).

use mimic_hands::config::LandmarkWorkers;
use mimic_hands::{HandEstimator, HandsConfig, RunMode};
use mimic_vision::testing::{load_frame_sets, repeats, stats, timed};

fn main() {
    let frames = load_frame_sets();
    let repeats = repeats("HANDS_BENCH_REPEATS");
    let cases = [
        ("dev images (66), static", &frames.dev, RunMode::Static),
        ("dev sequence (49), static", &frames.seq, RunMode::Static),
        ("dev sequence (49), video", &frames.seq, RunMode::Video),
    ];
    for (name, frames, mode) in cases {
        let mut hands = HandEstimator::new(&HandsConfig {
            mode,
            intra_threads: 1,
            landmark_workers: LandmarkWorkers::Fixed(1),
            ..HandsConfig::default()
        })
        .expect("hand models (run scripts/fetch-models.sh)");
        // Warm-up frame (first-run set-up of the sessions).
        hands.process_all(frames[0].view()).unwrap();
        let (mut wall, mut cpu, mut palm, mut lms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut palm_runs, mut rois) = (0usize, 0usize);
        for _ in 0..repeats {
            hands.reset(); // each pass is a fresh track
            for f in frames.iter() {
                let (_, w, c) = timed(|| hands.process_all(f.view()).unwrap());
                wall.push(w);
                cpu.push(c);
                let t = hands.last_timing();
                palm.push(t.palm_ms);
                lms.push(t.landmarks_ms);
                palm_runs += t.palm_detector_ran as usize;
                rois += t.rois;
            }
        }
        let n = wall.len() as f64;
        println!(
            "{name:<27} hands wall {} cpu {} (ms) | palm {:.2} + landmarks {:.2} ms mean wall, palm ran {:.0}%, {:.2} ROIs/frame",
            stats(&wall),
            stats(&cpu),
            palm.iter().sum::<f64>() / n,
            lms.iter().sum::<f64>() / n,
            100.0 * palm_runs as f64 / n,
            rois as f64 / n
        );
    }
}
