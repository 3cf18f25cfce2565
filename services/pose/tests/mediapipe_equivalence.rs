//! The equivalence criteria against MediaPipe 0.10.14's own output, with the real
//! models through the model runtime: static mode on the development images
//! (shared/data/dev, 1280x720) and the golden image; video mode on the 49-frame dev sequence.
//! Needs models/ (scripts/fetch-models.sh); fails with a message saying so when it is missing.

use mimic_vision::testing as support;

use std::path::{Path, PathBuf};

use mimic_common::landmarks_jsonl::{read_records, LandmarkRecord};
use mimic_pose::{ImageView, PoseConfig, PoseEstimator, RunMode};

fn estimator(mode: RunMode) -> PoseEstimator {
    let cfg = PoseConfig { mode, ..PoseConfig::default() };
    PoseEstimator::new(&cfg).unwrap_or_else(|e| {
        panic!("cannot load the pose models ({e}). These tests need models/ and the ONNX Runtime library: run scripts/fetch-models.sh first")
    })
}

/// Mean landmark distance (pixels) and worst visibility difference of a pose vs MediaPipe's.
fn compare(ours: &mimic_common::PoseLandmarks, theirs: &[Vec<f32>], w: f32, h: f32) -> (f64, f32) {
    let mut dist = 0.0f64;
    let mut vis = 0.0f32;
    for (a, b) in ours.landmarks.iter().zip(theirs) {
        dist += (((a.x - b[0]) * w) as f64).hypot(((a.y - b[1]) * h) as f64);
        vis = vis.max((a.visibility - b[3]).abs());
    }
    (dist / theirs.len() as f64, vis)
}

/// Mean 3D distance (metres) of the world landmarks.
fn compare_world(ours: &mimic_common::PoseLandmarks, theirs: &[Vec<f32>]) -> f64 {
    ours.world_landmarks_m
        .iter()
        .zip(theirs)
        .map(|(a, b)| (((a.x - b[0]).powi(2) + (a.y - b[1]).powi(2) + (a.z - b[2]).powi(2)) as f64).sqrt())
        .sum::<f64>()
        / theirs.len() as f64
}

fn run_set(dir: &Path, reference: &str, mode: RunMode, max_fraction_of_diagonal: f64) {
    let recs: Vec<LandmarkRecord> = read_records(&dir.join(reference)).unwrap();
    let mut est = estimator(mode);
    let mut worst = (0.0f64, 0.0f32, String::new());
    let mut worst_world_m = 0.0f64;
    let mut failures = Vec::new();
    for (k, rec) in recs.iter().enumerate() {
        let path: PathBuf = dir.join(&rec.source);
        let (px, w, h) = support::load_rgb(&path);
        let img = ImageView::packed(&px, w, h).unwrap();
        // MediaPipe's legacy API clock: 33 333 us per frame, starting at 33 333 us.
        let ours = est.process(img, (k as u64 + 1) * 33_333_000).unwrap();
        let diag = ((w as f64).powi(2) + (h as f64).powi(2)).sqrt();
        match (&rec.pose, ours.is_present()) {
            (Some(p), true) => {
                let (d, v) = compare(&ours, &p.landmarks, w as f32, h as f32);
                if d / diag > worst.0 {
                    worst = (d / diag, worst.1, rec.source.clone());
                }
                worst.1 = worst.1.max(v);
                let world_m = compare_world(&ours, &p.world_landmarks);
                worst_world_m = worst_world_m.max(world_m);
                if world_m > 0.01 {
                    failures.push(format!(
                        "{}: world landmarks {:.1} mm from MediaPipe's on average",
                        rec.source,
                        world_m * 1e3
                    ));
                }
                if d / diag > max_fraction_of_diagonal || v > 0.05 {
                    failures.push(format!(
                        "{}: mean distance {:.2} px ({:.3}% of diagonal), visibility diff {v:.3}",
                        rec.source,
                        d,
                        100.0 * d / diag
                    ));
                }
            }
            (None, false) => {}
            (theirs, _) => failures.push(format!(
                "{}: MediaPipe found {} pose, we found {}",
                rec.source,
                theirs.is_some() as u8,
                ours.is_present() as u8
            )),
        }
    }
    eprintln!("{reference}: worst mean distance {:.4}% of diagonal ({}), worst visibility diff {:.4}, worst mean world distance {:.2} mm", worst.0 * 100.0, worst.2, worst.1, worst_world_m * 1e3);
    assert!(
        failures.is_empty(),
        "{} of {} frames differ from MediaPipe:\n{}",
        failures.len(),
        recs.len(),
        failures.join("\n")
    );
}

#[test]
fn static_mode_matches_mediapipe_on_dev_images() {
    run_set(&mimic_common::config::shared_dir().join("data/dev"), "mediapipe_reference.jsonl", RunMode::Static, 0.005);
}

#[test]
fn video_mode_matches_mediapipe_on_dev_sequence() {
    run_set(
        &mimic_common::config::shared_dir().join("data/dev-sequence"),
        "mediapipe_reference_video.jsonl",
        RunMode::Video,
        0.01,
    );
}

#[test]
fn static_mode_matches_mediapipe_on_golden_image() {
    let mp = support::pipeline_json();
    let (px, w, h) = support::load_rgb(&support::golden_dir().join("images/person_384x512.png"));
    let mut est = estimator(RunMode::Static);
    let ours = est.process(ImageView::packed(&px, w, h).unwrap(), 33_333_000).unwrap();
    assert!(ours.is_present());
    let theirs: Vec<Vec<f32>> = mp["pose"]["landmarks_xyz_vis_pres"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_array().unwrap().iter().map(support::f).collect())
        .collect();
    let (d, v) = compare(&ours, &theirs, w as f32, h as f32);
    let diag = ((w * w + h * h) as f64).sqrt();
    eprintln!("golden person: mean distance {d:.3} px ({:.4}% of diagonal), visibility diff {v:.4}", 100.0 * d / diag);
    assert!(d / diag <= 0.005 && v <= 0.05, "mean distance {d} px, visibility {v}");
}

#[test]
fn a_task_bundle_with_the_same_models_gives_the_same_pose() {
    use std::io::Write;
    let catalog = mimic_vision::ModelCatalog::load_default().expect("config/models.toml");
    let dir = std::env::temp_dir().join(format!("mimic-pose-task-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let task = dir.join("pose_landmarker_full.task");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&task).unwrap());
    for (inner, model) in [
        (mimic_pose::models::TASK_DETECTOR, "pose_detection"),
        (mimic_pose::models::TASK_LANDMARKS, "pose_landmark_full"),
    ] {
        let bytes = std::fs::read(catalog.path(model).unwrap())
            .unwrap_or_else(|e| panic!("{model}: {e} (run scripts/fetch-models.sh)"));
        zip.start_file(inner, zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(&bytes).unwrap();
    }
    zip.finish().unwrap();
    let (px, w, h) = support::load_rgb(&support::golden_dir().join("images/person_384x512.png"));
    let img = ImageView::packed(&px, w, h).unwrap();
    let from_task = PoseEstimator::new(&PoseConfig {
        mode: RunMode::Static,
        model: mimic_pose::PoseModelChoice::Task,
        task_file: Some(task),
        ..PoseConfig::default()
    })
    .unwrap()
    .process(img, 1)
    .unwrap();
    let bundled = estimator(RunMode::Static).process(img, 1).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(from_task.is_present());
    assert_eq!(from_task.landmarks, bundled.landmarks);
}
