//! TFLite -> ONNX graph conversion.
//!
//! Layout: every tensor keeps its TFLite (NHWC) layout and axis numbering, so the graph's inputs
//! and outputs match MediaPipe's tensors. Operators that ONNX defines on NCHW (Conv, MaxPool,
//! Resize, DepthToSpace) are wrapped in Transpose pairs; ONNX Runtime's transpose optimiser
//! cancels the back-to-back pairs between consecutive layers at session creation.
//!
//! Constants: DEQUANTIZE (float16 weights) and DENSIFY (sparse weights) are evaluated here and
//! become float32 initialisers; filters are re-laid out to ONNX's OIHW at import.
//!
//! Speed: ONNX Runtime's CPU speed on these models comes from its blocked-channel (NCHWc)
//! layout, which covers Conv, MaxPool, Add, Relu, Concat and Resize but not Pad or PRelu. PRELU
//! and channel-only PAD are therefore written as the equivalent depthwise / 1x1 convolutions
//! (exact: see `prelu_as_convs`, `channel_pad_as_conv`); narrow convolutions are kept out of it
//! ([`NARROW_CONV_CHANNELS`]). Tried and not kept (no gain measured
//! under ORT 1.31.1): Relu6 after Add as 6-Relu(6-Relu(x)) with depthwise 1x1 convolutions
//! (slower, and inexact), widening 8- and 24-channel tensors to the 16-channel block, folding
//! spatial PADs into the following convolutions' pads. [`prune_to_outputs`] drops outputs a
//! caller never reads (pose_landmark's segmentation mask is half of that model).
//!
//! Anything the converter does not implement exactly — an operator, an option value, a quantised
//! activation — is an error naming the operator, the option and the model, never a guess.

use std::collections::{HashMap, HashSet};

use crate::densify::{f16_bytes_to_f32, f32_bytes, sparse_to_dense};
use crate::onnx::{self, attr_float, attr_int, attr_ints, attr_str, node, NodeProto};
use crate::tflite::{self, op, Activation, Options, Padding, TensorType};

/// Bumped whenever converted graphs change, so cached conversions are not reused across versions.
pub const CONVERTER_VERSION: u32 = 4;

#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error("{model}: {source}")]
    Flatbuffer { model: String, source: tflite::FlatbufferError },
    #[error("{model}: operator #{index} {op}: unsupported {what}")]
    Unsupported { model: String, index: usize, op: String, what: String },
    #[error("{model}: operator #{index} {op}: {what}")]
    Invalid { model: String, index: usize, op: String, what: String },
    #[error("{model}: {what}")]
    Model { model: String, what: String },
}

/// Parses and converts a `.tflite` file's bytes; `model` names it in errors.
pub fn convert_tflite(bytes: &[u8], model: &str) -> Result<onnx::ModelProto, ConvertError> {
    let parsed = tflite::parse(bytes).map_err(|source| ConvertError::Flatbuffer { model: model.into(), source })?;
    convert(&parsed, model)
}

/// Operator names and counts of a parsed model, in first-use order.
pub fn operator_counts(m: &tflite::Model) -> Vec<(String, usize)> {
    let mut out: Vec<(String, usize)> = Vec::new();
    for o in &m.operators {
        let name = match (&o.custom_code, o.code) {
            (Some(c), op::CUSTOM) => format!("CUSTOM({c})"),
            _ => op::name(o.code),
        };
        match out.iter_mut().find(|(n, _)| *n == name) {
            Some((_, c)) => *c += 1,
            None => out.push((name, 1)),
        }
    }
    out
}

/// A constant evaluated at import (float32, TFLite layout).
#[derive(Clone, Debug)]
struct Const {
    shape: Vec<i64>,
    values: Vec<f32>,
}

struct Ctx<'m> {
    m: &'m tflite::Model,
    model: String,
    index: usize,
    op_name: String,
    nodes: Vec<NodeProto>,
    initializers: Vec<onnx::TensorProto>,
    folded: HashMap<usize, Const>,
    emitted: HashSet<usize>,
    fresh: usize,
    boundary: HashMap<usize, String>,
    /// Initialisers also declared as graph inputs (see [`NARROW_CONV_CHANNELS`]).
    overridable: Vec<onnx::ValueInfoProto>,
}

pub fn convert(m: &tflite::Model, model: &str) -> Result<onnx::ModelProto, ConvertError> {
    let mut boundary = HashMap::new();
    let mut used_names = HashSet::new();
    for &i in m.inputs.iter().chain(&m.outputs) {
        let name = &m.tensors[i].name;
        let name =
            if name.is_empty() || !used_names.insert(name.clone()) { format!("tensor_{i}") } else { name.clone() };
        boundary.insert(i, name);
    }
    let mut cx = Ctx {
        m,
        model: model.into(),
        index: 0,
        op_name: String::new(),
        nodes: Vec::new(),
        initializers: Vec::new(),
        folded: HashMap::new(),
        emitted: HashSet::new(),
        fresh: 0,
        boundary,
        overridable: Vec::new(),
    };
    for &i in &m.inputs {
        let t = &m.tensors[i];
        if t.dtype != TensorType::Float32 || t.quantization.is_some() {
            return Err(ConvertError::Model {
                model: model.into(),
                what: format!("input {} is {} (only float32 inputs are supported)", t.name, t.dtype),
            });
        }
    }
    for (index, o) in m.operators.iter().enumerate() {
        cx.index = index;
        cx.op_name = match (&o.custom_code, o.code) {
            (Some(c), op::CUSTOM) => format!("CUSTOM({c})"),
            _ => op::name(o.code),
        };
        cx.convert_op(o)?;
    }
    let mut graph_inputs = Vec::new();
    for &i in &m.inputs {
        graph_inputs.push(onnx::value_info_f32(&cx.boundary[&i], &shape_i64(&m.tensors[i].shape)));
    }
    graph_inputs.append(&mut cx.overridable);
    let mut graph_outputs = Vec::new();
    for &i in &m.outputs {
        let name = cx.boundary[&i].clone();
        if cx.folded.contains_key(&i) || m.tensors[i].data.is_some() {
            // A constant output still needs a node producing the boundary name.
            let c = cx.const_name(i)?;
            cx.nodes.push(node("Identity", &[&c], &[&name], vec![], "const_output"));
        }
        let t = &m.tensors[i];
        if t.dtype != TensorType::Float32 {
            return Err(ConvertError::Model {
                model: model.into(),
                what: format!("output {} is {} (only float32 outputs are supported)", t.name, t.dtype),
            });
        }
        graph_outputs.push(onnx::value_info_f32(&name, &shape_i64(&t.shape)));
    }
    Ok(onnx::ModelProto {
        ir_version: onnx::IR_VERSION,
        opset_import: vec![onnx::OperatorSetIdProto { domain: String::new(), version: onnx::OPSET }],
        producer_name: "mimic-vision".into(),
        producer_version: format!("converter {CONVERTER_VERSION}"),
        doc_string: format!("converted from {model}"),
        graph: Some(onnx::GraphProto {
            node: cx.nodes,
            name: model.into(),
            initializer: cx.initializers,
            input: graph_inputs,
            output: graph_outputs,
            ..Default::default()
        }),
    })
}

