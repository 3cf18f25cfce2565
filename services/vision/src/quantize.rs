//! Post-training int8 quantisation of converted graphs, in ONNX's QDQ form.
//!
//! What is quantised: every convolution whose result does not reach a graph output through
//! shape and element-wise operators only (the heads stay float: an 8-bit head would put the
//! landmark coordinates on a 256-step grid). Such a convolution gets
//! - its weights as int8, symmetric, one scale per output channel: stored as int8 (u8 x s8
//!   kernels) or, on a CPU whose u8 x s8 kernels add products in 16 bits and saturate, as the
//!   same levels in uint8 around 128 (u8 x u8 kernels): [`Int8Weights`], chosen by [`crate::cpu`];
//! - its bias as int32 at (input scale x weight scale), as ONNX Runtime's QLinearConv wants;
//! - its data input and its result (after its fused Relu / Relu6) as uint8 with a calibrated
//!   range: `QuantizeLinear` -> `DequantizeLinear` right after the tensor's producer.
//!
//! The inputs and results of Add and the results of Resize are quantised too, so that residual
//! additions run as integer QLinearAdd and the data stays uint8 between layers. A spatial Pad
//! feeding a convolution is left beside it, in float, so that ONNX Runtime still folds it into the
//! convolution's own padding.
//!
//! ONNX Runtime turns each `DQ -> Conv -> Q` group into one QLinearConv (integer arithmetic) and
//! `DQ, DQ -> Add -> Q` into QLinearAdd. The converter's NHWC <-> NCHW Transpose pairs stay in
//! place: the Q/DQ pairs sit on the NHWC tensors between them, and ONNX Runtime's transpose
//! optimiser moves the Transposes through Q and DQ and cancels them as in the float graph.
//!
//! A Relu / Relu6 (`Clip`) right after a quantised convolution is dropped: the tensor after it is
//! the one quantised, and its range (calibrated on the activation's output, with 0 in it) lies
//! inside the activation's, so `QuantizeLinear`'s saturation does the clamping.
//!
//! The low-resolution end of the graph stays float: the last convolutions that together do at
//! most [`FLOAT_TAIL_MAC_SHARE`] of the quantisable multiply-adds, and every Add and Resize from
//! the first of them on. There int8 saves next to nothing (288 channels on 4x4 and 2x2 maps in the
//! pose landmark model: 18 of its 83 convolutions, under 2% of the work) but costs precision the
//! regression heads read directly. With the whole pose landmark model in int8, the dev
//! sequence's angle error in video mode was 16.6 degrees against 12.9 with it float, and the
//! tracking lost the person on 2% of frames; with its tail float, 13.4-13.5 and no frame lost.
//! Multiply-adds are counted from the weights and the element count the calibration records per
//! tensor.
//!
//! Ranges come from [`calibration_tensors`] run on real model inputs ([`RangeCollector`]): the
//! 99.999th percentile of |x| over all calibration values (2048-bin histogram), as ONNX
//! Runtime's own `quantize_static` percentile calibration computes it, clipped to the observed
//! minimum and maximum. With the hand model in int8 the development set's angle error stays
//! within 0.6 degree of float32 (eval/RESULTS.md); plain minimum / maximum ranges cost about four
//! times as much.

use std::collections::{BTreeMap, HashMap, HashSet};

use serde::{Deserialize, Serialize};

use crate::onnx::{self, attr_int, data_type, node, ModelProto, NodeProto, TensorProto};
use mimic_common::cpu::Int8Weights;

/// Bumped whenever quantised graphs change for the same ranges (what is quantised, how), so
/// that cached quantised graphs are not reused across versions.
pub const QUANTIZER_VERSION: u32 = 2;

/// Share of the quantisable convolutions' multiply-adds, at the end of the graph, left float.
pub const FLOAT_TAIL_MAC_SHARE: f64 = 0.02;

/// Percentile of |x| that sets an activation's range.
pub const PERCENTILE: f64 = 99.999;
/// Histogram bins of |x| per activation tensor.
pub const HISTOGRAM_BINS: usize = 2048;

/// Operators a convolution's result may pass through on its way to a graph output and still be
/// a head (kept float).
const HEAD_PATH_OPS: [&str; 8] = ["Transpose", "Reshape", "Sigmoid", "Identity", "Clip", "Relu", "Flatten", "Squeeze"];

