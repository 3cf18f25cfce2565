//! Helpers shared by the pose bench (`benches/landmarks.rs`) and the hands bench
//! (`services/hands/benches/hands.rs`, which includes this file by path): the frame sets, process
//! CPU time, quantiles. A directory module so that cargo does not take it for a bench target.

use std::path::{Path, PathBuf};

use mimic_vision::image_ops::{decode_image_file, RgbImage};

/// The `.jpg` files of `dir`, sorted by name (frame order for the sequence).
pub fn sorted_jpgs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    v.sort();
    v
}

/// The 1280x720 frame sets both benches (and `mediapipe_bench.py`) run: the 66 development
/// images and the 49-frame dev sequence, decoded once.
pub struct FrameSets {
    pub dev: Vec<RgbImage>,
    pub seq: Vec<RgbImage>,
}

pub fn load_frame_sets() -> FrameSets {
    let shared = mimic_common::config::shared_dir();
    let load = |dir: &str| -> Vec<RgbImage> {
        sorted_jpgs(&shared.join(dir)).iter().map(|p| decode_image_file(p).unwrap()).collect()
    };
    FrameSets { dev: load("data/dev/images"), seq: load("data/dev-sequence") }
}

/// Repeats of each frame set (more samples for the quantiles on a noisy machine): `$var`, else 3.
pub fn repeats(var: &str) -> usize {
    std::env::var(var).ok().and_then(|s| s.parse().ok()).unwrap_or(3)
}

/// Process CPU time in ms.
pub fn cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass and nothing else.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// Wall and CPU time of one call, in ms.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (w0, c0) = (std::time::Instant::now(), cpu_ms());
    let r = f();
    let cpu = cpu_ms() - c0;
    (r, w0.elapsed().as_secs_f64() * 1e3, cpu)
}

/// "median .. p95 .. min .." of `v` (nearest-rank quantiles, the same as mediapipe_bench.py).
pub fn stats(v: &[f64]) -> String {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    format!("median {:6.2} p95 {:6.2} min {:6.2}", q(0.5), q(0.95), s[0])
}
