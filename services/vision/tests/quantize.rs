//! int8 landmark models: calibration from real crops, the QDQ graph ONNX Runtime turns into
//! integer convolutions, outputs near the float model's, and the errors a user can meet.

use std::path::{Path, PathBuf};

use mimic_vision::calibrate::{self, RecordedModel};
use mimic_vision::cpu::Int8Weights;
use mimic_vision::quantize;
use mimic_vision::runtime::{
    calibration_path, converted_onnx, load_calibration, optimized_operator_counts, save_calibration, sha256_hex,
    Int8Graph,
};
use mimic_vision::{Model, ModelCatalog, Precision, RuntimeError, RuntimeOptions};

fn golden(rel: &str) -> PathBuf {
    mimic_common::config::shared_dir().join("golden/models").join(rel)
}

fn read_npy(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec::<f32>().unwrap()
}

/// A real hand crop (MediaPipe's own ImageToTensor output) and variations of it: mirrored,
/// shifted, darker and brighter, as a calibration set.
fn hand_crops() -> Vec<Vec<f32>> {
    let crop = read_npy(&golden("hand_landmark_full/input_1.npy"));
    let side = 224;
    let at = |x: &[f32], r: usize, c: usize, k: usize| x[(r * side + c) * 3 + k];
    let mut out = vec![crop.clone()];
    let mut mirrored = crop.clone();
    let mut shifted = crop.clone();
    for r in 0..side {
        for c in 0..side {
            for k in 0..3 {
                mirrored[(r * side + c) * 3 + k] = at(&crop, r, side - 1 - c, k);
                shifted[(r * side + c) * 3 + k] = at(&crop, (r + 12).min(side - 1), (c + 8).min(side - 1), k);
            }
        }
    }
    out.push(mirrored);
    out.push(shifted);
    out.push(crop.iter().map(|v| v * 0.7).collect());
    out.push(crop.iter().map(|v| (v * 1.2).min(1.0)).collect());
    out
}

struct Fixture {
    _dir: tempfile::TempDir,
    tflite: Vec<u8>,
    sha: String,
    opts: RuntimeOptions,
}

