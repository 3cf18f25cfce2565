//! Per-frame latency of the hands stage alone on 1280x720 frames (the 66 development images and
//! the 49-frame dev sequence), static and video mode: median, p95 and min of wall-clock time and
//! of process CPU time (what one core spends; robust against a busy machine), with the split
//! into palm detection and landmarks and how often palm detection ran. Inference runs on the
//! calling thread (intra_threads = 1). MediaPipe on the same frames, same format:
//! `benches/mediapipe_hands_bench.py`. Both on one core, side by side:
//!   sh services/hands/benches/run.sh
//! Prints figures; nothing is asserted (timings are not tests).

use std::path::PathBuf;

use mimic_hands::{HandEstimator, HandsConfig, RunMode};
use mimic_vision::image_ops::{decode_image_file, RgbImage};

fn sorted_jpgs(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    v.sort();
    v
}

/// Process CPU time in ms.
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass and nothing else.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

fn stats(v: &[f64]) -> String {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    format!("median {:6.2} p95 {:6.2} min {:6.2}", q(0.5), q(0.95), s[0])
}

fn main() {
    let shared = mimic_common::config::shared_dir();
    let load = |paths: Vec<PathBuf>| -> Vec<RgbImage> { paths.iter().map(|p| decode_image_file(p).unwrap()).collect() };
    let dev = load(sorted_jpgs(&shared.join("data/dev/images")));
    let seq = load(sorted_jpgs(&shared.join("data/dev-sequence")));
    // Repeats of each set: more samples for the quantiles on a noisy machine.
    let repeats: usize = std::env::var("HANDS_BENCH_REPEATS").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    let cases = [
        ("dev images (66), static", &dev, RunMode::Static),
        ("dev sequence (49), static", &seq, RunMode::Static),
        ("dev sequence (49), video", &seq, RunMode::Video),
    ];
    for (name, frames, mode) in cases {
        let mut hands = HandEstimator::new(&HandsConfig { mode, intra_threads: 1, ..HandsConfig::default() })
            .expect("hand models (run scripts/fetch-models.sh)");
        // Warm-up frame (first-run set-up of the sessions).
        hands.process_all(frames[0].view()).unwrap();
        let (mut wall, mut cpu, mut palm, mut lms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut palm_runs, mut rois) = (0usize, 0usize);
        for _ in 0..repeats {
            hands.reset(); // each pass is a fresh track
            for f in frames.iter() {
                let (w0, c0) = (std::time::Instant::now(), cpu_ms());
                hands.process_all(f.view()).unwrap();
                cpu.push(cpu_ms() - c0);
                wall.push(w0.elapsed().as_secs_f64() * 1e3);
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
