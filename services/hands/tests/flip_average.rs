//! The flip average (`flip_average`, the hand landmark model also on the mirror image of each
//! crop) with the real models on development images: the hands of a mirrored image become the
//! mirror of the hands (up to the crops' resampling) where one pass is not, the handedness
//! stays the hand's, and the landmarks stay near the one-pass ones. Needs models/
//! (scripts/fetch-models.sh).

use mimic_vision::testing as support;

use mimic_hands::pipeline::HandLandmarkResult;
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};
use mimic_vision::image_ops::{FlipAverage, NormRect};

const IMAGES: [&str; 3] = ["f168_p03_v00.jpg", "m183_p07_v30.jpg", "f168_p09_v45.jpg"];

fn estimator(flip_average: FlipAverage) -> HandEstimator {
    HandEstimator::new(&HandsConfig { mode: RunMode::Static, flip_average, ..HandsConfig::default() })
        .unwrap_or_else(|e| panic!("cannot load the hand models ({e}): run scripts/fetch-models.sh first"))
}

fn mirrored(px: &[u8], w: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity(px.len());
    for r in px.chunks_exact(w as usize * 3) {
        for p in r.chunks_exact(3).rev() {
            out.extend_from_slice(p);
        }
    }
    out
}

/// Mean image distance (pixels) and world distance (metres) of `a` and the mirror image of `b`
/// mapped back (`mirror`), or of `a` and `b` as they are.
fn distance(a: &HandLandmarkResult, b: &HandLandmarkResult, w: f32, h: f32, mirror: bool) -> (f64, f64) {
    let n = a.landmarks.len() as f64;
    let x = |v: f32, m: f32| if mirror { m - v } else { v };
    let image: f64 = a
        .landmarks
        .iter()
        .zip(&b.landmarks)
        .map(|(p, q)| (((p[0] - x(q[0], 1.0)) * w) as f64).hypot(((p[1] - q[1]) * h) as f64))
        .sum();
    let world: f64 = a
        .world
        .iter()
        .zip(&b.world)
        .map(|(p, q)| (((p[0] - x(q[0], 0.0)).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)) as f64).sqrt())
        .sum();
    (image / n, world / n)
}

#[test]
fn flip_average_is_mirror_equivariant_and_stays_near_the_one_pass_hand() {
    let dir = mimic_common::config::shared_dir().join("data/dev/images");
    let (mut one, mut both) = (estimator(FlipAverage::Off), estimator(FlipAverage::Static));
    let (mut asym_one, mut asym_both, mut rois) = ((0.0, 0.0), (0.0, 0.0), 0);
    for name in IMAGES {
        let (px, w, h) = support::load_rgb(&dir.join(name));
        let flipped = mirrored(&px, w);
        let (img, img_m) = (ImageView::packed(&px, w, h).unwrap(), ImageView::packed(&flipped, w, h).unwrap());
        for roi in one.detect_palms(img).unwrap() {
            let roi_m = NormRect { x_center: 1.0 - roi.x_center, rotation: -roi.rotation, ..roi };
            let (p1, p1m) = (one.landmarks_in_roi(img, &roi).unwrap(), one.landmarks_in_roi(img_m, &roi_m).unwrap());
            let (p2, p2m) = (both.landmarks_in_roi(img, &roi).unwrap(), both.landmarks_in_roi(img_m, &roi_m).unwrap());
            if p1.flag < 0.5 {
                continue;
            }
            let (wf, hf) = (w as f32, h as f32);
            let (a1, a2) = (distance(&p1, &p1m, wf, hf, true), distance(&p2, &p2m, wf, hf, true));
            let d = distance(&p1, &p2, wf, hf, false);
            println!(
                "{name}: asymmetry one pass {:.2} px {:.4} m, flip average {:.2} px {:.4} m; moved {:.2} px",
                a1.0, a1.1, a2.0, a2.1, d.0
            );
            asym_one = (asym_one.0 + a1.0, asym_one.1 + a1.1);
            asym_both = (asym_both.0 + a2.0, asym_both.1 + a2.1);
            rois += 1;
            assert!(d.0 > 0.05 && d.0 < 10.0, "{name}: the flip average moved the hand by {:.2} px", d.0);
            // Each image's hand keeps its handedness; the mirrored image's is the other.
            assert_eq!(p2.is_left(), p1.is_left(), "{name}");
            assert_ne!(p2m.is_left(), p2.is_left(), "{name}");
        }
    }
    assert!(rois >= 4, "only {rois} hands found");
    // The image landmarks' asymmetry is mostly the crops' resampling (a mirrored image's crop is
    // not bit for bit the mirror of the crop; measured 0.66x the one pass's); the world
    // landmarks', the model's own (measured 0.15x).
    assert!(asym_both.0 < 0.85 * asym_one.0, "image asymmetry {asym_both:?} vs one pass {asym_one:?}");
    assert!(asym_both.1 < 0.3 * asym_one.1, "world asymmetry {asym_both:?} vs one pass {asym_one:?}");
}