/// Calibrated range of one activation tensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TensorRange {
    pub min: f32,
    pub max: f32,
    /// Values of the tensor in one run of the model, which sizes the layers around it (0 in
    /// files written before it was recorded: those are refused as stale).
    #[serde(default)]
    pub elements: u64,
}

/// Activation ranges of one model, as `mimic models calibrate` writes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The model's label (file name or bundle entry), for people reading the file.
    pub model: String,
    /// sha256 of the `.tflite` the ranges belong to.
    pub tflite_sha256: String,
    /// Converter version whose tensor names the ranges use.
    pub converter_version: u32,
    pub percentile: f64,
    /// Model inputs the ranges were computed from.
    pub samples: usize,
    /// Where the inputs came from (images, command).
    pub source: String,
    pub ranges: BTreeMap<String, TensorRange>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum QuantizeError {
    #[error("no calibrated range for tensor {0} (calibrated with another model or converter version?)")]
    MissingRange(String),
    #[error("tensor {tensor}: {what}")]
    Invalid { tensor: String, what: String },
    #[error("no convolution in the graph can be quantised")]
    NothingToQuantize,
    #[error(
        "tensor {0}: the calibration has no element count (written by an older `mimic models calibrate`: run it again)"
    )]
    NoElementCount(String),
}

/// What [`quantize`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QuantizeSummary {
    pub convolutions: usize,
    /// Convolutions left float (heads, weights that are graph inputs, the low-resolution tail).
    pub float_convolutions: usize,
    /// Of those, the tail's (see the module docs).
    pub tail_convolutions: usize,
    pub activations: usize,
    pub activations_removed: usize,
}

/// One convolution to quantise and the tensors around it.
#[derive(Debug, Clone)]
struct ConvPlan {
    node: usize,
    /// NHWC tensor the convolution reads (before its layout Transpose).
    input: String,
    /// Tensor quantised as its result (after activation and layout Transpose).
    output: String,
}

struct GraphIndex {
    producer: HashMap<String, usize>,
    consumers: HashMap<String, Vec<usize>>,
    initializers: HashSet<String>,
    graph_inputs: HashSet<String>,
    graph_outputs: HashSet<String>,
}

impl GraphIndex {
    fn new(g: &onnx::GraphProto) -> Self {
        let mut producer = HashMap::new();
        let mut consumers: HashMap<String, Vec<usize>> = HashMap::new();
        for (i, n) in g.node.iter().enumerate() {
            for o in &n.output {
                producer.insert(o.clone(), i);
            }
            for x in n.input.iter().filter(|x| !x.is_empty()) {
                consumers.entry(x.clone()).or_default().push(i);
            }
        }
        Self {
            producer,
            consumers,
            initializers: g.initializer.iter().map(|t| t.name.clone()).collect(),
            graph_inputs: g.input.iter().map(|v| v.name.clone()).collect(),
            graph_outputs: g.output.iter().map(|v| v.name.clone()).collect(),
        }
    }

    fn consumers(&self, t: &str) -> &[usize] {
        self.consumers.get(t).map_or(&[], Vec::as_slice)
    }

    /// The single consumer of `t` when it has exactly one and `t` is not a graph output.
    fn only_consumer(&self, t: &str) -> Option<usize> {
        match self.consumers(t) {
            [c] if !self.graph_outputs.contains(t) => Some(*c),
            _ => None,
        }
    }

    /// Whether `t` reaches a graph output through [`HEAD_PATH_OPS`] only.
    fn reaches_output(&self, g: &onnx::GraphProto, t: &str) -> bool {
        let mut stack = vec![t.to_string()];
        let mut seen = HashSet::new();
        while let Some(t) = stack.pop() {
            if self.graph_outputs.contains(&t) {
                return true;
            }
            if !seen.insert(t.clone()) {
                continue;
            }
            for &c in self.consumers(&t) {
                let n = &g.node[c];
                if HEAD_PATH_OPS.contains(&n.op_type.as_str()) {
                    stack.extend(n.output.iter().cloned());
                }
            }
        }
        false
    }
}

fn is_layout_transpose(n: &NodeProto, perm: [i64; 4]) -> bool {
    n.op_type == "Transpose" && n.attribute.iter().any(|a| a.name == "perm" && a.ints == perm)
}

