//! Test helpers: golden tensors (.npy), images, MediaPipe's pipeline record.
#![allow(dead_code)]

use std::path::PathBuf;

pub fn golden_dir() -> PathBuf {
    mimic_common::config::shared_dir().join("golden/models")
}

/// A float32 .npy file: (shape, values).
pub fn npy(rel: &str) -> (Vec<u64>, Vec<f32>) {
    let path = golden_dir().join(rel);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let f = npyz::NpyFile::new(&bytes[..]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let shape = f.shape().to_vec();
    (shape, f.into_vec::<f32>().unwrap())
}

pub fn pipeline_json() -> serde_json::Value {
    let path = golden_dir().join("mediapipe_pipeline.json");
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// RGB8 pixels, width, height of an image file (JPEG decoded like OpenCV).
pub fn load_rgb(path: &std::path::Path) -> (Vec<u8>, u32, u32) {
    let img = mimic_vision::image_ops::decode_image_file(path).unwrap_or_else(|e| panic!("{e}"));
    (img.data, img.width, img.height)
}

pub fn f(v: &serde_json::Value) -> f32 {
    v.as_f64().expect("number") as f32
}

/// A MediaPipe NormalizedRect as the goldens write it (`x_center`, `y_center`, `width`, `height`,
/// `rotation`).
pub fn rect(v: &serde_json::Value) -> mimic_vision::image_ops::NormRect {
    mimic_vision::image_ops::NormRect {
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
