//! `mimic landmarks` logic end to end: JSON lines in the reference schema that read back with
//! `mimic_common::landmarks_jsonl` and agree with MediaPipe's own file; a video through capture's
//! decoder (ffmpeg).
//! Needs models/ (scripts/fetch-models.sh) and, for the video case, `ffmpeg` on PATH.

use std::path::PathBuf;

use mimic_common::landmarks_jsonl::read_records;
use mimic_hands::HandsConfig;
use mimic_perception::{run, RunOptions};
use mimic_pose::{PoseConfig, RunMode};

fn options(inputs: Vec<PathBuf>, mode: RunMode) -> RunOptions {
    RunOptions {
        inputs,
        mode,
        pose: Some(PoseConfig::default()),
        hands: Some(HandsConfig::default()),
        flip_for_handedness: true,
        hands_from_pose: false,
        policy: mimic_common::inputs::InputPolicy::SKIP,
    }
}

#[test]
fn hands_from_the_pose_add_the_hands_the_palm_detector_misses() {
    // Pose 10 (wrists flexed 80 degrees), front view: MediaPipe's palm detector finds no hand
    // here; Holistic's hand path finds them from the pose (services/hands/tests/holistic_equivalence.rs).
    let dev = mimic_common::config::shared_dir().join("data/dev");
    let inputs = vec![dev.join("images/f168_p10_v00.jpg"), dev.join("images/m183_p01_v00.jpg")];
    let mut legacy = Vec::new();
    let plain = run(&options(inputs.clone(), RunMode::Static), &mut legacy)
        .unwrap_or_else(|e| panic!("{e} (these tests need models/: run scripts/fetch-models.sh)"));
    let mut out = Vec::new();
    let with = run(&RunOptions { hands_from_pose: true, ..options(inputs, RunMode::Static) }, &mut out).unwrap();
    assert_eq!(plain.hands_from_pose, 0);
    assert!(with.hands_from_pose >= 1, "{with:?}");
    let dir = tempfile_dir("from-pose");
    let (a, b) = (dir.join("legacy.jsonl"), dir.join("with.jsonl"));
    std::fs::write(&a, &legacy).unwrap();
    std::fs::write(&b, &out).unwrap();
    let (legacy, with_pose) = (read_records(&a).unwrap(), read_records(&b).unwrap());
    let count = |rs: &[mimic_common::landmarks_jsonl::LandmarkRecord]| rs.iter().map(|r| r.hands.len()).sum::<usize>();
    assert_eq!(count(&with_pose), count(&legacy) + with.hands_from_pose);
    for (l, w) in legacy.iter().zip(&with_pose) {
        // The palm path's hands come first, unchanged; the pose's are added after them.
        assert!(w.hands.len() <= 2 && w.hands.len() >= l.hands.len());
        for (hl, hw) in l.hands.iter().zip(&w.hands) {
            assert_eq!(hl.landmarks, hw.landmarks);
        }
        assert_eq!(l.pose.as_ref().unwrap().landmarks, w.pose.as_ref().unwrap().landmarks);
    }
    let no_hands = RunOptions { hands: None, hands_from_pose: true, ..options(vec![], RunMode::Static) };
    assert!(run(&no_hands, &mut Vec::new()).unwrap_err().to_string().contains("from_pose"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn static_images_give_reference_schema_records_equal_to_mediapipe() {
    let dev = mimic_common::config::shared_dir().join("data/dev");
    let names = ["images/f168_p03_v00.jpg", "images/m183_p07_v30.jpg"];
    let mut inputs: Vec<PathBuf> = names.iter().map(|n| dev.join(n)).collect();
    inputs.push(dev.join("images/does_not_exist.jpg"));
    let mut out = Vec::new();
    let summary = run(&options(inputs.clone(), RunMode::Static), &mut out)
        .unwrap_or_else(|e| panic!("{e} (these tests need models/: run scripts/fetch-models.sh)"));
    assert_eq!((summary.frames, summary.unreadable, summary.pose_detector_runs), (3, 1, 2));
    let dir = tempfile_dir("static");
    let file = dir.join("out.jsonl");
    std::fs::write(&file, &out).unwrap();
    let ours = read_records(&file).unwrap();
    let theirs = read_records(&dev.join("mediapipe_reference.jsonl")).unwrap();
    assert_eq!(ours.len(), 3);
    assert_eq!(ours[2].error.as_deref(), Some("cannot read"));
    for (k, name) in names.iter().enumerate() {
        let a = &ours[k];
        let b = theirs.iter().find(|r| r.source == *name).unwrap();
        assert_eq!(a.frame, k as u64);
        assert_eq!(a.source, inputs[k].display().to_string());
        assert_eq!(
            (a.mode.as_deref(), a.image_size, a.timestamp_us),
            (Some("static"), [1280, 720], Some(33_333 * (k as u64 + 1)))
        );
        assert_eq!(a.hands.len(), b.hands.len());
        let (pa, pb) = (a.pose.as_ref().unwrap(), b.pose.as_ref().unwrap());
        assert_eq!((pa.landmarks.len(), pa.world_landmarks.len(), pa.landmarks[0].len()), (33, 33, 5));
        let worst = pa
            .landmarks
            .iter()
            .zip(&pb.landmarks)
            .map(|(p, q)| (p[0] - q[0]).abs().max((p[1] - q[1]).abs()))
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "{name}: {worst}");
        for (ha, hb) in a.hands.iter().zip(&b.hands) {
            assert_eq!(ha.handedness.label, hb.handedness.label);
            assert_eq!(ha.handedness.index, hb.handedness.index);
            assert_ne!(ha.handedness.label_unmirrored.as_deref(), Some(ha.handedness.label.as_str()));
        }
        assert!(a.timing_ms.as_ref().unwrap()["pose"].as_f64().unwrap() > 0.0);
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn tempfile_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mimic-landmarks-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn video_file_is_decoded_by_capture_and_tracked() {
    let seq = mimic_common::config::shared_dir().join("data/dev-sequence");
    let dir = tempfile_dir("video");
    let video = dir.join("clip.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "30", "-i"])
        .arg(seq.join("frame_%03d.jpg"))
        .args(["-frames:v", "4", "-c:v", "mjpeg", "-q:v", "2"])
        .arg(&video)
        .status()
        .expect("this test needs ffmpeg on PATH (apt install ffmpeg)");
    assert!(status.success(), "ffmpeg could not write {}", video.display());
    let mut out = Vec::new();
    let summary = run(&options(vec![video.clone()], RunMode::Video), &mut out).unwrap();
    // Video mode: the person detector runs on the first frame only while tracking holds.
    assert_eq!((summary.frames, summary.pose_detector_runs), (4, 1));
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4);
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["source"], format!("{}#{i}", video.display()));
        assert_eq!(l["mode"], "video");
        assert_eq!(l["image_size"], serde_json::json!([1280, 720]));
        assert!(l["pose"]["landmarks"].as_array().unwrap().len() == 33);
    }
    std::fs::remove_dir_all(&dir).ok();
}