/// Keeps only the graph outputs at positions `keep` (indices into the model's outputs, i.e.
/// MediaPipe's output order) and the nodes and initialisers that compute them: dead-node
/// elimination for callers that never read some outputs (pose_landmark's segmentation mask costs
/// about half of that model). The kept outputs are computed by the very same nodes as in the
/// full graph. Fails on an empty or out-of-range selection.
pub fn prune_to_outputs(model: &mut onnx::ModelProto, keep: &[usize]) -> Result<(), String> {
    let graph = model.graph.as_mut().ok_or("model has no graph")?;
    let count = graph.output.len();
    if keep.is_empty() {
        return Err("no outputs selected".into());
    }
    if let Some(&bad) = keep.iter().find(|&&k| k >= count) {
        return Err(format!("output index {bad} out of range (the model has {count} outputs)"));
    }
    let outputs: Vec<onnx::ValueInfoProto> =
        graph.output.iter().enumerate().filter(|(k, _)| keep.contains(k)).map(|(_, v)| v.clone()).collect();
    let mut needed: HashSet<String> = outputs.iter().map(|v| v.name.clone()).collect();
    // Nodes are in topological order: walking backwards sees every consumer before its producer.
    let mut live = vec![false; graph.node.len()];
    for (k, n) in graph.node.iter().enumerate().rev() {
        if n.output.iter().any(|o| needed.contains(o)) {
            live[k] = true;
            needed.extend(n.input.iter().filter(|i| !i.is_empty()).cloned());
        }
    }
    let mut k = 0;
    graph.node.retain(|_| {
        k += 1;
        live[k - 1]
    });
    let initializers: HashSet<String> = graph.initializer.iter().map(|t| t.name.clone()).collect();
    graph.initializer.retain(|t| needed.contains(&t.name));
    // An initialiser declared as a graph input too goes with it (else it would become a required
    // input without a value).
    graph.input.retain(|v| !initializers.contains(&v.name) || needed.contains(&v.name));
    graph.value_info.retain(|v| needed.contains(&v.name));
    graph.output = outputs;
    Ok(())
}

fn shape_i64(s: &[i32]) -> Vec<i64> {
    s.iter().map(|&d| d as i64).collect()
}

/// Convolutions with fewer output channels than this keep ONNX Runtime's plain NCHW kernels
/// instead of its blocked-channel (NCHWc) ones: their weights are also declared as graph inputs
/// (ONNX "overridable initialisers", which ORT's NCHWc pass leaves alone because they are not
/// constant; the session's inputs stay the model's own). Why: NCHWc pads channels to its block
/// (16 with AVX-512), so an 8-channel layer does twice the work plus a reorder on each side;
/// in pose_landmark's segmentation head at 256x256 that made ORT slower than TFLite (1 thread,
/// thread CPU time: 19.8 -> 15.3 ms for the full model; the other models unchanged).
pub const NARROW_CONV_CHANNELS: i64 = 16;

/// TFLite's padding for one spatial dimension: (output size, pad before, pad after).
/// SAME: out = ceil(in / stride), the total padding split with the odd pixel at the end
/// (tflite::ComputePaddingHeightWidth); VALID: no padding.
pub fn tflite_padding(padding: Padding, input: i64, filter: i64, stride: i64, dilation: i64) -> (i64, i64, i64) {
    let effective = (filter - 1) * dilation + 1;
    match padding {
        Padding::Same => {
            let out = (input + stride - 1) / stride;
            let total = ((out - 1) * stride + effective - input).max(0);
            (out, total / 2, total - total / 2)
        }
        Padding::Valid => ((input - effective + stride) / stride, 0, 0),
    }
}

