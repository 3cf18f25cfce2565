//! Where one frame's CPU goes in the pose and hands stages, as the pipeline runs them: video
//! mode over the bundled gesture (`samples/gesture`, 1280x720, looped like `mimic launch
//! --loop-count N`), thread CPU time of each step (crop/letterbox, model, the rest), how often
//! the detectors ran and how many hand ROIs a frame had. Also the JPEG decode of a frame (the
//! capture stage's work), and the crops alone. One thread, inference on it (intra_threads = 1,
//! as the services; `landmark_workers = 1`). Last, the hands stage's wall time per frame with
//! `landmark_workers = 1` vs `2` (the second ROI on a worker thread), alternating, and its CPU
//! per frame with the hand landmark model in float32 vs int8 (`landmark_precision`).
//!   cargo run --release -p mimic-perception --example stage_profile [-- LOOPS]
//! Prints figures; nothing is asserted.

use std::path::PathBuf;

use mimic_hands::config::LandmarkWorkers;
use mimic_hands::{HandEstimator, HandsConfig};
use mimic_pose::{PoseConfig, PoseEstimator};
use mimic_vision::image_ops::{crop_to_tensor, decode_image_file, letterbox, BorderMode, NormRect, TensorSpec};
use mimic_vision::LandmarkPrecision;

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
    // One thread: thread CPU time would miss a landmark worker's share.
    let mut hands =
        HandEstimator::new(&HandsConfig { landmark_workers: LandmarkWorkers::Fixed(1), ..HandsConfig::default() })
            .expect("hand models");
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
    // The hands stage's wall time per frame with the landmark model on one thread
    // (landmark_workers = 1) and on two (= 2: a worker thread with its own session takes every
    // second ROI), two estimators tracking the same frames, alternating which runs first so a
    // busy machine penalises both alike. Same ROIs, same model: the hands must be bit-identical.
    let make = |workers, landmark_precision| {
        let mut e = HandEstimator::new(&HandsConfig {
            landmark_workers: LandmarkWorkers::Fixed(workers),
            landmark_precision,
            ..HandsConfig::default()
        })
        .expect("hand models (int8 needs `mimic models calibrate`)");
        e.process_all(frames[0].view()).unwrap();
        e.reset();
        e
    };
    let (mut seq, mut par) = (make(1, LandmarkPrecision::Float32), make(2, LandmarkPrecision::Float32));
    let (mut worker_rois, mut pair_rois) = (0usize, 0usize);
    let (mut seq_wall, mut par_wall, mut seq_two, mut par_two, mut identical) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), true);
    for (k, f) in frames.iter().cycle().take(frames.len() * loops.clamp(1, 3)).enumerate() {
        let view = f.view();
        let timed = |e: &mut HandEstimator| {
            let t0 = std::time::Instant::now();
            let h = e.process_all(view).unwrap();
            (h, t0.elapsed().as_secs_f64() * 1e3)
        };
        let ((a, ta), (b, tb)) = if k % 2 == 0 {
            let a = timed(&mut seq);
            (a, timed(&mut par))
        } else {
            let b = timed(&mut par);
            (timed(&mut seq), b)
        };
        identical &= a == b && seq.last_roi_flags() == par.last_roi_flags();
        worker_rois += par.last_timing().worker_rois;
        pair_rois += par.last_roi_flags().len() / 2;
        seq_wall.push(ta);
        par_wall.push(tb);
        if seq.last_roi_flags().len() == 2 {
            seq_two.push(ta);
            par_two.push(tb);
        }
    }
    println!("hands wall per frame, landmark_workers = 1: {}", summary(&seq_wall));
    println!("hands wall per frame, landmark_workers = 2: {}", summary(&par_wall));
    if !seq_two.is_empty() {
        println!(
            "  frames with 2 ROIs ({}): 1 worker {} | 2 workers {}",
            seq_two.len(),
            summary(&seq_two),
            summary(&par_two)
        );
    }
    println!(
        "  ROIs run by the worker: {worker_rois} of {pair_rois} offered (the rest it had not started in time) | hands bit-identical: {identical}"
    );

    // The hand landmark model in float32 and in int8 (`landmark_precision`, ranges from
    // `mimic models calibrate`): the hands stage's thread CPU per frame, alternating.
    let (mut float, mut int8) = (make(1, LandmarkPrecision::Float32), make(1, LandmarkPrecision::Int8));
    let (mut float_cpu, mut int8_cpu, mut float_lm, mut int8_lm) = (Vec::new(), Vec::new(), 0.0, 0.0);
    let runs = frames.len() * loops.clamp(1, 3);
    for (k, f) in frames.iter().cycle().take(runs).enumerate() {
        let run = |e: &mut HandEstimator, cpu_ms: &mut Vec<f64>, lm: &mut f64| {
            cpu_ms.push(cpu(|| e.process_all(f.view()).unwrap()).1);
            *lm += e.last_timing().landmarks_ms;
        };
        if k % 2 == 0 {
            run(&mut float, &mut float_cpu, &mut float_lm);
            run(&mut int8, &mut int8_cpu, &mut int8_lm);
        } else {
            run(&mut int8, &mut int8_cpu, &mut int8_lm);
            run(&mut float, &mut float_cpu, &mut float_lm);
        }
    }
    println!(
        "hands cpu per frame, hand landmark model float32: {} (landmarks {:.2} ms/frame wall) | int8: {} ({:.2})",
        summary(&float_cpu),
        float_lm / runs as f64,
        summary(&int8_cpu),
        int8_lm / runs as f64
    );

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
