//! Helpers for the pose and hands crates' tests and benches (cargo feature `testing`, a
//! dev-dependency there): MediaPipe's golden tensors and pipeline record, images decoded like
//! OpenCV, uint8-level comparison of tensors, the frame sets the benches run, CPU time and
//! quantiles.

use std::path::{Path, PathBuf};

use crate::image_ops::{decode_image_file, NormRect, RgbImage};

/// `shared/golden/models`: MediaPipe's recorded tensors and pipeline record.
pub fn golden_dir() -> PathBuf {
    mimic_common::config::shared_dir().join("golden/models")
}

/// A float32 .npy file under [`golden_dir`]: (shape, values).
pub fn npy(rel: &str) -> (Vec<u64>, Vec<f32>) {
    let path = golden_dir().join(rel);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let f = npyz::NpyFile::new(&bytes[..]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let shape = f.shape().to_vec();
    (shape, f.into_vec::<f32>().unwrap())
}

/// MediaPipe's pipeline record (`mediapipe_pipeline.json`).
pub fn pipeline_json() -> serde_json::Value {
    let path = golden_dir().join("mediapipe_pipeline.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// RGB8 pixels, width, height of an image file (JPEG decoded like OpenCV).
pub fn load_rgb(path: &Path) -> (Vec<u8>, u32, u32) {
    let img = decode_image_file(path).unwrap_or_else(|e| panic!("{e}"));
    (img.data, img.width, img.height)
}

pub fn f(v: &serde_json::Value) -> f32 {
    v.as_f64().expect("number") as f32
}

/// A MediaPipe NormalizedRect as the goldens write it (`x_center`, `y_center`, `width`, `height`,
/// `rotation`).
pub fn rect(v: &serde_json::Value) -> NormRect {
    NormRect {
        x_center: f(&v["x_center"]),
        y_center: f(&v["y_center"]),
        width: f(&v["width"]),
        height: f(&v["height"]),
        rotation: f(&v["rotation"]),
    }
}

/// (max |diff| in uint8 levels, fraction of values that differ) of two tensors in a range.
pub fn level_diff(a: &[f32], b: &[f32], lo: f32, hi: f32) -> (f32, f64) {
    assert_eq!(a.len(), b.len());
    let step = (hi - lo) / 255.0;
    let mut worst = 0.0f32;
    let mut differing = 0usize;
    for (x, y) in a.iter().zip(b) {
        let d = (x - y).abs() / step;
        worst = worst.max(d);
        if d > 1e-3 {
            differing += 1;
        }
    }
    (worst, differing as f64 / a.len() as f64)
}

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

/// The 1280x720 frame sets the pose and hands benches (and `mediapipe_bench.py`) run: the 66
/// development images and the 49-frame dev sequence, decoded once.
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