impl Ctx<'_> {
    fn unsupported(&self, what: impl Into<String>) -> ConvertError {
        ConvertError::Unsupported {
            model: self.model.clone(),
            index: self.index,
            op: self.op_name.clone(),
            what: what.into(),
        }
    }
    fn invalid(&self, what: impl Into<String>) -> ConvertError {
        ConvertError::Invalid {
            model: self.model.clone(),
            index: self.index,
            op: self.op_name.clone(),
            what: what.into(),
        }
    }
    fn fresh(&mut self, what: &str) -> String {
        self.fresh += 1;
        format!("{what}_{}_{}", self.index, self.fresh)
    }
    fn node_name(&self) -> String {
        format!("{}_{}", self.op_name, self.index)
    }
    fn push(&mut self, op_type: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<onnx::AttributeProto>) {
        let name = format!("{}_{}", self.node_name(), self.nodes.len());
        self.nodes.push(node(op_type, inputs, outputs, attrs, &name));
    }

    fn tensor(&self, idx: i32) -> Result<&tflite::Tensor, ConvertError> {
        usize::try_from(idx)
            .ok()
            .and_then(|i| self.m.tensors.get(i))
            .ok_or_else(|| self.invalid(format!("missing tensor {idx}")))
    }
    /// ONNX value name of an activation tensor.
    fn act_name(&self, idx: usize) -> String {
        self.boundary.get(&idx).cloned().unwrap_or_else(|| format!("t{idx}"))
    }
    fn is_const(&self, idx: usize) -> bool {
        self.folded.contains_key(&idx) || self.m.tensors[idx].data.is_some()
    }

    /// A float constant (folded, or a float32/float16 buffer) in TFLite layout.
    fn constant(&self, idx: usize) -> Result<Const, ConvertError> {
        if let Some(c) = self.folded.get(&idx) {
            return Ok(c.clone());
        }
        let t = &self.m.tensors[idx];
        let Some(data) = &t.data else {
            return Err(self.unsupported(format!("non-constant tensor {} where a constant is required", t.name)));
        };
        if t.sparsity.is_some() {
            return Err(self.unsupported(format!("sparse tensor {} used outside DENSIFY", t.name)));
        }
        if t.quantization.is_some() {
            return Err(
                self.unsupported(format!("quantized constant {} ({}) used without DEQUANTIZE", t.name, t.dtype))
            );
        }
        let values = match t.dtype {
            TensorType::Float32 => f32_bytes(data),
            TensorType::Float16 => f16_bytes_to_f32(data),
            d => return Err(self.unsupported(format!("constant {} of type {d} where float is required", t.name))),
        };
        let shape = shape_i64(&t.shape);
        if values.len() as i64 != shape.iter().product::<i64>() {
            return Err(self.invalid(format!(
                "constant {} holds {} values for shape {:?}",
                t.name,
                values.len(),
                shape
            )));
        }
        Ok(Const { shape, values })
    }
    fn const_i32(&self, idx: i32) -> Result<Vec<i32>, ConvertError> {
        let t = self.tensor(idx)?;
        match (&t.data, t.dtype) {
            (Some(d), TensorType::Int32) => {
                Ok(d.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
            }
            (Some(d), TensorType::Int64) => {
                Ok(d.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8")) as i32).collect())
            }
            (None, _) => Err(self.unsupported(format!("non-constant parameter tensor {}", t.name))),
            (_, dt) => Err(self.unsupported(format!("parameter tensor {} of type {dt}", t.name))),
        }
    }
    /// Name of an initializer holding constant `idx` in TFLite layout (emitted once).
    fn const_name(&mut self, idx: usize) -> Result<String, ConvertError> {
        let name = format!("t{idx}");
        if self.emitted.insert(idx) {
            let c = self.constant(idx)?;
            self.initializers.push(onnx::tensor_f32(&name, &c.shape, &c.values));
        }
        Ok(name)
    }
    fn add_init_f32(&mut self, what: &str, dims: &[i64], values: &[f32]) -> String {
        let name = self.fresh(what);
        self.initializers.push(onnx::tensor_f32(&name, dims, values));
        name
    }
    fn add_init_i64(&mut self, what: &str, values: &[i64]) -> String {
        let name = self.fresh(what);
        self.initializers.push(onnx::tensor_i64(&name, &[values.len() as i64], values));
        name
    }

    /// ONNX name of an operator input: an initializer for constants, else the activation.
    fn input(&mut self, idx: i32) -> Result<String, ConvertError> {
        let i = usize::try_from(idx).map_err(|_| self.invalid("required input absent"))?;
        if self.is_const(i) {
            self.const_name(i)
        } else {
            let t = &self.m.tensors[i];
            if t.dtype != TensorType::Float32 || t.quantization.is_some() {
                return Err(self.unsupported(format!(
                    "input tensor {} of type {}{}",
                    t.name,
                    t.dtype,
                    if t.quantization.is_some() { " (quantized)" } else { "" }
                )));
            }
            Ok(self.act_name(i))
        }
    }
    fn output(&self, o: &tflite::Operator, k: usize) -> Result<(usize, String, Vec<i64>), ConvertError> {
        let idx = *o.outputs.get(k).ok_or_else(|| self.invalid(format!("missing output {k}")))?;
        let t = self.tensor(idx)?;
        if t.dtype != TensorType::Float32 || t.quantization.is_some() {
            return Err(self.unsupported(format!("output tensor {} of type {}", t.name, t.dtype)));
        }
        Ok((idx as usize, self.act_name(idx as usize), shape_i64(&t.shape)))
    }
    fn in_shape(&self, o: &tflite::Operator, k: usize) -> Result<Vec<i64>, ConvertError> {
        let idx = *o.inputs.get(k).ok_or_else(|| self.invalid(format!("missing input {k}")))?;
        Ok(shape_i64(&self.tensor(idx)?.shape))
    }
    fn in_idx(&self, o: &tflite::Operator, k: usize) -> Result<i32, ConvertError> {
        o.inputs.get(k).copied().filter(|&i| i >= 0).ok_or_else(|| self.invalid(format!("missing input {k}")))
    }

    /// Emits the fused activation from `x` to `out` (an Identity-free pass-through when NONE).
    fn activation(&mut self, act: Activation, x: &str, out: &str) -> Result<(), ConvertError> {
        match act {
            Activation::None => self.push("Identity", &[x], &[out], vec![]),
            Activation::Relu => self.push("Relu", &[x], &[out], vec![]),
            Activation::Relu6 | Activation::ReluN1To1 => {
                let (lo, hi) = if act == Activation::Relu6 { (0.0, 6.0) } else { (-1.0, 1.0) };
                let lo = self.add_init_f32("clip_lo", &[], &[lo]);
                let hi = self.add_init_f32("clip_hi", &[], &[hi]);
                self.push("Clip", &[x, &lo, &hi], &[out], vec![]);
            }
            Activation::Tanh => self.push("Tanh", &[x], &[out], vec![]),
            a => return Err(self.unsupported(format!("option fused_activation_function={a:?}"))),
        }
        Ok(())
    }
    /// Name for a pre-activation result: `out` itself when there is no activation.
    fn pre_activation(&mut self, act: Activation, out: &str) -> String {
        if act == Activation::None {
            out.to_string()
        } else {
            self.fresh("preact")
        }
    }
    fn finish_activation(&mut self, act: Activation, pre: &str, out: &str) -> Result<(), ConvertError> {
        if act == Activation::None {
            Ok(())
        } else {
            self.activation(act, pre, out)
        }
    }

    fn transpose_to_nchw(&mut self, x: &str) -> String {
        let y = self.fresh("nchw");
        self.push("Transpose", &[x], &[&y], vec![attr_ints("perm", &[0, 3, 1, 2])]);
        y
    }
    fn transpose_to_nhwc(&mut self, x: &str, out: &str) {
        self.push("Transpose", &[x], &[out], vec![attr_ints("perm", &[0, 2, 3, 1])]);
    }
    fn check_rank4(&self, shape: &[i64], what: &str) -> Result<(), ConvertError> {
        if shape.len() != 4 || shape.iter().any(|&d| d <= 0) {
            return Err(self.unsupported(format!("{what} shape {shape:?} (need a static 4-D NHWC shape)")));
        }
        Ok(())
    }
    fn check_out_shape(&self, want: &[i64], got: &[i64]) -> Result<(), ConvertError> {
        if want != got {
            return Err(self.invalid(format!("computed output shape {want:?} but the model says {got:?}")));
        }
        Ok(())
    }

    fn convert_op(&mut self, o: &tflite::Operator) -> Result<(), ConvertError> {
        match (o.code, &o.options) {
            (op::DEQUANTIZE, _) => self.dequantize(o),
            (op::DENSIFY, _) => self.densify(o),
            (op::CONV_2D, &Options::Conv2d { padding, stride_w, stride_h, activation, dilation_w, dilation_h }) => {
                self.conv(o, false, padding, [stride_h, stride_w], [dilation_h, dilation_w], activation)
            }
            (
                op::DEPTHWISE_CONV_2D,
                &Options::DepthwiseConv2d { padding, stride_w, stride_h, activation, dilation_w, dilation_h, .. },
            ) => self.conv(o, true, padding, [stride_h, stride_w], [dilation_h, dilation_w], activation),
            (op::MAX_POOL_2D, &Options::Pool2d { padding, stride_w, stride_h, filter_w, filter_h, activation }) => {
                self.max_pool(o, padding, [stride_h, stride_w], [filter_h, filter_w], activation)
            }
            (op::ADD, &Options::Add { activation }) => {
                let (a, b) = (self.input(self.in_idx(o, 0)?)?, self.input(self.in_idx(o, 1)?)?);
                let (_, out, _) = self.output(o, 0)?;
                let pre = self.pre_activation(activation, &out);
                self.push("Add", &[&a, &b], &[&pre], vec![]);
                self.finish_activation(activation, &pre, &out)
            }
            (op::ADD, Options::None) => {
                let (a, b) = (self.input(self.in_idx(o, 0)?)?, self.input(self.in_idx(o, 1)?)?);
                let (_, out, _) = self.output(o, 0)?;
                self.push("Add", &[&a, &b], &[&out], vec![]);
                Ok(())
            }
            (op::PAD, _) => self.pad(o),
            (op::RESIZE_BILINEAR, &Options::ResizeBilinear { align_corners, half_pixel_centers }) => {
                self.resize_bilinear(o, align_corners, half_pixel_centers)
            }
            (op::RESHAPE, _) => {
                let x = self.input(self.in_idx(o, 0)?)?;
                let (_, out, out_shape) = self.output(o, 0)?;
                let in_count: i64 = self.in_shape(o, 0)?.iter().product();
                if out_shape.iter().any(|&d| d < 0) || out_shape.iter().product::<i64>() != in_count {
                    return Err(self.unsupported(format!(
                        "output shape {out_shape:?} (need a static shape of {in_count} elements)"
                    )));
                }
                let shape = self.add_init_i64("shape", &out_shape);
                self.push("Reshape", &[&x, &shape], &[&out], vec![]);
                Ok(())
            }
            (op::CONCATENATION, &Options::Concatenation { axis, activation }) => {
                let rank = self.in_shape(o, 0)?.len() as i64;
                let axis = if axis < 0 { axis as i64 + rank } else { axis as i64 };
                if !(0..rank).contains(&axis) {
                    return Err(self.invalid(format!("axis {axis} for rank {rank}")));
                }
                let ins = o.inputs.iter().map(|&i| self.input(i)).collect::<Result<Vec<_>, _>>()?;
                let refs: Vec<&str> = ins.iter().map(String::as_str).collect();
                let (_, out, _) = self.output(o, 0)?;
                let pre = self.pre_activation(activation, &out);
                self.push("Concat", &refs, &[&pre], vec![attr_int("axis", axis)]);
                self.finish_activation(activation, &pre, &out)
            }
            (op::LOGISTIC, _) => {
                let x = self.input(self.in_idx(o, 0)?)?;
                let (_, out, _) = self.output(o, 0)?;
                self.push("Sigmoid", &[&x], &[&out], vec![]);
                Ok(())
            }
            (op::PRELU, _) => {
                let x = self.input(self.in_idx(o, 0)?)?;
                let alpha = self.input(self.in_idx(o, 1)?)?;
                let (xs, als) = (self.in_shape(o, 0)?, self.in_shape(o, 1)?);
                // ONNX PRelu broadcasts alpha one way (to X), numpy style: alpha's dims must
                // match X's trailing dims or be 1.
                let ok =
                    als.len() <= xs.len() && als.iter().rev().zip(xs.iter().rev()).all(|(&a, &x)| a == 1 || a == x);
                if !ok {
                    return Err(self.unsupported(format!("alpha shape {als:?} for input {xs:?}")));
                }
                let (_, out, _) = self.output(o, 0)?;
                let aidx = self.in_idx(o, 1)? as usize;
                let per_channel = xs.len() == 4
                    && als.iter().rev().skip(1).all(|&a| a == 1)
                    && als.last() == xs.last()
                    && self.is_const(aidx);
                if per_channel {
                    let alpha = self.constant(aidx)?.values;
                    self.prelu_as_convs(&x, &alpha, &out);
                } else {
                    self.push("PRelu", &[&x, &alpha], &[&out], vec![]);
                }
                Ok(())
            }
            (op::DEPTH_TO_SPACE, &Options::DepthToSpace { block_size }) => {
                let xs = self.in_shape(o, 0)?;
                self.check_rank4(&xs, "input")?;
                let b = block_size as i64;
                if b < 1 || xs[3] % (b * b) != 0 {
                    return Err(self.invalid(format!("block_size {b} for {} channels", xs[3])));
                }
                let x = self.input(self.in_idx(o, 0)?)?;
                let (_, out, out_shape) = self.output(o, 0)?;
                self.check_out_shape(&[xs[0], xs[1] * b, xs[2] * b, xs[3] / (b * b)], &out_shape)?;
                let xc = self.transpose_to_nchw(&x);
                let yc = self.fresh("d2s");
                // TFLite's channel order (row, col, channel) is ONNX's DCR mode.
                self.push("DepthToSpace", &[&xc], &[&yc], vec![attr_int("blocksize", b), attr_str("mode", "DCR")]);
                self.transpose_to_nhwc(&yc, &out);
                Ok(())
            }
            (op::MEAN, &Options::Reducer { keep_dims }) => {
                let x = self.input(self.in_idx(o, 0)?)?;
                let rank = self.in_shape(o, 0)?.len() as i64;
                let mut axes: Vec<i64> = self
                    .const_i32(self.in_idx(o, 1)?)?
                    .iter()
                    .map(|&a| if a < 0 { a as i64 + rank } else { a as i64 })
                    .collect();
                if axes.iter().any(|a| !(0..rank).contains(a)) {
                    return Err(self.invalid(format!("axes {axes:?} for rank {rank}")));
                }
                axes.sort_unstable();
                axes.dedup();
                let (_, out, _) = self.output(o, 0)?;
                self.push(
                    "ReduceMean",
                    &[&x],
                    &[&out],
                    vec![attr_ints("axes", &axes), attr_int("keepdims", keep_dims as i64)],
                );
                Ok(())
            }
            (op::FULLY_CONNECTED, &Options::FullyConnected { activation, weights_format, .. }) => {
                if weights_format != 0 {
                    return Err(self.unsupported(format!("option weights_format={weights_format}")));
                }
                self.fully_connected(o, activation)
            }
            (
                op::STRIDED_SLICE,
                &Options::StridedSlice { begin_mask, end_mask, ellipsis_mask, new_axis_mask, shrink_axis_mask, offset },
            ) => {
                if ellipsis_mask != 0 {
                    return Err(self.unsupported(format!("option ellipsis_mask={ellipsis_mask}")));
                }
                if new_axis_mask != 0 {
                    return Err(self.unsupported(format!("option new_axis_mask={new_axis_mask}")));
                }
                if offset {
                    return Err(self.unsupported("option offset=true"));
                }
                self.strided_slice(o, begin_mask, end_mask, shrink_axis_mask)
            }
            (code, Options::Unknown(t)) if SUPPORTED.contains(&code) => {
                Err(self.unsupported(format!("builtin options of union type {t}")))
            }
            (code, opts) if SUPPORTED.contains(&code) => Err(self.unsupported(format!("options {opts:?}"))),
            _ => Err(self.unsupported("operator")),
        }
    }

    fn dequantize(&mut self, o: &tflite::Operator) -> Result<(), ConvertError> {
        let i = self.in_idx(o, 0)? as usize;
        let out = *o.outputs.first().ok_or_else(|| self.invalid("missing output"))? as usize;
        let t = &self.m.tensors[i];
        let c = if let Some(c) = self.folded.get(&i) {
            c.clone()
        } else {
            let Some(data) = &t.data else {
                return Err(self.unsupported(format!("DEQUANTIZE of non-constant tensor {}", t.name)));
            };
            if t.sparsity.is_some() {
                return Err(self.unsupported(format!("DEQUANTIZE of sparse tensor {} without DENSIFY", t.name)));
            }
            let values = match (t.dtype, &t.quantization) {
                (TensorType::Float16, None) => f16_bytes_to_f32(data),
                (TensorType::Int8 | TensorType::UInt8, Some(q)) => {
                    let raw: Vec<f32> = if t.dtype == TensorType::Int8 {
                        data.iter().map(|&b| b as i8 as f32).collect()
                    } else {
                        data.iter().map(|&b| b as f32).collect()
                    };
                    self.dequantize_affine(t, q, &raw)?
                }
                (dt, q) => {
                    return Err(self
                        .unsupported(format!("DEQUANTIZE of {dt}{}", if q.is_some() { " (quantized)" } else { "" })))
                }
            };
            Const { shape: shape_i64(&t.shape), values }
        };
        self.folded.insert(out, c);
        Ok(())
    }

    fn dequantize_affine(
        &self,
        t: &tflite::Tensor,
        q: &tflite::Quantization,
        raw: &[f32],
    ) -> Result<Vec<f32>, ConvertError> {
        let n = q.scale.len();
        if n == 0 || (q.zero_point.len() != n && !q.zero_point.is_empty()) {
            return Err(self.unsupported(format!(
                "quantization of {} ({} scales, {} zero points)",
                t.name,
                n,
                q.zero_point.len()
            )));
        }
        let zp = |k: usize| q.zero_point.get(k).copied().unwrap_or(0) as f32;
        if n == 1 {
            return Ok(raw.iter().map(|&v| (v - zp(0)) * q.scale[0]).collect());
        }
        let dim = q.quantized_dimension as usize;
        let shape: Vec<usize> = t.shape.iter().map(|&d| d as usize).collect();
        if dim >= shape.len() || shape[dim] != n {
            return Err(self.unsupported(format!("per-channel quantization of {} on dimension {dim}", t.name)));
        }
        let inner: usize = shape[dim + 1..].iter().product();
        Ok(raw
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                let ch = (k / inner) % n;
                (v - zp(ch)) * q.scale[ch]
            })
            .collect())
    }

    fn densify(&mut self, o: &tflite::Operator) -> Result<(), ConvertError> {
        let i = self.in_idx(o, 0)? as usize;
        let out = *o.outputs.first().ok_or_else(|| self.invalid("missing output"))? as usize;
        let t = &self.m.tensors[i];
        let (Some(data), Some(sp)) = (&t.data, &t.sparsity) else {
            return Err(self.unsupported(format!("DENSIFY of tensor {} that is not a sparse constant", t.name)));
        };
        let values = match t.dtype {
            TensorType::Float32 => f32_bytes(data),
            TensorType::Float16 => f16_bytes_to_f32(data),
            dt => return Err(self.unsupported(format!("DENSIFY of {dt} values"))),
        };
        let dense =
            sparse_to_dense(&t.shape, sp, &values).map_err(|e| self.invalid(format!("tensor {}: {e}", t.name)))?;
        self.folded.insert(out, Const { shape: shape_i64(&t.shape), values: dense });
        Ok(())
    }

    fn conv(
        &mut self,
        o: &tflite::Operator,
        depthwise: bool,
        padding: Padding,
        stride: [i32; 2],
        dilation: [i32; 2],
        act: Activation,
    ) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        self.check_rank4(&xs, "input")?;
        let fidx = self.in_idx(o, 1)? as usize;
        let f = self.constant(fidx)?;
        if f.shape.len() != 4 {
            return Err(self.unsupported(format!("filter shape {:?}", f.shape)));
        }
        if stride.iter().chain(&dilation).any(|&v| v < 1) {
            return Err(self.invalid(format!("stride {stride:?} / dilation {dilation:?}")));
        }
        let (kh, kw) = (f.shape[1], f.shape[2]);
        let cin = xs[3];
        // ONNX weight [O, I/group, KH, KW] from TFLite's [O, KH, KW, I] (conv) or [1, KH, KW, O] (depthwise).
        let (cout, group, wi) = if depthwise {
            let cout = f.shape[3];
            if f.shape[0] != 1 || cout % cin != 0 {
                return Err(self.invalid(format!("depthwise filter {:?} for {cin} input channels", f.shape)));
            }
            (cout, cin, 1)
        } else {
            if f.shape[3] != cin {
                return Err(self.invalid(format!("filter {:?} for {cin} input channels", f.shape)));
            }
            (f.shape[0], 1, cin)
        };
        let (kh_u, kw_u, cout_u, wi_u) = (kh as usize, kw as usize, cout as usize, wi as usize);
        let mut w = vec![0f32; cout_u * wi_u * kh_u * kw_u];
        for oc in 0..cout_u {
            for ic in 0..wi_u {
                for y in 0..kh_u {
                    for x in 0..kw_u {
                        let src = if depthwise {
                            (y * kw_u + x) * cout_u + oc
                        } else {
                            ((oc * kh_u + y) * kw_u + x) * wi_u + ic
                        };
                        w[((oc * wi_u + ic) * kh_u + y) * kw_u + x] = f.values[src];
                    }
                }
            }
        }
        let w_name = self.add_init_f32("weight", &[cout, wi, kh, kw], &w);
        let narrow = cout < NARROW_CONV_CHANNELS;
        if narrow {
            self.overridable.push(onnx::value_info_f32(&w_name, &[cout, wi, kh, kw]));
        }
        let mut ins = vec![self.input_as_nchw(o)?, w_name];
        if let Some(&b) = o.inputs.get(2).filter(|&&b| b >= 0) {
            let bc = self.constant(b as usize)?;
            if bc.values.len() as i64 != cout {
                return Err(self.invalid(format!("bias of {} values for {cout} channels", bc.values.len())));
            }
            let b_name = self.add_init_f32("bias", &[cout], &bc.values);
            if narrow {
                self.overridable.push(onnx::value_info_f32(&b_name, &[cout]));
            }
            ins.push(b_name);
        }
        let (oh, pt, pb) = tflite_padding(padding, xs[1], kh, stride[0] as i64, dilation[0] as i64);
        let (ow, pl, pr) = tflite_padding(padding, xs[2], kw, stride[1] as i64, dilation[1] as i64);
        let (_, out, out_shape) = self.output(o, 0)?;
        self.check_out_shape(&[xs[0], oh, ow, cout], &out_shape)?;
        let yc = self.fresh("conv");
        let refs: Vec<&str> = ins.iter().map(String::as_str).collect();
        self.push(
            "Conv",
            &refs,
            &[&yc],
            vec![
                attr_ints("kernel_shape", &[kh, kw]),
                attr_ints("strides", &[stride[0] as i64, stride[1] as i64]),
                attr_ints("dilations", &[dilation[0] as i64, dilation[1] as i64]),
                attr_ints("pads", &[pt, pl, pb, pr]),
                attr_int("group", group),
            ],
        );
        let ya = self.nchw_activation(act, &yc)?;
        self.transpose_to_nhwc(&ya, &out);
        Ok(())
    }

    fn input_as_nchw(&mut self, o: &tflite::Operator) -> Result<String, ConvertError> {
        let x = self.input(self.in_idx(o, 0)?)?;
        Ok(self.transpose_to_nchw(&x))
    }
    /// Applies the activation in NCHW (so ORT can fuse it into Conv) and returns the result.
    fn nchw_activation(&mut self, act: Activation, y: &str) -> Result<String, ConvertError> {
        if act == Activation::None {
            return Ok(y.to_string());
        }
        let z = self.fresh("act");
        self.activation(act, y, &z)?;
        Ok(z)
    }

    fn max_pool(
        &mut self,
        o: &tflite::Operator,
        padding: Padding,
        stride: [i32; 2],
        filter: [i32; 2],
        act: Activation,
    ) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        self.check_rank4(&xs, "input")?;
        if stride.iter().chain(&filter).any(|&v| v < 1) {
            return Err(self.invalid(format!("stride {stride:?} / filter {filter:?}")));
        }
        let (oh, pt, pb) = tflite_padding(padding, xs[1], filter[0] as i64, stride[0] as i64, 1);
        let (ow, pl, pr) = tflite_padding(padding, xs[2], filter[1] as i64, stride[1] as i64, 1);
        let (_, out, out_shape) = self.output(o, 0)?;
        self.check_out_shape(&[xs[0], oh, ow, xs[3]], &out_shape)?;
        let xc = self.input_as_nchw(o)?;
        let yc = self.fresh("pool");
        // Padded cells never win the max in either runtime (TFLite skips them, ONNX pads -inf).
        self.push(
            "MaxPool",
            &[&xc],
            &[&yc],
            vec![
                attr_ints("kernel_shape", &[filter[0] as i64, filter[1] as i64]),
                attr_ints("strides", &[stride[0] as i64, stride[1] as i64]),
                attr_ints("pads", &[pt, pl, pb, pr]),
            ],
        );
        let ya = self.nchw_activation(act, &yc)?;
        self.transpose_to_nhwc(&ya, &out);
        Ok(())
    }

    /// Per-channel PReLU on an NHWC activation as relu(x) + dw1x1(-alpha, relu(dw1x1(-1, x))).
    /// Why not ONNX PRelu: ONNX Runtime's blocked-channel (NCHWc) layout does not cover PRelu,
    /// so every PRelu forced a reorder out of and back into it (31 pairs in palm_detection);
    /// depthwise 1x1 convolutions, Relu and Add all stay in that layout.
    fn prelu_as_convs(&mut self, x: &str, alpha: &[f32], out: &str) {
        let c = alpha.len() as i64;
        let dw = |cx: &mut Self, input: &str, w: &[f32]| -> String {
            let wn = cx.add_init_f32("prelu_w", &[c, 1, 1, 1], w);
            let y = cx.fresh("prelu_dw");
            cx.push("Conv", &[input, &wn], &[&y], vec![attr_ints("kernel_shape", &[1, 1]), attr_int("group", c)]);
            y
        };
        let xc = self.transpose_to_nchw(x);
        let neg = dw(self, &xc, &vec![-1.0; alpha.len()]);
        let neg_relu = self.fresh("prelu_negrelu");
        self.push("Relu", &[&neg], &[&neg_relu], vec![]);
        let neg_alpha: Vec<f32> = alpha.iter().map(|a| -a).collect();
        let negative_part = dw(self, &neg_relu, &neg_alpha);
        let pos = self.fresh("prelu_pos");
        self.push("Relu", &[&xc], &[&pos], vec![]);
        let sum = self.fresh("prelu_sum");
        self.push("Add", &[&pos, &negative_part], &[&sum], vec![]);
        self.transpose_to_nhwc(&sum, out);
    }

    fn pad(&mut self, o: &tflite::Operator) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        let p = self.const_i32(self.in_idx(o, 1)?)?;
        if p.len() != 2 * xs.len() {
            return Err(self.invalid(format!("{} padding values for rank {}", p.len(), xs.len())));
        }
        if p.iter().any(|&v| v < 0) {
            return Err(self.unsupported(format!("negative padding {p:?}")));
        }
        if o.inputs.get(2).is_some_and(|&c| c >= 0) {
            return Err(self.unsupported("constant_values input"));
        }
        // TFLite [[before, after] per dim] -> ONNX [befores..., afters...].
        let mut pads: Vec<i64> = p.iter().step_by(2).map(|&v| v as i64).collect();
        pads.extend(p.iter().skip(1).step_by(2).map(|&v| v as i64));
        let in_idx = self.in_idx(o, 0)?;
        let x = self.input(in_idx)?;
        let (_, out, _) = self.output(o, 0)?;
        let channels_only = xs.len() == 4 && p[..6].iter().all(|&v| v == 0) && (p[6] > 0 || p[7] > 0);
        if channels_only && !self.is_const(in_idx as usize) {
            let (before, after) = (p[6] as usize, p[7] as usize);
            self.channel_pad_as_conv(&x, xs[3] as usize, before, after, &out);
            return Ok(());
        }
        let pads = self.add_init_i64("pads", &pads);
        self.push("Pad", &[&x, &pads], &[&out], vec![attr_str("mode", "constant")]);
        Ok(())
    }

    /// Zero channels before/after an NHWC activation as a 1x1 convolution whose weights are an
    /// identity block and zero rows: each output is 1*x or a sum of 0*x terms, so the values are
    /// exactly Pad's (activations are finite). Why not Pad: ONNX Runtime's blocked-channel
    /// (NCHWc) layout does not cover Pad, so in palm_detection the residual stream after each
    /// of the three channel pads stayed in plain NCHW, with a reorder around every block
    /// (40 ReorderOutput + 41 ReorderInput); as a Conv it stays blocked and the residual Add
    /// and Relu fuse into the convolutions (1 thread: about 9.6 -> 7.8 ms).
    fn channel_pad_as_conv(&mut self, x: &str, channels: usize, before: usize, after: usize, out: &str) {
        let total = before + channels + after;
        let mut w = vec![0f32; total * channels];
        for c in 0..channels {
            w[(before + c) * channels + c] = 1.0;
        }
        let wn = self.add_init_f32("chanpad_w", &[total as i64, channels as i64, 1, 1], &w);
        let xc = self.transpose_to_nchw(x);
        let y = self.fresh("chanpad");
        self.push("Conv", &[&xc, &wn], &[&y], vec![attr_ints("kernel_shape", &[1, 1])]);
        self.transpose_to_nhwc(&y, out);
    }

    fn resize_bilinear(
        &mut self,
        o: &tflite::Operator,
        align_corners: bool,
        half_pixel_centers: bool,
    ) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        self.check_rank4(&xs, "input")?;
        let size = self.const_i32(self.in_idx(o, 1)?)?;
        if size.len() != 2 || size.iter().any(|&v| v < 1) {
            return Err(self.invalid(format!("size {size:?}")));
        }
        // TFLite: source = dst * in/out (asymmetric), (dst + 0.5) * in/out - 0.5 (half pixel,
        // clamped at 0 and in-1), or dst * (in-1)/(out-1) (align corners) — ONNX's
        // asymmetric / half_pixel / align_corners modes compute exactly these.
        let mode = match (align_corners, half_pixel_centers) {
            (false, false) => "asymmetric",
            (false, true) => "half_pixel",
            (true, false) => "align_corners",
            (true, true) => return Err(self.unsupported("options align_corners=true with half_pixel_centers=true")),
        };
        let (_, out, out_shape) = self.output(o, 0)?;
        self.check_out_shape(&[xs[0], size[0] as i64, size[1] as i64, xs[3]], &out_shape)?;
        let xc = self.input_as_nchw(o)?;
        let sizes = self.add_init_i64("sizes", &[xs[0], xs[3], size[0] as i64, size[1] as i64]);
        let yc = self.fresh("resize");
        self.push(
            "Resize",
            &[&xc, "", "", &sizes],
            &[&yc],
            vec![attr_str("mode", "linear"), attr_str("coordinate_transformation_mode", mode)],
        );
        self.transpose_to_nhwc(&yc, &out);
        Ok(())
    }

    fn fully_connected(&mut self, o: &tflite::Operator, act: Activation) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        let ws = self.in_shape(o, 1)?;
        if ws.len() != 2 {
            return Err(self.unsupported(format!("weights shape {ws:?}")));
        }
        let (units, depth) = (ws[0], ws[1]);
        let count: i64 = xs.iter().product();
        if depth <= 0 || count % depth != 0 {
            return Err(self.invalid(format!("input {xs:?} is not a multiple of weight depth {depth}")));
        }
        let x = self.input(self.in_idx(o, 0)?)?;
        let w = self.input(self.in_idx(o, 1)?)?;
        let rows = count / depth;
        let flat_shape = self.add_init_i64("shape", &[rows, depth]);
        let flat = self.fresh("fc_in");
        self.push("Reshape", &[&x, &flat_shape], &[&flat], vec![]);
        let mut ins = vec![flat, w];
        if let Some(&b) = o.inputs.get(2).filter(|&&b| b >= 0) {
            ins.push(self.input(b)?);
        }
        let (_, out, out_shape) = self.output(o, 0)?;
        if out_shape.iter().product::<i64>() != rows * units {
            return Err(self.invalid(format!("output shape {out_shape:?} for {rows}x{units} results")));
        }
        let refs: Vec<&str> = ins.iter().map(String::as_str).collect();
        let gemm = self.fresh("fc");
        // y = x W^T + b, TFLite's weights being [units, depth].
        self.push(
            "Gemm",
            &refs,
            &[&gemm],
            vec![attr_int("transB", 1), attr_float("alpha", 1.0), attr_float("beta", 1.0)],
        );
        let shaped = if out_shape == [rows, units] {
            gemm
        } else {
            let s = self.add_init_i64("shape", &out_shape);
            let r = self.fresh("fc_out");
            self.push("Reshape", &[&gemm, &s], &[&r], vec![]);
            r
        };
        self.activation(act, &shaped, &out)
    }

    fn strided_slice(
        &mut self,
        o: &tflite::Operator,
        begin_mask: i32,
        end_mask: i32,
        shrink_mask: i32,
    ) -> Result<(), ConvertError> {
        let xs = self.in_shape(o, 0)?;
        let begin = self.const_i32(self.in_idx(o, 1)?)?;
        let end = self.const_i32(self.in_idx(o, 2)?)?;
        let strides = self.const_i32(self.in_idx(o, 3)?)?;
        let rank = xs.len();
        if begin.len() != rank || end.len() != rank || strides.len() != rank {
            return Err(self.unsupported(format!(
                "begin/end/strides of length {}/{}/{} for rank {rank}",
                begin.len(),
                end.len(),
                strides.len()
            )));
        }
        let (mut starts, mut ends, mut steps, mut out_dims) = (vec![], vec![], vec![], vec![]);
        for d in 0..rank {
            let r = strided_slice_range(
                xs[d],
                begin[d] as i64,
                end[d] as i64,
                strides[d] as i64,
                begin_mask >> d & 1 == 1,
                end_mask >> d & 1 == 1,
                shrink_mask >> d & 1 == 1,
            )
            .ok_or_else(|| self.invalid(format!("stride 0 on axis {d}")))?;
            if r.len == 0 {
                return Err(self.unsupported(format!("empty slice on axis {d}")));
            }
            starts.push(r.start);
            ends.push(r.onnx_end);
            steps.push(r.step);
            if shrink_mask >> d & 1 == 0 {
                out_dims.push(r.len);
            }
        }
        let (_, out, out_shape) = self.output(o, 0)?;
        self.check_out_shape(&out_dims, &out_shape)?;
        let x = self.input(self.in_idx(o, 0)?)?;
        let axes: Vec<i64> = (0..rank as i64).collect();
        let (s, e, a, st) = (
            self.add_init_i64("starts", &starts),
            self.add_init_i64("ends", &ends),
            self.add_init_i64("axes", &axes),
            self.add_init_i64("steps", &steps),
        );
        let sliced = self.fresh("slice");
        self.push("Slice", &[&x, &s, &e, &a, &st], &[&sliced], vec![]);
        let shape = self.add_init_i64("shape", &out_shape);
        self.push("Reshape", &[&sliced, &shape], &[&out], vec![]);
        Ok(())
    }
}

