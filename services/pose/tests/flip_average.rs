//! The flip average (`flip_average`, the landmark model also on the mirror image of its crop)
//! with the real models on development images: it makes the stage mirror-equivariant (the pose
//! of a mirrored image is the mirror of the pose, up to the crops' resampling) where one pass is
//! not, and stays close to the one-pass pose. Needs models/ (scripts/fetch-models.sh).

use mimic_vision::testing as support;

use mimic_pose::pipeline::PoseLandmarkResult;
use mimic_pose::{ImageView, PoseConfig, PoseEstimator, RunMode};
use mimic_vision::image_ops::{FlipAverage, NormRect};

const IMAGES: [&str; 4] = ["f168_p01_v30.jpg", "m183_p05_v45.jpg", "f168_p09_v45.jpg", "m183_p06_v00.jpg"];
const MIRROR_PAIRS: [(usize, usize); 16] = mimic_pose::pipeline::MIRROR_PAIRS;

fn estimator(flip_average: FlipAverage) -> PoseEstimator {
    let cfg = PoseConfig { mode: RunMode::Static, flip_average, ..PoseConfig::default() };
    PoseEstimator::new(&cfg).unwrap_or_else(|e| {
        panic!("cannot load the pose models ({e}). These tests need models/ and the ONNX Runtime library: run scripts/fetch-models.sh first")
    })
}

fn mirrored(px: &[u8], w: u32, h: u32) -> Vec<u8> {
    let row = w as usize * 3;
    let mut out = Vec::with_capacity(px.len());
    for r in px.chunks_exact(row).take(h as usize) {
        for p in r.chunks_exact(3).rev() {
            out.extend_from_slice(p);
        }
    }
    out
}

/// The mirror image's landmarks mapped back: x -> 1 - x (world: -x), left and right swapped.
fn unmirror(p: &PoseLandmarkResult) -> PoseLandmarkResult {
    let mut out = p.clone();
    for l in out.landmarks.iter_mut() {
        l.x = 1.0 - l.x;
    }
    for l in out.world.iter_mut() {
        l.x = -l.x;
    }
    for &(a, b) in &MIRROR_PAIRS {
        out.landmarks.swap(a, b);
        out.world.swap(a, b);
    }
    out
}

/// Mean image distance (pixels) and mean world distance (metres) of the 33 body landmarks.
fn distance(a: &PoseLandmarkResult, b: &PoseLandmarkResult, w: f32, h: f32) -> (f64, f64) {
    let n = a.world.len();
    let image: f64 = a.landmarks[..n]
        .iter()
        .zip(&b.landmarks[..n])
        .map(|(p, q)| (((p.x - q.x) * w) as f64).hypot(((p.y - q.y) * h) as f64))
        .sum();
    let world: f64 = a
        .world
        .iter()
        .zip(&b.world)
        .map(|(p, q)| (((p.x - q.x).powi(2) + (p.y - q.y).powi(2) + (p.z - q.z).powi(2)) as f64).sqrt())
        .sum();
    (image / n as f64, world / n as f64)
}

#[test]
fn flip_average_is_mirror_equivariant_and_stays_near_the_one_pass_pose() {
    let dir = mimic_common::config::shared_dir().join("data/dev/images");
    let (mut one, mut both) = (estimator(FlipAverage::Off), estimator(FlipAverage::Static));
    let (mut asym_one, mut asym_both) = ((0.0, 0.0), (0.0, 0.0));
    for name in IMAGES {
        let (px, w, h) = support::load_rgb(&dir.join(name));
        let flipped = mirrored(&px, w, h);
        let (img, img_m) = (ImageView::packed(&px, w, h).unwrap(), ImageView::packed(&flipped, w, h).unwrap());
        // One ROI and its mirror image, so that the crops are mirror images of each other.
        let (roi, _) = one.detect(img).unwrap().expect("a person");
        let roi_m = NormRect { x_center: 1.0 - roi.x_center, rotation: -roi.rotation, ..roi };
        let run = |e: &mut PoseEstimator, image, r: &NormRect| e.landmarks_for_roi(image, r).unwrap().expect("a pose");
        let (p1, p1m) = (run(&mut one, img, &roi), run(&mut one, img_m, &roi_m));
        let (p2, p2m) = (run(&mut both, img, &roi), run(&mut both, img_m, &roi_m));
        let (wf, hf) = (w as f32, h as f32);
        let (a1, a2) = (distance(&p1, &unmirror(&p1m), wf, hf), distance(&p2, &unmirror(&p2m), wf, hf));
        let d = distance(&p1, &p2, wf, hf);
        println!(
            "{name}: asymmetry one pass {:.2} px {:.4} m, flip average {:.3} px {:.5} m; moved {:.2} px",
            a1.0, a1.1, a2.0, a2.1, d.0
        );
        asym_one = (asym_one.0 + a1.0, asym_one.1 + a1.1);
        asym_both = (asym_both.0 + a2.0, asym_both.1 + a2.1);
        // The mirrored pass ran (the model is not mirror-symmetric), and the mean of two views of
        // the same person lies within a few pixels of either.
        assert!(d.0 > 0.1 && d.0 < 15.0, "{name}: the flip average moved the pose by {:.2} px on average", d.0);
    }
    // Mirror-equivariant up to the crops' resampling: the mirrored image's crop is not bit for bit
    // the mirror of the crop (bilinear samples of a rotated ROI), and sub-pixel crop shifts alone
    // move the model's landmarks by a few pixels. Measured: 0.4x the one pass's image asymmetry,
    // 0.2x its world asymmetry.
    assert!(asym_both.0 < 0.6 * asym_one.0, "image asymmetry {asym_both:?} vs one pass {asym_one:?}");
    assert!(asym_both.1 < 0.4 * asym_one.1, "world asymmetry {asym_both:?} vs one pass {asym_one:?}");
}

#[test]
fn flip_average_static_leaves_video_mode_as_mediapipe() {
    let dir = mimic_common::config::shared_dir().join("data/dev/images");
    let (px, w, h) = support::load_rgb(&dir.join(IMAGES[0]));
    let img = ImageView::packed(&px, w, h).unwrap();
    let video = |flip_average| {
        let cfg = PoseConfig { mode: RunMode::Video, flip_average, ..PoseConfig::default() };
        PoseEstimator::new(&cfg).unwrap().process(img, 33_333_000).unwrap()
    };
    assert_eq!(video(FlipAverage::Static), video(FlipAverage::Off));
    assert_ne!(video(FlipAverage::Always), video(FlipAverage::Off));
}
