//! Where one frame's CPU goes in the pose and hands stages, as the pipeline runs them: video
//! mode over the bundled gesture (`samples/gesture`, 1280x720, looped like `mimic launch
//! --loop-count N`), thread CPU time of each step (crop/letterbox, model, the rest), how often
//! the detectors ran and how many hand ROIs a frame had. Also the JPEG decode of a frame (the
//! capture stage's work), and the crops alone. One thread, inference on it (intra_threads = 1,
//! as the services). Last, a proposal for the hands stage timed on its own: a frame's two hand
//! ROIs through the landmark model on two threads instead of one after the other.
//!   cargo run --release -p mimic-pose --example stage_profile [-- LOOPS]
//! Prints figures; nothing is asserted.

use std::path::PathBuf;

use mimic_hands::{HandEstimator, HandsConfig};
use mimic_pose::{PoseConfig, PoseEstimator};
use mimic_vision::image_ops::{crop_to_tensor, decode_image_file, letterbox, BorderMode, NormRect, TensorSpec};

/// Thread CPU time in ms (what this thread spent, robust against a busy machine).
fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass and nothing else.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

fn cpu<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let c0 = thread_cpu_ms();
    let r = f();
    (r, thread_cpu_ms() - c0)
}

fn summary(v: &[f64]) -> String {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    format!("mean {mean:6.2} p50 {:6.2} p95 {:6.2} min {:6.2}", q(0.5), q(0.95), s[0])
}

fn main() {
    let loops: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(6);
    let dir = mimic_common::config::repo_root().join("samples/gesture");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("samples/gesture")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    paths.sort();

    let mut decode = Vec::new();
    let frames: Vec<_> = paths
        .iter()
        .map(|p| {
            let (img, ms) = cpu(|| decode_image_file(p).unwrap());
            decode.push(ms);
            img
        })
        .collect();
    for p in &paths {
        decode.push(cpu(|| decode_image_file(p).unwrap()).1);
    }
    println!("frames {} x {} loops, {}x{}", frames.len(), loops, frames[0].width, frames[0].height);
    println!("capture: JPEG decode (read + libjpeg-turbo) {}", summary(&decode));

    // The crops alone, on a frame of the sequence, at the pipeline's tensor sizes.
    let img = frames[0].view();
    let roi = NormRect { x_center: 0.5, y_center: 0.55, width: 0.5, height: 0.9, rotation: 0.2 };
    for (name, size, lo, border, r) in [
        ("pose detector letterbox 224", 224, -1.0, BorderMode::Zero, None),
        ("palm detector letterbox 192", 192, 0.0, BorderMode::Zero, None),
        ("pose landmark crop 256", 256, 0.0, BorderMode::Replicate, Some(&roi)),
        ("hand landmark crop 224", 224, 0.0, BorderMode::Replicate, Some(&roi)),
    ] {
        let spec = TensorSpec { width: size, height: size, value_min: lo, value_max: 1.0, border };
        let mut out = vec![0.0f32; spec.len()];
        let v: Vec<f64> = (0..200)
            .map(|_| {
                cpu(|| match r {
                    None => letterbox(img, &spec, &mut out).map(|_| ()),
                    Some(r) => crop_to_tensor(img, Some(r), &spec, &mut out).map(|_| ()),
                })
                .1
            })
            .collect();
        println!("crop: {name:<28} {}", summary(&v));
    }

    let mut pose = PoseEstimator::new(&PoseConfig::default()).expect("pose models (scripts/fetch-models.sh)");
    let mut hands = HandEstimator::new(&HandsConfig::default()).expect("hand models");
    // Warm-up (first-run set-up of the sessions), then a fresh track like a started service.
    pose.process(frames[0].view(), 0).unwrap();
    hands.process_all(frames[0].view()).unwrap();
    pose.reset();
    hands.reset();
    let (mut pose_cpu, mut hands_cpu) = (Vec::new(), Vec::new());
    let (mut pose_det, mut palm_runs, mut rois, mut hand_count) = (0usize, 0usize, 0usize, 0usize);
    let (mut palm_ms, mut hand_lm_ms, mut pose_det_ms, mut pose_lm_ms) = (0.0, 0.0, 0.0, 0.0);
    let mut ts_ns = 0u64;
    for _ in 0..loops {
        for f in &frames {
            // 60 fps timestamps, as capture stamps them at --rate-fps 60.
            ts_ns += 16_666_667;
            let (_, c) = cpu(|| pose.process(f.view(), ts_ns).unwrap());
            pose_cpu.push(c);
            let t = pose.last_timing();
            pose_det += t.detector_ran as usize;
            pose_det_ms += t.detection_ms;
            pose_lm_ms += t.landmarks_ms;
            let (h, c) = cpu(|| hands.process_all(f.view()).unwrap());
            hands_cpu.push(c);
            hand_count += h.len();
            let t = hands.last_timing();
            palm_runs += t.palm_detector_ran as usize;
            rois += t.rois;
            palm_ms += t.palm_ms;
            hand_lm_ms += t.landmarks_ms;
        }
    }
    // A proposal for the hands stage, timed here on its own: the landmark runs of a frame's two
    // ROIs on two threads (a second session of the same model) instead of one after the other.
    // Same ROIs, same crops, same model: the outputs must be bit-identical.
    let mut second = HandEstimator::new(&HandsConfig::default()).expect("hand models");
    second.process_all(frames[0].view()).unwrap();
    let (mut seq_wall, mut par_wall, mut pairs, mut identical) = (Vec::new(), Vec::new(), 0usize, true);
    hands.reset();
    for f in frames.iter().cycle().take(frames.len() * loops.clamp(1, 2)) {
        let view = f.view();
        hands.process_all(view).unwrap();
        let rois: Vec<NormRect> = hands.last_roi_flags().iter().map(|(r, _)| *r).collect();
        if rois.len() != 2 {
            continue;
        }
        pairs += 1;
        let t0 = std::time::Instant::now();
        let a = second.landmarks_in_roi(view, &rois[0]).unwrap();
        let b = second.landmarks_in_roi(view, &rois[1]).unwrap();
        seq_wall.push(t0.elapsed().as_secs_f64() * 1e3);
        let t1 = std::time::Instant::now();
        let (pa, pb) = std::thread::scope(|sc| {
            let worker = sc.spawn(|| second.landmarks_in_roi(view, &rois[1]).unwrap());
            let pa = hands.landmarks_in_roi(view, &rois[0]).unwrap();
            (pa, worker.join().expect("worker"))
        });
        par_wall.push(t1.elapsed().as_secs_f64() * 1e3);
        identical &= pa == a && pb == b;
    }
    if pairs > 0 {
        println!(
            "hands proposal, frames with 2 ROIs ({pairs}): landmarks one after the other wall {} | on two threads wall {} | outputs bit-identical: {identical}",
            summary(&seq_wall),
            summary(&par_wall)
        );
    }

    let n = pose_cpu.len() as f64;
    println!(
        "pose  cpu {} | detector ran {:.0}% ({:.2} ms/frame wall), landmarks {:.2} ms/frame wall",
        summary(&pose_cpu),
        100.0 * pose_det as f64 / n,
        pose_det_ms / n,
        pose_lm_ms / n
    );
    println!(
        "hands cpu {} | palm ran {:.0}% ({:.2} ms/frame wall), {:.2} ROIs/frame, {:.2} hands/frame, landmarks {:.2} ms/frame wall",
        summary(&hands_cpu),
        100.0 * palm_runs as f64 / n,
        palm_ms / n,
        rois as f64 / n,
        hand_count as f64 / n,
        hand_lm_ms / n
    );
}
