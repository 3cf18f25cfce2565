//! Calibration for int8 models: the inputs a pipeline feeds its models are recorded while it
//! runs on sample images (the crops the landmark models really see), then each model's float
//! graph runs on them again with its activations as extra outputs ([`quantize`]).
//!
//! The recording is process-wide (off unless [`start_recording`] was called): the stages build
//! their models deep inside their estimators, and the calibration run must see exactly the
//! inputs they compute, so the models themselves report them.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use crate::convert::{self, CONVERTER_VERSION};
use crate::quantize::{self, Calibration, RangeCollector, PERCENTILE};
use crate::runtime::{Model, Precision, RuntimeError, RuntimeOptions};

/// Inputs recorded for one model.
#[derive(Debug, Clone)]
pub struct RecordedModel {
    pub label: String,
    pub tflite: Vec<u8>,
    pub inputs: Vec<Vec<f32>>,
    /// Inputs offered, kept or not.
    pub seen: usize,
    /// The outputs the stage's session computes (None: all): the graph calibrated is pruned to
    /// them as the quantised one will be.
    pub outputs: Option<Vec<usize>>,
}

struct Recorder {
    max_inputs: usize,
    models: BTreeMap<String, RecordedModel>,
}

static RECORDING: AtomicBool = AtomicBool::new(false);
static RECORDER: Mutex<Option<Recorder>> = Mutex::new(None);

fn recorder() -> std::sync::MutexGuard<'static, Option<Recorder>> {
    RECORDER.lock().unwrap_or_else(|p| p.into_inner())
}

/// Starts recording: every TFLite model loaded from now on with `Precision::Int8` runs in
/// float32 and keeps a sample of up to `max_inputs` of its first input tensors.
pub fn start_recording(max_inputs: usize) {
    *recorder() = Some(Recorder { max_inputs, models: BTreeMap::new() });
    RECORDING.store(true, Ordering::Release);
}

/// Stops recording; the recorded models by TFLite sha256.
pub fn stop_recording() -> BTreeMap<String, RecordedModel> {
    RECORDING.store(false, Ordering::Release);
    recorder().take().map(|r| r.models).unwrap_or_default()
}

/// While recording: registers a model meant to run in int8 (true: run it in float32 and record).
pub(crate) fn register_model(sha256: &str, label: &str, tflite: &[u8], outputs: Option<&[usize]>) -> bool {
    if !RECORDING.load(Ordering::Acquire) {
        return false;
    }
    let mut guard = recorder();
    let Some(r) = guard.as_mut() else { return false };
    r.models.entry(sha256.to_string()).or_insert_with(|| RecordedModel {
        label: label.to_string(),
        tflite: tflite.to_vec(),
        inputs: Vec::new(),
        seen: 0,
        outputs: outputs.map(<[usize]>::to_vec),
    });
    true
}

/// Keeps a uniform sample of at most `max_inputs` of a model's inputs (reservoir sampling with a
/// fixed hash, so the same run keeps the same inputs).
pub(crate) fn record_input(sha256: &str, input: &[f32]) {
    if !RECORDING.load(Ordering::Acquire) {
        return;
    }
    let mut guard = recorder();
    let Some(r) = guard.as_mut() else { return };
    let max = r.max_inputs;
    let Some(m) = r.models.get_mut(sha256) else { return };
    let n = m.seen;
    m.seen += 1;
    if m.inputs.len() < max {
        m.inputs.push(input.to_vec());
    } else {
        let slot = (splitmix64(n as u64) % (n as u64 + 1)) as usize;
        if slot < max {
            m.inputs[slot] = input.to_vec();
        }
    }
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Activation ranges of a model from recorded inputs (float32 session, `opts`' threads).
pub fn calibrate(
    tflite_sha256: &str,
    recorded: &RecordedModel,
    source: &str,
    opts: &RuntimeOptions,
) -> Result<Calibration, RuntimeError> {
    let label = recorded.label.as_str();
    if recorded.inputs.is_empty() {
        return Err(RuntimeError::CalibrationInvalid {
            path: label.into(),
            message: "the sample run fed this model no input".into(),
        });
    }
    let mut proto = convert::convert_tflite(&recorded.tflite, label)?;
    if let Some(o) = &recorded.outputs {
        crate::runtime::prune(&mut proto, label, o)?;
    }
    let tensors = quantize::calibration_tensors(&proto);
    if tensors.is_empty() {
        return Err(RuntimeError::Quantize { model: label.into(), source: quantize::QuantizeError::NothingToQuantize });
    }
    let graph_inputs: Vec<String> =
        proto.graph.as_ref().map(|g| g.input.iter().map(|v| v.name.clone()).collect()).unwrap_or_default();
    let first_input = graph_inputs.first().cloned().unwrap_or_default();
    let observed: Vec<String> = tensors.iter().filter(|t| !graph_inputs.contains(t)).cloned().collect();
    let augmented = quantize::with_extra_outputs(&proto, &observed);
    let float = RuntimeOptions { precision: Precision::Float32, outputs: None, ..opts.clone() };
    let mut model = Model::from_onnx_bytes(&augmented.to_bytes(), label, &float)?;
    // Where each calibrated tensor comes from: the input itself, or an output of the run.
    let slots: Vec<Option<usize>> = tensors
        .iter()
        .map(|t| {
            if *t == first_input {
                Ok(None)
            } else {
                model.outputs().iter().position(|o| &o.name == t).map(Some).ok_or_else(|| {
                    RuntimeError::CalibrationInvalid { path: label.into(), message: format!("no output {t}") }
                })
            }
        })
        .collect::<Result<_, _>>()?;
    let mut collector = RangeCollector::new(tensors.clone());
    for pass in 0..2 {
        for input in &recorded.inputs {
            let outs = model.run(&[input])?;
            let values: Vec<&[f32]> =
                slots.iter().map(|s| s.map_or(input.as_slice(), |i| outs[i].as_slice())).collect();
            if pass == 0 {
                collector.observe_extent(&values);
            } else {
                collector.observe_histogram(&values);
            }
        }
    }
    Ok(Calibration {
        model: label.to_string(),
        tflite_sha256: tflite_sha256.to_string(),
        converter_version: CONVERTER_VERSION,
        percentile: PERCENTILE,
        samples: recorded.inputs.len(),
        source: source.to_string(),
        ranges: collector.ranges(PERCENTILE),
    })
}