fn hand_fixture() -> Fixture {
    let catalog = ModelCatalog::load_default().unwrap();
    let tflite = std::fs::read(catalog.path("hand_landmark_full").unwrap()).unwrap();
    let sha = sha256_hex(&tflite);
    let dir = tempfile::tempdir().unwrap();
    let opts = RuntimeOptions {
        cache_dir: Some(dir.path().join("cache")),
        calibration_dir: Some(dir.path().join("calibration")),
        ..Default::default()
    };
    Fixture { _dir: dir, tflite, sha, opts }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// The int8 hand model with `weights`: ranges from real crops, the QDQ plan, the integer graph
/// ONNX Runtime runs, and outputs near the float model's on this CPU.
fn check_int8_hand_model(weights: Int8Weights) {
    let cpu = mimic_vision::cpu::host();
    let mut f = hand_fixture();
    f.opts.int8_weights = weights;
    let on = format!("{} with {}", cpu.summary(), weights.name());
    let recorded = RecordedModel {
        label: "hand_landmark_full.tflite".into(),
        tflite: f.tflite.clone(),
        inputs: hand_crops(),
        seen: 5,
        outputs: None,
    };
    let cal = calibrate::calibrate(&f.sha, &recorded, "test crops", &f.opts).unwrap();
    assert_eq!(cal.samples, 5);
    // One range per quantised tensor, each holding real values (a ReLU6 tensor within [0, 6]).
    assert!(cal.ranges.len() > 40, "{} ranges", cal.ranges.len());
    assert!(cal.ranges.values().all(|r| r.min <= r.max && r.max <= 1e4 && r.min >= -1e4));
    assert!(cal.ranges.values().any(|r| r.min == 0.0 && r.max > 1.0 && r.max <= 6.0));
    let dir = f.opts.calibration_dir.clone().unwrap();
    let path = save_calibration(&dir, &cal).unwrap();
    assert_eq!(path, calibration_path(&dir, &f.sha));
    assert_eq!(load_calibration(&dir, &f.sha, "hand").unwrap(), cal);

    // Every range carries its tensor's size, which prices the layers.
    assert!(cal.ranges.values().all(|r| r.elements > 0));
    assert!(cal.ranges.values().any(|r| r.elements == 224 * 224 * 3), "the input crop's range");

    // The plan: all 47 convolutions but the low-resolution tail (the last one, under 2% of the
    // multiply-adds) are quantised.
    let float_graph = converted_onnx(&f.tflite, "hand", None, None, None).unwrap();
    let mut proto = mimic_vision::onnx::ModelProto::from_bytes(&float_graph).unwrap();
    let summary = quantize::quantize(&mut proto, &cal.ranges, f.opts.int8_weights).unwrap();
    assert_eq!((summary.convolutions, summary.tail_convolutions), (46, 1), "{summary:?}");

    // What ONNX Runtime runs: the quantised convolutions integer (QLinearConv), the tail's float.
    let onnx = converted_onnx(
        &f.tflite,
        "hand",
        None,
        None,
        Some(Int8Graph { calibration: &cal, weights: f.opts.int8_weights }),
    )
    .unwrap();
    assert_eq!(onnx, proto.to_bytes(), "the runtime's int8 graph is the plan's");
    let ops = optimized_operator_counts(&onnx, "hand", &f.opts).unwrap();
    assert_eq!(ops.get("QLinearConv"), Some(&summary.convolutions), "{ops:?}");
    assert!(ops.get("QLinearAdd").is_some_and(|&n| n > 0), "{ops:?}");
    assert_eq!(ops.get("Conv"), Some(&summary.tail_convolutions), "{ops:?}");
    let float_ops = optimized_operator_counts(&float_graph, "hand", &f.opts).unwrap();
    assert_eq!(float_ops.get("QLinearConv"), None, "{float_ops:?}");

    // Outputs on the real crop and on one it was not calibrated on (the golden noise input's
    // neighbour: the crop upside down), against the float model.
    let mut float =
        Model::load(&ModelCatalog::load_default().unwrap().path("hand_landmark_full").unwrap(), &f.opts).unwrap();
    let int8_opts = RuntimeOptions { precision: Precision::Int8, ..f.opts.clone() };
    assert_eq!(int8_opts.int8_weights, weights);
    let mut int8 = Model::from_tflite_bytes(&f.tflite, "hand_landmark_full.tflite", &int8_opts).unwrap();
    let crop = &hand_crops()[0];
    let upside_down: Vec<f32> = crop.chunks(224 * 3).rev().flatten().copied().collect();
    for (what, x) in [("calibration crop", crop.clone()), ("unseen crop", upside_down)] {
        let a = float.run(&[&x]).unwrap();
        let b = int8.run(&[&x]).unwrap();
        // Output 0: 21 landmarks x (x, y, z) in crop pixels; 1: presence; 2: handedness.
        let px = max_abs_diff(&a[0], &b[0]);
        assert!(px < 6.0, "{what}: landmarks moved {px} px of 224 ({on})");
        assert!(px > 0.0, "{what}: int8 gave the float outputs bit for bit: not quantised?");
        assert!(max_abs_diff(&a[1], &b[1]) < 0.1, "{what}: presence {:?} vs {:?} ({on})", a[1], b[1]);
        assert!(max_abs_diff(&a[2], &b[2]) < 0.1, "{what}: handedness {:?} vs {:?} ({on})", a[2], b[2]);
    }
    // The quantised conversion was cached apart from the float one, keyed by the ranges.
    let cached: Vec<String> = std::fs::read_dir(f.opts.cache_dir.as_ref().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(cached.iter().any(|n| n.starts_with(&f.sha) && n.contains("-q")), "{cached:?}");
}

/// The form the runtime picks for the CPU the test runs on (8-bit weights with VNNI or the
/// dot-product extension, uint8 ones elsewhere). scripts/test.sh also runs this under
/// `qemu-x86_64 -cpu Haswell`, an AVX2 CPU without VNNI, whatever CPU runs the suite.
#[test]
fn int8_hand_model_runs_integer_convolutions_and_stays_near_float() {
    let cpu = mimic_vision::cpu::host();
    assert_eq!(RuntimeOptions::default().int8_weights, cpu.int8.weights(), "{}", cpu.summary());
    check_int8_hand_model(cpu.int8.weights());
}

/// The u8 x u8 form (what a CPU without VNNI runs) is exact on every CPU and stays as near the
/// float model: checked natively on a VNNI CPU too, not only where the runtime picks it.
#[test]
fn int8_hand_model_with_unsigned_weights_stays_near_float() {
    check_int8_hand_model(Int8Weights::Unsigned);
}

#[test]
fn int8_without_calibration_tells_how_to_make_one() {
    let f = hand_fixture();
    let opts = RuntimeOptions { precision: Precision::Int8, ..f.opts.clone() };
    let e = Model::from_tflite_bytes(&f.tflite, "hand_landmark_full.tflite", &opts).err().unwrap();
    assert!(matches!(e, RuntimeError::NotCalibrated { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("mimic models calibrate") && msg.contains("landmark_precision"), "{msg}");
}

#[test]
fn a_calibration_file_for_another_model_or_converter_is_refused() {
    let f = hand_fixture();
    let dir = f.opts.calibration_dir.clone().unwrap();
    let other = "0".repeat(64);
    let mut cal = mimic_vision::quantize::Calibration {
        model: "other.tflite".into(),
        tflite_sha256: other.clone(),
        converter_version: mimic_vision::convert::CONVERTER_VERSION,
        percentile: 99.999,
        samples: 1,
        source: "test".into(),
        ranges: Default::default(),
    };
    // Saved under the other model's name, then copied to this model's file.
    let saved = save_calibration(&dir, &cal).unwrap();
    std::fs::copy(&saved, calibration_path(&dir, &f.sha)).unwrap();
    let e = load_calibration(&dir, &f.sha, "hand").unwrap_err().to_string();
    assert!(e.contains("made for model") && e.contains("mimic models calibrate"), "{e}");
    cal.tflite_sha256 = f.sha.clone();
    cal.converter_version += 1;
    save_calibration(&dir, &cal).unwrap();
    let e = load_calibration(&dir, &f.sha, "hand").unwrap_err().to_string();
    assert!(e.contains("converter version"), "{e}");
    std::fs::write(calibration_path(&dir, &f.sha), "{ not json").unwrap();
    let e = load_calibration(&dir, &f.sha, "hand").unwrap_err().to_string();
    assert!(e.contains("not a calibration file"), "{e}");
    // A file from before tensor sizes were recorded is stale.
    cal.converter_version -= 1;
    cal.ranges.insert("t".into(), quantize::TensorRange { min: 0.0, max: 1.0, elements: 0 });
    save_calibration(&dir, &cal).unwrap();
    let e = load_calibration(&dir, &f.sha, "hand").unwrap_err().to_string();
    assert!(e.contains("no element count") && e.contains("mimic models calibrate"), "{e}");
    cal.ranges.clear();
    cal.converter_version += 1;
    // Right model and version but ranges for none of its tensors: the quantiser names one.
    cal.converter_version -= 1;
    save_calibration(&dir, &cal).unwrap();
    let opts = RuntimeOptions { precision: Precision::Int8, ..f.opts.clone() };
    let e = Model::from_tflite_bytes(&f.tflite, "hand_landmark_full.tflite", &opts).err().unwrap().to_string();
    assert!(e.contains("no calibrated range for tensor"), "{e}");
}