fn is_activation(n: &NodeProto) -> bool {
    n.op_type == "Relu" || n.op_type == "Clip"
}

/// What to quantise: the convolutions, and the other tensors around integer-capable operators
/// (Add inputs and results, Resize results), so that ONNX Runtime finds QLinearAdd groups and
/// keeps the data in uint8 between layers.
struct Plan {
    convs: Vec<ConvPlan>,
    float_convs: usize,
    /// Activation tensors quantised besides the convolutions' inputs and results.
    others: Vec<String>,
    /// Relu / Clip nodes made redundant by the quantisation of the tensor after them.
    activations: Vec<usize>,
}

/// A node's result as the next layer reads it: through a fused Relu / Clip that is its only
/// reader (returned, to be dropped) and the NCHW -> NHWC Transpose.
fn layer_result(g: &onnx::GraphProto, ix: &GraphIndex, n: usize) -> (String, Option<usize>) {
    let mut out = g.node[n].output[0].clone();
    let mut activation = None;
    if let Some(a) = ix.only_consumer(&out).filter(|&a| is_activation(&g.node[a])) {
        activation = Some(a);
        out = g.node[a].output[0].clone();
    }
    if let Some(t) = ix.only_consumer(&out).filter(|&t| is_layout_transpose(&g.node[t], [0, 2, 3, 1])) {
        out = g.node[t].output[0].clone();
    }
    (out, activation)
}

/// The quantisation plan; nodes from index `float_from` on stay float.
fn plan(g: &onnx::GraphProto, float_from: usize) -> Plan {
    let ix = GraphIndex::new(g);
    let mut convs = Vec::new();
    let mut float_convs = 0;
    let mut activations = Vec::new();
    for (i, n) in g.node.iter().enumerate().filter(|(_, n)| n.op_type == "Conv") {
        if i >= float_from {
            float_convs += 1;
            continue;
        }
        let weight = n.input.get(1).map(String::as_str).unwrap_or("");
        let own_constant =
            |t: &str| ix.initializers.contains(t) && !ix.graph_inputs.contains(t) && ix.consumers(t).len() == 1;
        // A weight shared by two nodes would be quantised twice under one name.
        let quantisable = own_constant(weight)
            && n.input.get(2).is_none_or(|b| b.is_empty() || own_constant(b))
            && !ix.reaches_output(g, &n.output[0]);
        if !quantisable {
            float_convs += 1;
            continue;
        }
        // Input: the tensor the previous layer wrote, looking through the NHWC -> NCHW Transpose
        // and a spatial Pad (which ONNX Runtime folds into the convolution when nothing sits
        // between them).
        let mut input = n.input[0].clone();
        for _ in 0..2 {
            match ix.producer.get(&input).map(|&p| &g.node[p]) {
                Some(t)
                    if ix.only_consumer(&input).is_some()
                        && (is_layout_transpose(t, [0, 3, 1, 2]) || t.op_type == "Pad") =>
                {
                    input = t.input[0].clone()
                }
                _ => break,
            }
        }
        let (output, activation) = layer_result(g, &ix, i);
        activations.extend(activation);
        convs.push(ConvPlan { node: i, input, output });
    }
    let mut others = Vec::new();
    for (i, n) in g.node.iter().enumerate().take(float_from) {
        let float_activation = |t: &String| !t.is_empty() && !ix.initializers.contains(t);
        match n.op_type.as_str() {
            "Add" if n.input.iter().all(float_activation) && !ix.reaches_output(g, &n.output[0]) => {
                others.extend(n.input.iter().cloned());
                let (out, activation) = layer_result(g, &ix, i);
                activations.extend(activation);
                others.push(out);
            }
            "Resize" if !ix.reaches_output(g, &n.output[0]) => others.push(layer_result(g, &ix, i).0),
            _ => {}
        }
    }
    activations.sort_unstable();
    activations.dedup();
    Plan { convs, float_convs, others, activations }
}

impl Plan {
    /// Every activation tensor to quantise, in first-use order, without repeats.
    fn tensors(&self) -> Vec<String> {
        let mut seen = HashSet::new();
        self.convs
            .iter()
            .flat_map(|p| [p.input.clone(), p.output.clone()])
            .chain(self.others.iter().cloned())
            .filter(|t| seen.insert(t.clone()))
            .collect()
    }
}

