//! Traces video-mode tracking decisions against MediaPipe's: per frame, our ROIs and every
//! presence flag (rejected ones included), then our landmark model fed MediaPipe's own ROIs
//! (from `mediapipe_reference.py --video-mode --debug`). Separates "our ROI differs" from "our
//! crop/model differs on the same ROI".
//!
//! cargo run -p mimic-hands --example trace_video -- MP_DEBUG.jsonl [FRAME_DIR]
//! (FRAME_DIR: default the shared dev sequence, `../shared/data/dev-sequence`)

use mimic_hands::pipeline::{associate, roi_from_landmarks, ASSOCIATION_IOU_THRESHOLD};
use mimic_hands::{HandEstimator, HandsConfig, ImageView, RunMode};
use mimic_vision::image_ops::{decode_image_file, NormRect};

fn rect(v: &serde_json::Value) -> NormRect {
    let f = |k: &str| v[k].as_f64().unwrap() as f32;
    NormRect {
        x_center: f("x_center"),
        y_center: f("y_center"),
        width: f("width"),
        height: f("height"),
        rotation: f("rotation"),
    }
}

fn rects(v: &serde_json::Value) -> Vec<NormRect> {
    v.as_array().map(|a| a.iter().map(rect).collect()).unwrap_or_default()
}

fn show(r: &NormRect, w: u32, h: u32) -> String {
    format!(
        "c=({:.2},{:.2})px side={:.2}px rot={:.4}",
        r.x_center * w as f32,
        r.y_center * h as f32,
        r.width * w as f32,
        r.rotation
    )
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mp_path = args.get(1).expect("MP_DEBUG.jsonl");
    let dir = args
        .get(2)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| mimic_common::config::shared_dir().join("data/dev-sequence"));
    let recs: Vec<serde_json::Value> =
        std::fs::read_to_string(mp_path)?.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let cfg = HandsConfig { mode: RunMode::Video, ..HandsConfig::default() };
    let mut est = HandEstimator::new(&cfg)?;
    let mut tracked: Vec<NormRect> = Vec::new();
    let mut mp_prev: Vec<NormRect> = Vec::new();
    for rec in &recs {
        let img = decode_image_file(&dir.join(rec["source"].as_str().unwrap()))?;
        let view = ImageView::packed(&img.data, img.width, img.height)?;
        let (w, h) = (img.width, img.height);
        let frame = rec["frame"].as_u64().unwrap();
        // Ours, as process_all does it, but keeping every flag.
        let palms = if tracked.len() < cfg.max_num_hands { Some(est.detect_palms(view)?) } else { None };
        let rois = associate(&[palms.as_deref().unwrap_or(&[]), &tracked], ASSOCIATION_IOU_THRESHOLD);
        let mut next = Vec::new();
        println!("frame {frame}: ours palm_ran={} rois={}", palms.is_some(), rois.len());
        for r in &rois {
            let d = est.landmarks_in_roi(view, r)?;
            println!("   ours roi {}  flag={:.4} hand={:.4} {:?}", show(r, w, h), d.flag, d.handedness_raw, r);
            if d.flag > cfg.min_tracking_confidence {
                next.push(roi_from_landmarks(&d.landmarks, w, h));
            }
        }
        tracked = next;
        // MediaPipe's ROIs through our crop and model.
        let dbg = &rec["debug"];
        let mp_palms = rects(&dbg["hand_rois_from_palm"]);
        let mp_rois = associate(&[&mp_palms, &mp_prev], ASSOCIATION_IOU_THRESHOLD);
        println!(
            "   mp  palm_ran={} hands={} rois={}",
            !dbg["palm_detections"].as_array().map(|a| a.is_empty()).unwrap_or(true),
            rec["hands"].as_array().unwrap().len(),
            mp_rois.len()
        );
        let mp_hands = rec["hands"].as_array().unwrap();
        let mp_next = rects(&dbg["hand_rois_from_landmarks"]);
        let mut passed = 0;
        for r in &mp_rois {
            let d = est.landmarks_in_roi(view, r)?;
            print!("   mp  roi {}  our flag on it={:.4} hand={:.4}", show(r, w, h), d.flag, d.handedness_raw);
            if d.flag > cfg.min_tracking_confidence && passed < mp_hands.len() {
                // Our landmarks on MediaPipe's ROI vs MediaPipe's landmarks, and our
                // landmarks -> ROI on MediaPipe's landmarks vs MediaPipe's next ROI.
                let mp_lms: Vec<[f32; 3]> = mp_hands[passed]["landmarks"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| {
                        let a = p.as_array().unwrap();
                        [a[0].as_f64().unwrap() as f32, a[1].as_f64().unwrap() as f32, a[2].as_f64().unwrap() as f32]
                    })
                    .collect();
                let worst_px = d
                    .landmarks
                    .iter()
                    .zip(&mp_lms)
                    .map(|(p, q)| ((p[0] - q[0]) * w as f32).hypot((p[1] - q[1]) * h as f32))
                    .fold(0.0f32, f32::max);
                let arr: [[f32; 3]; 21] = mp_lms.clone().try_into().unwrap();
                let ours_from_mp = roi_from_landmarks(&arr, w, h);
                let ours_next = roi_from_landmarks(&d.landmarks, w, h);
                let m = &mp_next[passed];
                println!(
                    "\n       landmarks vs mp: worst {worst_px:.3}px | roi(mp lms)-mp roi: c=({:+.4},{:+.4})px side {:+.4}px rot {:+.6} | roi(our lms)-mp roi: c=({:+.3},{:+.3}) side {:+.3} rot {:+.5}",
                    (ours_from_mp.x_center - m.x_center) * w as f32,
                    (ours_from_mp.y_center - m.y_center) * h as f32,
                    (ours_from_mp.width - m.width) * w as f32,
                    ours_from_mp.rotation - m.rotation,
                    (ours_next.x_center - m.x_center) * w as f32,
                    (ours_next.y_center - m.y_center) * h as f32,
                    (ours_next.width - m.width) * w as f32,
                    ours_next.rotation - m.rotation,
                );
                passed += 1;
            } else {
                println!();
            }
        }
        // Our free-running ROIs vs MediaPipe's, hand by hand where both track the same count.
        if tracked.len() == mp_next.len() {
            for (k, (a, b)) in tracked.iter().zip(&mp_next).enumerate() {
                println!(
                    "   next roi {k}: ours - mp: c=({:+.5},{:+.5})px side {:+.5}px rot {:+.7}",
                    (a.x_center - b.x_center) * w as f32,
                    (a.y_center - b.y_center) * h as f32,
                    (a.width - b.width) * w as f32,
                    a.rotation - b.rotation
                );
            }
        }
        mp_prev = mp_next;
    }
    Ok(())
}
