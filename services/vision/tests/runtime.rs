//! Runtime API: .task bundles, the conversion cache, input checking, the model catalog.

use std::io::Write;
use std::path::{Path, PathBuf};

use mimic_vision::runtime::{cache_path, sha256_hex, task_models};
use mimic_vision::{Model, ModelCatalog, RuntimeError, RuntimeOptions};

fn golden(rel: &str) -> PathBuf {
    mimic_common::config::shared_dir().join("golden/models").join(rel)
}

fn read_npy(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec::<f32>().unwrap()
}

/// Options with a fresh, private cache folder (removed when the guard drops).
fn private_cache() -> (tempfile::TempDir, RuntimeOptions) {
    let dir = tempfile::tempdir().unwrap();
    let opts = RuntimeOptions { cache_dir: Some(dir.path().to_path_buf()), ..Default::default() };
    (dir, opts)
}

/// A MediaPipe-style .task (zip of the detector and landmark models plus metadata) built from
/// the real .tflite files.
fn build_task(dir: &Path, catalog: &ModelCatalog) -> PathBuf {
    let task = dir.join("pose_landmarker_test.task");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&task).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    for (inner, model) in
        [("pose_detector.tflite", "pose_detection"), ("pose_landmarks_detector.tflite", "pose_landmark_full")]
    {
        zip.start_file(inner, opts).unwrap();
        zip.write_all(&std::fs::read(catalog.path(model).unwrap()).unwrap()).unwrap();
    }
    zip.start_file("metadata/info.json", opts).unwrap();
    zip.write_all(b"{\"bundle\": \"test\"}").unwrap();
    zip.finish().unwrap();
    task
}

#[test]
fn catalog_entries_can_name_a_task_bundle_and_its_inner_model() {
    let catalog = ModelCatalog::load_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let task = build_task(dir.path(), &catalog);
    let toml = format!(
        "[runtime]\nort_dylib = \"{}\"\ncache_dir = \"{}\"\n[models.pose_landmarker]\npath = \"{}\"\ninner = \"pose_landmarks_detector.tflite\"\n[models.bare_task]\npath = \"{}\"\n",
        catalog.ort_dylib().display(), dir.path().join("cache").display(), task.display(), task.display()
    );
    let file = dir.path().join("models.toml");
    std::fs::write(&file, toml).unwrap();
    let custom = ModelCatalog::load(&file, dir.path()).unwrap();
    let m = custom.load_model("pose_landmarker", &RuntimeOptions::default()).unwrap();
    assert_eq!(m.outputs().len(), 5);
    let e = custom.load_model("bare_task", &RuntimeOptions::default()).err().unwrap().to_string();
    assert!(e.contains("inner"), "{e}");
}

#[test]
fn task_bundle_inner_models_run_like_the_plain_files() {
    let catalog = ModelCatalog::load_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let task = build_task(dir.path(), &catalog);
    assert_eq!(task_models(&task).unwrap(), vec!["pose_detector.tflite", "pose_landmarks_detector.tflite"]);
    let (_cache, opts) = private_cache();
    let x = read_npy(&golden("pose_detection/input_1.npy"));
    // Inner models are found with or without their extension.
    let mut from_task = Model::load_from_task(&task, "pose_detector", &opts).unwrap();
    let mut plain = Model::load(&catalog.path("pose_detection").unwrap(), &opts).unwrap();
    assert_eq!(from_task.inputs(), plain.inputs());
    assert_eq!(from_task.outputs(), plain.outputs());
    assert_eq!(from_task.run(&[&x]).unwrap(), plain.run(&[&x]).unwrap());
    let lm = Model::load_from_task(&task, "pose_landmarks_detector.tflite", &opts).unwrap();
    assert_eq!(lm.outputs().len(), 5);

    let e = Model::load_from_task(&task, "hand_detector", &opts).err().expect("missing inner model must fail");
    let msg = e.to_string();
    assert!(
        matches!(e, RuntimeError::Task { .. }) && msg.contains("hand_detector") && msg.contains("pose_detector.tflite"),
        "{msg}"
    );
}

#[test]
fn conversion_is_cached_by_sha256_and_the_cache_is_used() {
    let catalog = ModelCatalog::load_default().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let opts = RuntimeOptions { cache_dir: Some(cache.path().to_path_buf()), ..Default::default() };
    let src = catalog.path("hand_landmark_lite").unwrap();
    let cached = cache_path(cache.path(), &sha256_hex(&std::fs::read(&src).unwrap()));
    assert!(!cached.exists());
    // A conversion by another converter version is never used, and is removed on the next write.
    let stale = cache.path().join(format!("{}-c0.onnx", sha256_hex(&std::fs::read(&src).unwrap())));
    std::fs::write(&stale, b"not a model").unwrap();
    let m = Model::load(&src, &opts).unwrap();
    assert!(cached.is_file(), "conversion written to {}", cached.display());
    assert!(!stale.exists(), "stale conversion removed");
    assert_eq!(m.outputs().len(), 4);
    // Replace the cached graph by another model's: loading the .tflite now gives that model,
    // which shows the cache is what gets loaded.
    let other = mimic_vision::convert::convert_tflite(
        &std::fs::read(catalog.path("palm_detection_lite").unwrap()).unwrap(),
        "palm",
    )
    .unwrap();
    std::fs::write(&cached, other.to_bytes()).unwrap();
    let m = Model::load(&src, &opts).unwrap();
    assert_eq!(m.outputs().len(), 2, "loaded from the cache");
}