const SUPPORTED: &[i32] = &[
    op::ADD,
    op::CONCATENATION,
    op::CONV_2D,
    op::DEPTHWISE_CONV_2D,
    op::DEPTH_TO_SPACE,
    op::DEQUANTIZE,
    op::FULLY_CONNECTED,
    op::LOGISTIC,
    op::MAX_POOL_2D,
    op::RESHAPE,
    op::RESIZE_BILINEAR,
    op::PAD,
    op::MEAN,
    op::STRIDED_SLICE,
    op::PRELU,
    op::DENSIFY,
];

/// Concrete range of one axis of a TFLite STRIDED_SLICE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceRange {
    pub start: i64,
    pub step: i64,
    pub len: i64,
    /// End as ONNX Slice wants it (i64::MIN for "past index 0" with a negative step).
    pub onnx_end: i64,
}

/// TFLite's StartForAxis / StopForAxis (strided_slice_logic.h) for one axis of size `n`.
pub fn strided_slice_range(
    n: i64,
    begin: i64,
    end: i64,
    stride: i64,
    begin_masked: bool,
    end_masked: bool,
    shrink: bool,
) -> Option<SliceRange> {
    if stride == 0 {
        return None;
    }
    let clamp = |v: i64| if stride > 0 { v.clamp(0, n) } else { v.clamp(-1, n - 1) };
    let start = if begin_masked && !shrink {
        if stride > 0 {
            0
        } else {
            n - 1
        }
    } else {
        clamp(if begin < 0 { begin + n } else { begin })
    };
    let (stop, step) = if shrink {
        (start + 1, 1)
    } else if end_masked {
        (if stride > 0 { n } else { -1 }, stride)
    } else {
        (clamp(if end < 0 { end + n } else { end }), stride)
    };
    let len = if step > 0 {
        ((stop - start).max(0) + step - 1) / step
    } else {
        ((start - stop).max(0) + (-step) - 1) / (-step)
    };
    let onnx_end = if step < 0 && stop < 0 { i64::MIN } else { stop };
    Some(SliceRange { start, step, len, onnx_end })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_padding_puts_the_odd_pixel_at_the_end() {
        // 224 input, 3x3 stride 2: out 112, total pad 1 -> (0, 1).
        assert_eq!(tflite_padding(Padding::Same, 224, 3, 2, 1), (112, 0, 1));
        // 5x5 stride 1: total 4 -> (2, 2).
        assert_eq!(tflite_padding(Padding::Same, 56, 5, 1, 1), (56, 2, 2));
        // Dilation 2 widens a 3x3 filter to 5.
        assert_eq!(tflite_padding(Padding::Same, 10, 3, 1, 2), (10, 2, 2));
        assert_eq!(tflite_padding(Padding::Valid, 10, 3, 2, 1), (4, 0, 0));
    }

    #[test]
    fn strided_slice_ranges_follow_tflite() {
        let r = strided_slice_range(10, 2, 8, 3, false, false, false).unwrap();
        assert_eq!((r.start, r.len, r.onnx_end), (2, 2, 8));
        let r = strided_slice_range(10, 0, 0, -1, true, true, false).unwrap();
        assert_eq!((r.start, r.len, r.onnx_end), (9, 10, i64::MIN));
        let r = strided_slice_range(10, -3, 0, 1, false, false, true).unwrap();
        assert_eq!((r.start, r.len), (7, 1));
        assert!(strided_slice_range(10, 0, 5, 0, false, false, false).is_none());
    }
}