/// The first node of the float tail: of `macs` (each convolution's node index and
/// multiply-adds, in graph order), the earliest of the last ones whose multiply-adds together
/// stay within `share` of all; `usize::MAX` when not even the last one fits.
pub fn float_tail_start(macs: &[(usize, f64)], share: f64) -> usize {
    let budget = share * macs.iter().map(|(_, m)| m).sum::<f64>();
    let mut tail = 0.0;
    let mut start = usize::MAX;
    for &(node, m) in macs.iter().rev() {
        if tail + m > budget {
            break;
        }
        tail += m;
        start = node;
    }
    start
}

/// Each planned convolution's node index and multiply-adds (result elements x weights per
/// result), from the calibration's element counts.
fn conv_macs(
    g: &onnx::GraphProto,
    convs: &[ConvPlan],
    ranges: &BTreeMap<String, TensorRange>,
) -> Result<Vec<(usize, f64)>, QuantizeError> {
    let weights: HashMap<&str, &TensorProto> = g.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
    convs
        .iter()
        .map(|p| {
            let r = ranges.get(&p.output).ok_or_else(|| QuantizeError::MissingRange(p.output.clone()))?;
            if r.elements == 0 {
                return Err(QuantizeError::NoElementCount(p.output.clone()));
            }
            let w = weights.get(g.node[p.node].input[1].as_str()).map_or(&[][..], |w| &w.dims[..]);
            let per_result: i64 = w.iter().skip(1).product();
            Ok((p.node, r.elements as f64 * per_result as f64))
        })
        .collect()
}

/// The activation tensors [`quantize`] needs ranges for, in graph order, without repeats.
pub fn calibration_tensors(model: &ModelProto) -> Vec<String> {
    model.graph.as_ref().map(|g| plan(g, usize::MAX).tensors()).unwrap_or_default()
}

/// The model with `tensors` added as float outputs after its own (for calibration runs).
pub fn with_extra_outputs(model: &ModelProto, tensors: &[String]) -> ModelProto {
    let mut m = model.clone();
    if let Some(g) = &mut m.graph {
        let existing: HashSet<String> = g.output.iter().map(|o| o.name.clone()).collect();
        for t in tensors.iter().filter(|t| !existing.contains(*t)) {
            let mut v = onnx::value_info_f32(t, &[]);
            if let Some(tt) = v.r#type.as_mut().and_then(|t| t.tensor_type.as_mut()) {
                tt.shape = None;
            }
            g.output.push(v);
        }
    }
    m
}

/// uint8 affine parameters for a range, as ONNX Runtime's quantiser derives them: the range
/// widened to hold 0, 255 steps, zero point rounded and clamped.
pub fn uint8_params(r: TensorRange) -> (f32, u8) {
    let lo = r.min.min(0.0);
    let hi = r.max.max(0.0);
    if hi <= lo {
        return (1.0, 0);
    }
    let scale = (hi - lo) / 255.0;
    let zero = (-lo / scale).round().clamp(0.0, 255.0) as u8;
    (scale, zero)
}

/// Symmetric per-output-channel int8 weights: (values, one scale per channel). `w` is laid out
/// with the output channel first (ONNX Conv's OIHW).
pub fn int8_per_channel(w: &[f32], channels: usize) -> (Vec<i8>, Vec<f32>) {
    let per = w.len() / channels.max(1);
    let mut q = Vec::with_capacity(w.len());
    let mut scales = Vec::with_capacity(channels);
    for c in w.chunks(per.max(1)) {
        let amax = c.iter().fold(0f32, |m, v| m.max(v.abs()));
        let s = if amax > 0.0 { amax / 127.0 } else { 1.0 };
        scales.push(s);
        q.extend(c.iter().map(|v| (v / s).round().clamp(-127.0, 127.0) as i8));
    }
    (q, scales)
}

/// The quantised weights and their zero points as `weights` stores them: int8 around 0, or the
/// same levels as uint8 around 128.
fn weight_tensors(name: &str, dims: &[i64], q: &[i8], weights: Int8Weights) -> (TensorProto, TensorProto) {
    let channels = [dims.first().copied().unwrap_or(1)];
    let zeros = channels[0].max(1) as usize;
    let (q_name, zero_name) = (format!("{name}_q"), format!("{name}_zero"));
    match weights {
        Int8Weights::Signed => {
            (onnx::tensor_i8(&q_name, dims, q), onnx::tensor_i8(&zero_name, &channels, &vec![0; zeros]))
        }
        Int8Weights::Unsigned => {
            let u: Vec<u8> = q.iter().map(|&v| (i16::from(v) + 128) as u8).collect();
            (onnx::tensor_u8(&q_name, dims, &u), onnx::tensor_u8(&zero_name, &channels, &vec![128; zeros]))
        }
    }
}

