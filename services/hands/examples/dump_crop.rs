//! Writes our 224x224 hand crop (f32 NHWC, raw little-endian) of an image for a ROI, to compare
//! bit for bit with MediaPipe's ImageToTensor output.
//!
//! cargo run -p mimic-hands --example dump_crop -- IMAGE X_CENTER Y_CENTER WIDTH HEIGHT ROTATION OUT.f32

use mimic_hands::pipeline::LANDMARK_INPUT;
use mimic_vision::image_ops::{crop_to_tensor, decode_image_file, NormRect};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(a.len() == 8, "usage: IMAGE X_CENTER Y_CENTER WIDTH HEIGHT ROTATION OUT.f32");
    let v: Vec<f32> = a[2..7].iter().map(|s| s.parse()).collect::<Result<_, _>>()?;
    let roi = NormRect { x_center: v[0], y_center: v[1], width: v[2], height: v[3], rotation: v[4] };
    let img = decode_image_file(std::path::Path::new(&a[1]))?;
    let mut out = vec![0.0f32; LANDMARK_INPUT.len()];
    crop_to_tensor(img.view(), Some(&roi), &LANDMARK_INPUT, &mut out)?;
    std::fs::write(&a[7], out.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>())?;
    Ok(())
}
