//! Runs the configured hand landmark model on raw f32 crops (224x224x3 NHWC, little-endian, as
//! written by `dump_crop` or MediaPipe's ImageToTensor) and prints flag, handedness and the 63
//! raw landmark values, one line per file: separates model numerics from crop differences.
//!
//! cargo run -p mimic-hands --example run_landmark_model -- CROP.f32...

use mimic_vision::{Model, ModelCatalog, RuntimeOptions};

fn main() -> anyhow::Result<()> {
    let catalog = ModelCatalog::load_default()?;
    let mut model = Model::load(&catalog.path("hand_landmark_full")?, &RuntimeOptions::default())?;
    for path in std::env::args().skip(1) {
        let bytes = std::fs::read(&path)?;
        let crop: Vec<f32> = bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        let out = model.run(&[&crop])?;
        let lms: Vec<String> = out[0].iter().map(|v| format!("{v:.6}")).collect();
        println!("{} {} {}", out[1][0], out[2][0], lms.join(" "));
    }
    Ok(())
}