fn f32_values(t: &TensorProto) -> Result<Vec<f32>, QuantizeError> {
    if t.data_type != data_type::FLOAT {
        return Err(QuantizeError::Invalid { tensor: t.name.clone(), what: format!("data type {}", t.data_type) });
    }
    if !t.float_data.is_empty() {
        return Ok(t.float_data.clone());
    }
    if !t.raw_data.len().is_multiple_of(4) {
        return Err(QuantizeError::Invalid { tensor: t.name.clone(), what: "raw data not a float32 array".into() });
    }
    Ok(crate::densify::f32_bytes(&t.raw_data))
}

/// Adds `q` (named `{name}_q`), its scales `{name}_scale` and `zero` (`{name}_zero`) to `inits`;
/// returns the DequantizeLinear along axis 0 (output channels) that writes `{name}_dq`.
fn per_channel_dequantize(
    name: &str,
    q: TensorProto,
    scales: &[f32],
    zero: TensorProto,
    inits: &mut Vec<TensorProto>,
) -> NodeProto {
    let scale = format!("{name}_scale");
    let dq = node(
        "DequantizeLinear",
        &[&q.name, &scale, &zero.name],
        &[&format!("{name}_dq")],
        vec![attr_int("axis", 0)],
        &format!("{name}_dequantize"),
    );
    inits.push(onnx::tensor_f32(&scale, &[scales.len() as i64], scales));
    inits.push(q);
    inits.push(zero);
    dq
}

