//! Recording calibration inputs (process-wide state, so in its own test binary).

use mimic_vision::calibrate;
use mimic_vision::runtime::sha256_hex;
use mimic_vision::{Model, ModelCatalog, Precision, RuntimeOptions};

#[test]
fn recording_runs_int8_models_in_float_and_keeps_a_bounded_sample_of_their_inputs() {
    let catalog = ModelCatalog::load_default().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let base = RuntimeOptions {
        cache_dir: Some(dir.path().join("cache")),
        // Empty: an int8 model could not load outside a recording.
        calibration_dir: Some(dir.path().join("calibration")),
        ..Default::default()
    };
    let hand_path = catalog.path("hand_landmark_full").unwrap();
    let palm_path = catalog.path("palm_detection_full").unwrap();
    let int8 = RuntimeOptions { precision: Precision::Int8, ..base.clone() };

    calibrate::start_recording(3);
    let mut hand = Model::load(&hand_path, &int8).unwrap();
    // A float32 model is not one to calibrate: not recorded.
    let mut palm = Model::load(&palm_path, &base).unwrap();
    let inputs: Vec<Vec<f32>> = (0..10).map(|i| vec![i as f32 / 10.0; 224 * 224 * 3]).collect();
    let float_out = {
        let mut float = Model::load(&hand_path, &base).unwrap();
        float.run(&[&inputs[0]]).unwrap()
    };
    for x in &inputs {
        let out = hand.run(&[x]).unwrap();
        if x == &inputs[0] {
            assert_eq!(out, float_out, "while recording, the int8 model runs the float graph");
        }
    }
    palm.run(&[&vec![0.0; 192 * 192 * 3]]).unwrap();
    let recorded = calibrate::stop_recording();

    let sha = sha256_hex(&std::fs::read(&hand_path).unwrap());
    assert_eq!(recorded.keys().collect::<Vec<_>>(), vec![&sha]);
    let r = &recorded[&sha];
    assert_eq!(r.seen, 10);
    assert_eq!(r.inputs.len(), 3);
    // A sample of the inputs, not only the first three.
    assert!(r.inputs.iter().all(|x| inputs.contains(x)));
    assert!(r.inputs.iter().any(|x| !inputs[..3].contains(x)), "reservoir kept the first three only");

    // Recording is over: the same int8 load now needs a calibration file.
    let e = Model::load(&hand_path, &int8).err().unwrap().to_string();
    assert!(e.contains("mimic models calibrate"), "{e}");
}
