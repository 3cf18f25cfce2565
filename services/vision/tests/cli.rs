//! `mimic models` logic: convert, run (npy in/out), info.

use std::io::Write;
use std::path::PathBuf;

use mimic_vision::cli;
use mimic_vision::{ModelCatalog, RuntimeOptions};

fn golden(rel: &str) -> PathBuf {
    mimic_common::config::shared_dir().join("golden/models").join(rel)
}

#[test]
fn convert_then_run_the_onnx_file_reproduces_tflite_outputs() {
    let catalog = ModelCatalog::load_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("hand.onnx");
    let written = cli::convert_file(&catalog.path("hand_landmark_full").unwrap(), &onnx).unwrap();
    assert_eq!(written, vec![onnx.clone()]);

    let info = cli::info(&onnx).unwrap();
    assert!(
        info.contains("input_1 [1, 224, 224, 3]") && info.contains("Identity_3 [1, 63]") && info.contains("Conv"),
        "{info}"
    );

    let out_dir = dir.path().join("out");
    let opts = RuntimeOptions { cache_dir: Some(dir.path().join("cache")), ..Default::default() };
    let outs = cli::run_model(&onnx, None, &[golden("hand_landmark_full/input_1.npy")], &out_dir, &opts).unwrap();
    let names: Vec<String> = outs.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, vec!["Identity.npy", "Identity_1.npy", "Identity_2.npy", "Identity_3.npy"]);
    for n in ["Identity", "Identity_1", "Identity_2", "Identity_3"] {
        let (shape, got) = cli::read_npy_f32(&out_dir.join(format!("{n}.npy"))).unwrap();
        let (want_shape, want) = cli::read_npy_f32(&golden(&format!("hand_landmark_full/output_1_{n}.npy"))).unwrap();
        assert_eq!(shape, want_shape, "{n}");
        let d = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        // Same bound as the golden test's for this output (3x the other implementations' spread).
        assert!(d < 1e-3, "{n}: {d}");
    }

    // With an output selection only those outputs are written.
    let some_dir = dir.path().join("some");
    let some = RuntimeOptions { outputs: Some(vec![3, 0]), ..opts.clone() };
    let outs = cli::run_model(&onnx, None, &[golden("hand_landmark_full/input_1.npy")], &some_dir, &some).unwrap();
    let names: Vec<String> = outs.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, vec!["Identity.npy", "Identity_3.npy"]);

    // A wrong input shape is refused with the expected shape in the message.
    let bad = dir.path().join("bad.npy");
    cli::write_npy_f32(&bad, &[1, 10], &[0.0; 10]).unwrap();
    let e = cli::run_model(&onnx, None, &[bad], &out_dir, &opts).unwrap_err().to_string();
    assert!(e.contains("[1, 224, 224, 3]"), "{e}");
}

#[test]
fn info_lists_operators_with_counts_and_task_convert_writes_one_file_per_model() {
    let catalog = ModelCatalog::load_default().unwrap();
    let info = cli::info(&catalog.path("pose_detection").unwrap()).unwrap();
    // pose_detection: 38 sparse weights expanded by DENSIFY, 144 float16 DEQUANTIZE.
    assert!(
        info.contains("DENSIFY") && info.contains(" 38\n") && info.contains("DEQUANTIZE") && info.contains(" 144\n"),
        "{info}"
    );
    assert!(info.contains("Identity_1 [1, 2254, 1]") && info.contains("converts: yes"), "{info}");

    let dir = tempfile::tempdir().unwrap();
    let task = dir.path().join("hand_landmarker.task");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&task).unwrap());
    for (inner, model) in
        [("hand_detector.tflite", "palm_detection_lite"), ("hand_landmarks_detector.tflite", "hand_landmark_lite")]
    {
        zip.start_file(inner, zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(&std::fs::read(catalog.path(model).unwrap()).unwrap()).unwrap();
    }
    zip.finish().unwrap();
    let written = cli::convert_file(&task, &dir.path().join("hand.onnx")).unwrap();
    assert_eq!(
        written,
        vec![dir.path().join("hand.hand_detector.onnx"), dir.path().join("hand.hand_landmarks_detector.onnx")]
    );
    let task_info = cli::info(&task).unwrap();
    assert!(task_info.contains("hand_detector.tflite: TFLite") && task_info.contains("PRELU"), "{task_info}");
    // A .task with two models needs --inner.
    let e = cli::run_model(&task, None, &[], dir.path(), &RuntimeOptions::default()).unwrap_err().to_string();
    assert!(e.contains("--inner"), "{e}");
}

#[test]
fn latency_stats_pick_median_and_p95() {
    let s = cli::stats((1..=100).rev().map(f64::from).collect());
    assert_eq!((s.median_ms, s.p95_ms, s.min_ms), (51.0, 95.0, 1.0));
}

#[test]
fn bench_measures_the_full_and_the_pipeline_graph_and_summarises() {
    let opts = mimic_vision::cli::BenchOptions {
        models: vec!["hand_landmark_lite".into()],
        iterations: 2,
        warmup: 0,
        threads: vec![1, 2],
        levels: vec![mimic_vision::Optimization::All],
        spin: vec![false, true],
        pipeline_outputs: vec![("hand_landmark_lite".into(), vec![0, 3])],
        tflite: false,
    };
    let mut out = Vec::new();
    mimic_vision::cli::bench(&opts, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let rows = |graph: &str| text.lines().filter(|l| l.starts_with("hand_landmark_lite") && l.contains(graph)).count();
    // 1 thread (spin off only) + 2 threads x 2 spin settings, once measured and once in the summary.
    assert_eq!(rows(" full "), 6, "{text}");
    assert_eq!(rows(" pipeline[0,3] "), 6, "{text}");
    assert!(text.contains("summary"), "{text}");
}