/// Rewrites a float graph into QDQ form with the given activation ranges and weight range (see
/// the module docs; [`Int8Weights`] for which range a CPU needs).
pub fn quantize(
    model: &mut ModelProto,
    ranges: &BTreeMap<String, TensorRange>,
    weights: Int8Weights,
) -> Result<QuantizeSummary, QuantizeError> {
    let Some(g) = model.graph.as_mut() else { return Err(QuantizeError::NothingToQuantize) };
    let whole = plan(g, usize::MAX);
    let float_from = float_tail_start(&conv_macs(g, &whole.convs, ranges)?, FLOAT_TAIL_MAC_SHARE);
    let plan = plan(g, float_from);
    let tail_convolutions = plan.float_convs - whole.float_convs;
    let (plans, float_convolutions) = (&plan.convs, plan.float_convs);
    if plans.is_empty() {
        return Err(QuantizeError::NothingToQuantize);
    }
    // Activation quantisation parameters, once per tensor.
    let mut params: BTreeMap<String, (f32, u8)> = BTreeMap::new();
    for t in &plan.tensors() {
        let r = ranges.get(t).ok_or_else(|| QuantizeError::MissingRange(t.clone()))?;
        if !(r.min.is_finite() && r.max.is_finite() && r.min <= r.max) {
            return Err(QuantizeError::Invalid { tensor: t.clone(), what: format!("range {r:?}") });
        }
        params.insert(t.clone(), uint8_params(*r));
    }

    let mut inits: HashMap<String, usize> = HashMap::new();
    for (i, t) in g.initializer.iter().enumerate() {
        inits.insert(t.name.clone(), i);
    }
    let mut new_inits: Vec<TensorProto> = Vec::new();
    let mut dropped_inits: HashSet<String> = HashSet::new();
    // Nodes to insert before node i (weight / bias dequantisation) and after node i (activation
    // Q/DQ); the activation nodes dropped.
    let mut before: HashMap<usize, Vec<NodeProto>> = HashMap::new();
    let removed: HashSet<usize> = plan.activations.iter().copied().collect();

    for p in plans {
        let conv = &g.node[p.node];
        let w_name = conv.input[1].clone();
        let w = &g.initializer[inits[&w_name]];
        let channels = *w.dims.first().ok_or_else(|| QuantizeError::Invalid {
            tensor: w_name.clone(),
            what: "weights without dimensions".into(),
        })? as usize;
        let (wq, w_scales) = int8_per_channel(&f32_values(w)?, channels);
        let c = [channels as i64];
        let (w_q, w_zero) = weight_tensors(&w_name, &w.dims, &wq, weights);
        let mut dq = vec![per_channel_dequantize(&w_name, w_q, &w_scales, w_zero, &mut new_inits)];
        dropped_inits.insert(w_name.clone());

        if let Some(b_name) = conv.input.get(2).filter(|b| !b.is_empty()).cloned() {
            let b = f32_values(&g.initializer[inits[&b_name]])?;
            if b.len() != channels {
                return Err(QuantizeError::Invalid {
                    tensor: b_name,
                    what: format!("{} bias values for {channels} channels", b.len()),
                });
            }
            let x_scale = params[&p.input].0;
            let b_scales: Vec<f32> = w_scales.iter().map(|s| s * x_scale).collect();
            let bq: Vec<i32> = b
                .iter()
                .zip(&b_scales)
                .map(|(v, s)| (*v as f64 / *s as f64).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32)
                .collect();
            dq.push(per_channel_dequantize(
                &b_name,
                onnx::tensor_i32(&format!("{b_name}_q"), &c, &bq),
                &b_scales,
                onnx::tensor_i32(&format!("{b_name}_zero"), &c, &vec![0; channels]),
                &mut new_inits,
            ));
            dropped_inits.insert(b_name);
        }
        before.insert(p.node, dq);
    }

    // Rewire the convolutions to their dequantised weights, and past the dropped activations.
    for p in plans {
        let conv = &mut g.node[p.node];
        conv.input[1] = format!("{}_dq", conv.input[1]);
        if let Some(b) = conv.input.get_mut(2).filter(|b| !b.is_empty()) {
            *b = format!("{b}_dq");
        }
    }
    // A dropped activation's producer writes the activation's result instead.
    for &a in &plan.activations {
        let (input, output) = (g.node[a].input[0].clone(), g.node[a].output[0].clone());
        if let Some(n) = g.node.iter_mut().find(|n| n.output.first() == Some(&input)) {
            n.output[0] = output;
        }
    }

    // Q/DQ after each quantised activation's producer; its readers take the dequantised tensor.
    let mut after: HashMap<Option<usize>, Vec<NodeProto>> = HashMap::new();
    let producers: HashMap<String, usize> = g
        .node
        .iter()
        .enumerate()
        .filter(|(i, _)| !removed.contains(i))
        .flat_map(|(i, n)| n.output.iter().map(move |o| (o.clone(), i)))
        .collect();
    for (t, (scale, zero)) in &params {
        let (q, dq) = (format!("{t}_q"), format!("{t}_dq"));
        let (s, z) = (format!("{t}_scale"), format!("{t}_zero"));
        new_inits.push(onnx::tensor_f32(&s, &[], &[*scale]));
        new_inits.push(onnx::tensor_u8(&z, &[], &[*zero]));
        let producer = producers.get(t).copied();
        if producer.is_none() && !g.input.iter().any(|v| &v.name == t) {
            return Err(QuantizeError::Invalid { tensor: t.clone(), what: "no producer and not a graph input".into() });
        }
        let nodes = after.entry(producer).or_default();
        nodes.push(node("QuantizeLinear", &[t, &s, &z], &[&q], vec![], &format!("{t}_quantize")));
        nodes.push(node("DequantizeLinear", &[&q, &s, &z], &[&dq], vec![], &format!("{t}_dequantize")));
        for (i, n) in g.node.iter_mut().enumerate() {
            if removed.contains(&i) {
                continue;
            }
            for x in n.input.iter_mut().filter(|x| *x == t) {
                *x = dq.clone();
            }
        }
    }

    let old = std::mem::take(&mut g.node);
    let mut nodes = after.remove(&None).unwrap_or_default();
    for (i, n) in old.into_iter().enumerate() {
        if removed.contains(&i) {
            continue;
        }
        nodes.extend(before.remove(&i).unwrap_or_default());
        nodes.push(n);
        nodes.extend(after.remove(&Some(i)).unwrap_or_default());
    }
    g.node = nodes;
    g.initializer.retain(|t| !dropped_inits.contains(&t.name));
    g.initializer.extend(new_inits);
    Ok(QuantizeSummary {
        convolutions: plans.len(),
        float_convolutions,
        tail_convolutions,
        activations: params.len(),
        activations_removed: plan.activations.len(),
    })
}