#[test]
fn bad_inputs_are_errors() {
    let catalog = ModelCatalog::load_default().unwrap();
    let (_cache, opts) = private_cache();
    let mut m = Model::load(&catalog.path("palm_detection_lite").unwrap(), &opts).unwrap();
    assert_eq!(m.inputs()[0].shape, vec![1, 192, 192, 3]);
    let short = vec![0f32; 10];
    assert!(matches!(m.run(&[&short]), Err(RuntimeError::InputLength { expected: 110592, got: 10, .. })));
    assert!(matches!(m.run(&[]), Err(RuntimeError::InputCount { expected: 1, got: 0, .. })));
    let x = vec![0f32; 192 * 192 * 3];
    let out = m.run(&[&x]).unwrap();
    assert_eq!(out.iter().map(Vec::len).collect::<Vec<_>>(), vec![2016 * 18, 2016]);
}

#[test]
fn catalog_names_models_and_rejects_unknown_ones() {
    let catalog = ModelCatalog::load_default().unwrap();
    for name in [
        "pose_detection",
        "pose_landmark_full",
        "palm_detection_full",
        "palm_detection_lite",
        "hand_landmark_full",
        "hand_landmark_lite",
    ] {
        let p = catalog.path(name).unwrap();
        assert!(p.is_file(), "{}", p.display());
        let pinned = catalog.entry(name).unwrap().sha256.clone().unwrap();
        assert_eq!(sha256_hex(&std::fs::read(&p).unwrap()), pinned, "{name}");
    }
    let e = catalog.path("pose_landmark_heavy").unwrap_err().to_string();
    assert!(e.contains("pose_landmark_heavy") && e.contains("pose_detection"), "{e}");
    let e = catalog.load_model("pose_landmark_heavy", &RuntimeOptions::default()).err().unwrap().to_string();
    assert!(e.contains("pose_landmark_heavy") && e.contains("pose_detection"), "{e}");
    let e = Model::load(Path::new("/nonexistent/model.tflite"), &RuntimeOptions::default()).err().unwrap();
    assert!(matches!(e, RuntimeError::ModelMissing { .. }), "{e}");
}

#[test]
fn a_graph_pruned_to_some_outputs_gives_bit_identical_values_for_them() {
    let catalog = ModelCatalog::load_default().unwrap();
    let (cache, opts) = private_cache();
    let src = catalog.path("pose_landmark_full").unwrap();
    let mut full = Model::load(&src, &opts).unwrap();
    // What the pose pipeline runs: everything but the segmentation mask (output 2).
    let keep = vec![4, 0, 1, 3, 1];
    let pruned_opts = RuntimeOptions { outputs: Some(keep), ..opts.clone() };
    let mut pruned = Model::load(&src, &pruned_opts).unwrap();
    assert_eq!(pruned.output_indices(), &[0, 1, 3, 4]);
    assert_eq!(full.output_indices(), &[0, 1, 2, 3, 4]);
    let names = |m: &Model| m.outputs().iter().map(|o| o.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&pruned), ["Identity", "Identity_1", "Identity_3", "Identity_4"]);
    // Both conversions are cached, under different names.
    let sha = sha256_hex(&std::fs::read(&src).unwrap());
    let pruned_file = mimic_vision::runtime::cache_path_for_outputs(cache.path(), &sha, Some(&[0, 1, 3, 4]));
    assert!(cache_path(cache.path(), &sha).is_file() && pruned_file.is_file());
    let nodes = |p: &Path| {
        mimic_vision::onnx::ModelProto::from_bytes(&std::fs::read(p).unwrap()).unwrap().graph.unwrap().node.len()
    };
    assert!(nodes(&pruned_file) < nodes(&cache_path(cache.path(), &sha)) * 9 / 10, "dead nodes removed");
    for case in ["pose_landmark_full/input_1.npy", "pose_landmark_full/input_2.npy"] {
        let x = read_npy(&golden(case));
        let all = full.run(&[&x]).unwrap();
        let kept = pruned.run(&[&x]).unwrap();
        for (k, &i) in pruned.output_indices().iter().enumerate() {
            assert!(kept[k] == all[i], "{case}: output {i} differs between the pruned and the full graph");
        }
    }
    // The same selection of an .onnx file gives the same session outputs.
    let mut from_onnx = Model::load(&cache_path(cache.path(), &sha), &pruned_opts).unwrap();
    assert_eq!(from_onnx.output_indices(), &[0, 1, 3, 4]);
    let x = read_npy(&golden("pose_landmark_full/input_1.npy"));
    assert_eq!(from_onnx.run(&[&x]).unwrap(), pruned.run(&[&x]).unwrap());

    let bad = RuntimeOptions { outputs: Some(vec![5]), ..opts.clone() };
    let e = Model::load(&src, &bad).err().expect("output 5 does not exist");
    assert!(matches!(e, RuntimeError::OutputSelection { .. }) && e.to_string().contains("out of range"), "{e}");
    let none = RuntimeOptions { outputs: Some(vec![]), ..opts };
    assert!(matches!(Model::load(&src, &none), Err(RuntimeError::OutputSelection { .. })));
}