/// Percentile ranges over calibration runs, in two passes over the same inputs: first each
/// tensor's minimum, maximum and largest |x|; then a histogram of |x| on [0, largest].
#[derive(Debug, Clone)]
pub struct RangeCollector {
    names: Vec<String>,
    min: Vec<f32>,
    max: Vec<f32>,
    abs_max: Vec<f32>,
    /// Values per run (the largest seen).
    elements: Vec<u64>,
    histograms: Option<Vec<Vec<u64>>>,
}

impl RangeCollector {
    pub fn new(names: Vec<String>) -> Self {
        let n = names.len();
        Self {
            names,
            min: vec![f32::INFINITY; n],
            max: vec![f32::NEG_INFINITY; n],
            abs_max: vec![0.0; n],
            elements: vec![0; n],
            histograms: None,
        }
    }

    /// Pass 1: one run's values of every tensor, in `names` order.
    pub fn observe_extent(&mut self, values: &[&[f32]]) {
        for (k, v) in values.iter().enumerate().take(self.names.len()) {
            self.elements[k] = self.elements[k].max(v.len() as u64);
            // Eight lanes with compare-and-select, which the compiler vectorises (f32::min does
            // not vectorise); non-finite values are skipped.
            let mut lo = [f32::INFINITY; 8];
            let mut hi = [f32::NEG_INFINITY; 8];
            let chunks = v.chunks_exact(8);
            let tail = chunks.remainder();
            for c in chunks {
                for i in 0..8 {
                    let x = if c[i].is_finite() { c[i] } else { lo[i] };
                    lo[i] = if x < lo[i] { x } else { lo[i] };
                    let x = if c[i].is_finite() { c[i] } else { hi[i] };
                    hi[i] = if x > hi[i] { x } else { hi[i] };
                }
            }
            for &x in tail.iter().filter(|x| x.is_finite()) {
                lo[0] = lo[0].min(x);
                hi[0] = hi[0].max(x);
            }
            self.min[k] = lo.iter().fold(self.min[k], |a, &b| a.min(b));
            self.max[k] = hi.iter().fold(self.max[k], |a, &b| a.max(b));
            if self.min[k] <= self.max[k] {
                self.abs_max[k] = self.min[k].abs().max(self.max[k].abs());
            }
        }
    }

    /// Pass 2: the same runs again, into the |x| histograms.
    pub fn observe_histogram(&mut self, values: &[&[f32]]) {
        let n = self.names.len();
        let hist = self.histograms.get_or_insert_with(|| vec![vec![0; HISTOGRAM_BINS]; n]);
        for (k, v) in values.iter().enumerate().take(n) {
            let top = self.abs_max[k];
            if top <= 0.0 {
                hist[k][0] += v.len() as u64;
                continue;
            }
            let per_bin = HISTOGRAM_BINS as f32 / top;
            for &x in v.iter().filter(|x| x.is_finite()) {
                let b = ((x.abs() * per_bin) as usize).min(HISTOGRAM_BINS - 1);
                hist[k][b] += 1;
            }
        }
    }

    /// Ranges: (-t, t) clipped to the observed extent, t the left edge of the bin where the
    /// cumulative share of |x| first reaches `percentile` (ONNX Runtime's rule). Tensors never
    /// seen are left out.
    pub fn ranges(&self, percentile: f64) -> BTreeMap<String, TensorRange> {
        let mut out = BTreeMap::new();
        for (k, name) in self.names.iter().enumerate() {
            if self.min[k] > self.max[k] {
                continue;
            }
            let t = match self.histograms.as_ref().map(|h| &h[k]) {
                Some(h) => {
                    let total: u64 = h.iter().sum();
                    let want = percentile / 100.0;
                    let mut cum = 0u64;
                    let idx = h
                        .iter()
                        .position(|c| {
                            cum += c;
                            total > 0 && cum as f64 / total as f64 >= want
                        })
                        .unwrap_or(HISTOGRAM_BINS - 1);
                    idx as f32 * self.abs_max[k] / HISTOGRAM_BINS as f32
                }
                None => self.abs_max[k],
            };
            out.insert(
                name.clone(),
                TensorRange { min: (-t).max(self.min[k]), max: t.min(self.max[k]), elements: self.elements[k] },
            );
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uint8_params_hold_zero_and_span_the_range() {
        let (s, z) = uint8_params(TensorRange { min: 0.0, max: 6.0, elements: 1 });
        assert_eq!(z, 0);
        assert!((s * 255.0 - 6.0).abs() < 1e-6);
        let (s, z) = uint8_params(TensorRange { min: -1.0, max: 3.0, elements: 1 });
        assert_eq!(z, 64);
        assert!((s - 4.0 / 255.0).abs() < 1e-7);
        // A range that excludes 0 is widened to it.
        let (s, z) = uint8_params(TensorRange { min: 2.0, max: 5.1, elements: 1 });
        assert_eq!(z, 0);
        assert!((s * 255.0 - 5.1).abs() < 1e-5);
        assert_eq!(uint8_params(TensorRange { min: 0.0, max: 0.0, elements: 1 }), (1.0, 0));
    }

    #[test]
    fn the_float_tail_is_the_last_convolutions_within_the_share() {
        // Node index, multiply-adds: 1000 in all.
        let macs = [(3, 600.0), (9, 300.0), (15, 60.0), (20, 25.0), (24, 10.0), (30, 5.0)];
        assert_eq!(float_tail_start(&macs, 0.02), 24, "20 of 1000: 5 + 10 fit, 25 more do not");
        assert_eq!(float_tail_start(&macs, 0.04), 20, "40 = 25 + 10 + 5");
        assert_eq!(float_tail_start(&macs, 0.0), usize::MAX, "nothing fits in 0");
        assert_eq!(float_tail_start(&macs, 1.0), 3, "everything fits in all");
        assert_eq!(float_tail_start(&[], 0.02), usize::MAX);
    }

    #[test]
    fn per_channel_weights_round_within_half_a_step() {
        let w = [0.5f32, -1.0, 0.25, 0.0, 0.0, 0.0, 3.0, 1.5, -0.01];
        let (q, s) = int8_per_channel(&w, 3);
        assert_eq!(s.len(), 3);
        assert_eq!(&q[0..3], &[64, -127, 32]);
        assert_eq!(&q[3..6], &[0, 0, 0]);
        assert_eq!(s[1], 1.0, "an all-zero channel gets scale 1, not 0");
        for (c, chunk) in w.chunks(3).enumerate() {
            for (k, v) in chunk.iter().enumerate() {
                assert!((q[c * 3 + k] as f32 * s[c] - v).abs() <= s[c] / 2.0 + 1e-7);
            }
        }
        // Unsigned weights hold the same levels around 128.
        let (u, zero) = weight_tensors("w", &[3, 3], &q, Int8Weights::Unsigned);
        assert_eq!(&u.raw_data[0..3], &[192, 1, 160]);
        assert_eq!(zero.raw_data, vec![128; 3]);
        let (i, zero) = weight_tensors("w", &[3, 3], &q, Int8Weights::Signed);
        assert_eq!(i.raw_data[0..3], [64u8, (-127i8) as u8, 32]);
        assert_eq!(zero.raw_data, vec![0; 3]);
    }

    #[test]
    fn percentile_range_cuts_the_rare_outlier_and_keeps_the_sign() {
        let names = vec!["relu".to_string(), "signed".to_string()];
        let mut c = RangeCollector::new(names);
        // 1e6 values in [0, 1) plus one outlier at 100 (a share of 1e-6, under 1 - 99.999%).
        let relu: Vec<f32> = (0..1_000_000).map(|i| (i % 1000) as f32 / 1000.0).chain([100.0]).collect();
        let signed: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) / 100.0).collect();
        c.observe_extent(&[&relu, &signed]);
        c.observe_histogram(&[&relu, &signed]);
        let r = c.ranges(PERCENTILE);
        assert_eq!(r["relu"].min, 0.0, "clipped to the observed minimum");
        assert!(r["relu"].max > 0.95 && r["relu"].max < 1.1, "{:?}", r["relu"]);
        // Few values: the percentile is the top bin, so the range is (nearly) the extent.
        assert!(r["signed"].min <= -4.9 && r["signed"].max >= 4.9, "{:?}", r["signed"]);
        let full = c.ranges(100.0);
        assert!(full["relu"].max > 99.0);
    }
}
