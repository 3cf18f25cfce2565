//! Each operator's conversion in isolation: a one-op TFLite graph (built directly as the reader's
//! structs) is converted, run under ONNX Runtime, and compared with a straightforward NHWC
//! reference implementation of TFLite's kernel written here from the TFLite semantics.
//! Random inputs and weights, fixed seeds. Every graph is also run with graph optimisation
//! disabled, so a conversion error cannot hide behind (or be introduced by) ORT's rewrites.

use mimic_vision::convert::{self, ConvertError};
use mimic_vision::tflite::{self, op, Activation, Options, Padding, Tensor, TensorType};
use mimic_vision::{Model, Optimization, RuntimeOptions};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

struct Graph {
    m: tflite::Model,
}

impl Graph {
    fn new() -> Self {
        Self { m: tflite::Model::default() }
    }
    fn push(&mut self, t: Tensor) -> i32 {
        self.m.tensors.push(t);
        (self.m.tensors.len() - 1) as i32
    }
    fn input(&mut self, shape: &[i32]) -> i32 {
        let i = self.push(Tensor::activation(&format!("in{}", self.m.inputs.len()), shape));
        self.m.inputs.push(i as usize);
        i
    }
    fn output(&mut self, shape: &[i32]) -> i32 {
        let i = self.push(Tensor::activation(&format!("out{}", self.m.outputs.len()), shape));
        self.m.outputs.push(i as usize);
        i
    }
    fn inner(&mut self, shape: &[i32]) -> i32 {
        let n = self.m.tensors.len();
        self.push(Tensor::activation(&format!("mid{n}"), shape))
    }
    fn cf(&mut self, shape: &[i32], v: &[f32]) -> i32 {
        let n = self.m.tensors.len();
        self.push(Tensor::const_f32(&format!("c{n}"), shape, v))
    }
    fn ci(&mut self, shape: &[i32], v: &[i32]) -> i32 {
        let n = self.m.tensors.len();
        self.push(Tensor::const_i32(&format!("c{n}"), shape, v))
    }
    fn op(&mut self, code: i32, inputs: &[i32], outputs: &[i32], options: Options) {
        self.m.operators.push(tflite::Operator {
            code,
            custom_code: None,
            version: 1,
            inputs: inputs.to_vec(),
            outputs: outputs.to_vec(),
            options,
        });
    }

    /// Converts and runs with both the default and no graph optimisation.
    fn run(&self, inputs: &[&[f32]]) -> Vec<Vec<f32>> {
        let proto = convert::convert(&self.m, "test.tflite").unwrap_or_else(|e| panic!("{e}"));
        let bytes = proto.to_bytes();
        let mut results = Vec::new();
        for optimization in [Optimization::All, Optimization::Disable] {
            let opts = RuntimeOptions { optimization, ..Default::default() };
            let mut model = Model::from_onnx_bytes(&bytes, "test", &opts).unwrap_or_else(|e| panic!("{e}"));
            for (info, &i) in model.outputs().iter().zip(&self.m.outputs) {
                let want: Vec<i64> = self.m.tensors[i].shape.iter().map(|&d| d as i64).collect();
                assert_eq!(info.shape, want, "output shape");
            }
            results.push(model.run(inputs).unwrap_or_else(|e| panic!("{e}")));
        }
        let (a, b) = (&results[0], &results[1]);
        for (x, y) in a.iter().zip(b) {
            assert_close(x, y, 1e-4, "optimised vs unoptimised");
        }
        results.swap_remove(0)
    }
}

fn rand_vec(rng: &mut StdRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let (k, d) =
        got.iter()
            .zip(want)
            .map(|(a, b)| (a - b).abs())
            .enumerate()
            .fold((0, 0f32), |m, (k, d)| if d > m.1 { (k, d) } else { m });
    assert!(d <= tol, "{what}: max |diff| {d} at {k} (got {}, want {})", got[k], want[k]);
}

fn act_ref(a: Activation, v: f32) -> f32 {
    match a {
        Activation::None => v,
        Activation::Relu => v.max(0.0),
        Activation::Relu6 => v.clamp(0.0, 6.0),
        Activation::ReluN1To1 => v.clamp(-1.0, 1.0),
        Activation::Tanh => v.tanh(),
        other => panic!("no reference for {other:?}"),
    }
}

/// TFLite's padding for one dimension: (out, pad_before), the odd pixel going to the end.
fn pad_ref(p: Padding, n: usize, k: usize, s: usize, d: usize) -> (usize, usize) {
    let eff = (k - 1) * d + 1;
    match p {
        Padding::Valid => ((n - eff) / s + 1, 0),
        Padding::Same => {
            let out = n.div_ceil(s);
            let need = (out - 1) * s + eff;
            (out, need.saturating_sub(n) / 2)
        }
    }
}

struct Nhwc<'a> {
    v: &'a [f32],
    h: usize,
    w: usize,
    c: usize,
}
impl Nhwc<'_> {
    /// Value at (y, x, ch); None outside the image (padding).
    fn at(&self, y: isize, x: isize, ch: usize) -> Option<f32> {
        (y >= 0 && x >= 0 && (y as usize) < self.h && (x as usize) < self.w)
            .then(|| self.v[((y as usize) * self.w + x as usize) * self.c + ch])
    }
}

#[allow(clippy::too_many_arguments)]
fn conv_ref(
    x: &Nhwc,
    f: &[f32],
    fshape: [usize; 4],
    bias: &[f32],
    depthwise: bool,
    p: Padding,
    s: [usize; 2],
    d: [usize; 2],
    act: Activation,
) -> (usize, usize, usize, Vec<f32>) {
    let (kh, kw) = (fshape[1], fshape[2]);
    let cout = if depthwise { fshape[3] } else { fshape[0] };
    let (oh, pt) = pad_ref(p, x.h, kh, s[0], d[0]);
    let (ow, pl) = pad_ref(p, x.w, kw, s[1], d[1]);
    let mult = cout / x.c;
    let mut out = vec![0f32; oh * ow * cout];
    for oy in 0..oh {
        for ox in 0..ow {
            for oc in 0..cout {
                let mut acc = bias.get(oc).copied().unwrap_or(0.0);
                for ky in 0..kh {
                    for kx in 0..kw {
                        let iy = (oy * s[0] + ky * d[0]) as isize - pt as isize;
                        let ix = (ox * s[1] + kx * d[1]) as isize - pl as isize;
                        if depthwise {
                            if let Some(v) = x.at(iy, ix, oc / mult) {
                                acc += v * f[(ky * kw + kx) * cout + oc];
                            }
                        } else {
                            for ic in 0..x.c {
                                if let Some(v) = x.at(iy, ix, ic) {
                                    acc += v * f[((oc * kh + ky) * kw + kx) * x.c + ic];
                                }
                            }
                        }
                    }
                }
                out[(oy * ow + ox) * cout + oc] = act_ref(act, acc);
            }
        }
    }
    (oh, ow, cout, out)
}

#[test]
fn conv_2d_matches_reference_for_padding_stride_dilation_and_activations() {
    let mut rng = StdRng::seed_from_u64(1);
    let cases = [
        (Padding::Same, [2, 2], [1, 1], Activation::None, 3, 9, 8),
        (Padding::Same, [1, 1], [1, 1], Activation::Relu, 3, 7, 7),
        (Padding::Valid, [2, 1], [1, 1], Activation::Relu6, 3, 9, 6),
        (Padding::Same, [1, 2], [2, 2], Activation::ReluN1To1, 3, 8, 9),
        (Padding::Valid, [1, 1], [1, 1], Activation::Tanh, 1, 5, 4),
        (Padding::Same, [2, 2], [1, 1], Activation::None, 2, 8, 8),
    ];
    for (padding, stride, dil, act, k, h, w) in cases {
        let (cin, cout) = (3usize, 4usize);
        let x = rand_vec(&mut rng, h * w * cin);
        let f = rand_vec(&mut rng, cout * k * k * cin);
        let b = rand_vec(&mut rng, cout);
        let (oh, ow, _, want) =
            conv_ref(&Nhwc { v: &x, h, w, c: cin }, &f, [cout, k, k, cin], &b, false, padding, stride, dil, act);
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, cin as i32]);
        let fi = g.cf(&[cout as i32, k as i32, k as i32, cin as i32], &f);
        let bi = g.cf(&[cout as i32], &b);
        let o = g.output(&[1, oh as i32, ow as i32, cout as i32]);
        g.op(
            op::CONV_2D,
            &[xi, fi, bi],
            &[o],
            Options::Conv2d {
                padding,
                stride_w: stride[1] as i32,
                stride_h: stride[0] as i32,
                activation: act,
                dilation_w: dil[1] as i32,
                dilation_h: dil[0] as i32,
            },
        );
        let got = g.run(&[&x]);
        assert_close(&got[0], &want, 1e-4, &format!("conv {padding:?} s{stride:?} d{dil:?} {act:?} k{k}"));
    }
}

#[test]
fn depthwise_conv_2d_matches_reference_with_depth_multiplier() {
    let mut rng = StdRng::seed_from_u64(2);
    for (padding, stride, mult, act, h, w) in [
        (Padding::Same, [2, 2], 1usize, Activation::Relu, 9, 8),
        (Padding::Valid, [1, 1], 2, Activation::None, 6, 7),
        (Padding::Same, [1, 1], 1, Activation::Relu6, 5, 5),
    ] {
        let (cin, k) = (3usize, 3usize);
        let cout = cin * mult;
        let x = rand_vec(&mut rng, h * w * cin);
        let f = rand_vec(&mut rng, k * k * cout);
        let b = rand_vec(&mut rng, cout);
        let (oh, ow, _, want) =
            conv_ref(&Nhwc { v: &x, h, w, c: cin }, &f, [1, k, k, cout], &b, true, padding, stride, [1, 1], act);
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, cin as i32]);
        let fi = g.cf(&[1, k as i32, k as i32, cout as i32], &f);
        let bi = g.cf(&[cout as i32], &b);
        let o = g.output(&[1, oh as i32, ow as i32, cout as i32]);
        g.op(
            op::DEPTHWISE_CONV_2D,
            &[xi, fi, bi],
            &[o],
            Options::DepthwiseConv2d {
                padding,
                stride_w: stride[1] as i32,
                stride_h: stride[0] as i32,
                depth_multiplier: mult as i32,
                activation: act,
                dilation_w: 1,
                dilation_h: 1,
            },
        );
        let got = g.run(&[&x]);
        assert_close(&got[0], &want, 1e-4, &format!("depthwise {padding:?} s{stride:?} m{mult}"));
    }
}

#[test]
fn max_pool_2d_matches_reference_and_ignores_padding() {
    let mut rng = StdRng::seed_from_u64(3);
    for (padding, s, k, h, w) in
        [(Padding::Same, 2usize, 3usize, 7usize, 8usize), (Padding::Valid, 2, 2, 8, 6), (Padding::Same, 1, 3, 5, 5)]
    {
        let c = 2;
        // Negative inputs: a zero-padded pool would leak 0 into border maxima.
        let x: Vec<f32> = rand_vec(&mut rng, h * w * c).iter().map(|v| v - 2.0).collect();
        let xv = Nhwc { v: &x, h, w, c };
        let (oh, pt) = pad_ref(padding, h, k, s, 1);
        let (ow, pl) = pad_ref(padding, w, k, s, 1);
        let mut want = vec![0f32; oh * ow * c];
        for oy in 0..oh {
            for ox in 0..ow {
                for ch in 0..c {
                    let mut m = f32::NEG_INFINITY;
                    for ky in 0..k {
                        for kx in 0..k {
                            if let Some(v) =
                                xv.at((oy * s + ky) as isize - pt as isize, (ox * s + kx) as isize - pl as isize, ch)
                            {
                                m = m.max(v);
                            }
                        }
                    }
                    want[(oy * ow + ox) * c + ch] = m;
                }
            }
        }
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, c as i32]);
        let o = g.output(&[1, oh as i32, ow as i32, c as i32]);
        g.op(
            op::MAX_POOL_2D,
            &[xi],
            &[o],
            Options::Pool2d {
                padding,
                stride_w: s as i32,
                stride_h: s as i32,
                filter_w: k as i32,
                filter_h: k as i32,
                activation: Activation::None,
            },
        );
        assert_close(&g.run(&[&x])[0], &want, 0.0, &format!("maxpool {padding:?}"));
    }
}

/// TFLite's resize_bilinear reference kernel (ComputeInterpolationValues + blend).
fn resize_ref(x: &Nhwc, oh: usize, ow: usize, align_corners: bool, half_pixel: bool) -> Vec<f32> {
    let scale =
        |i: usize, o: usize| if align_corners && o > 1 { (i - 1) as f32 / (o - 1) as f32 } else { i as f32 / o as f32 };
    let (sy, sx) = (scale(x.h, oh), scale(x.w, ow));
    let interp = |v: usize, s: f32, n: usize| {
        let sv = if half_pixel { (v as f32 + 0.5) * s - 0.5 } else { v as f32 * s };
        let lo = (sv.floor() as i64).max(0) as usize;
        let hi = (sv.ceil() as i64).min(n as i64 - 1) as usize;
        (sv, lo, hi)
    };
    let mut out = vec![0f32; oh * ow * x.c];
    for y in 0..oh {
        let (iy, y0, y1) = interp(y, sy, x.h);
        for xx in 0..ow {
            let (ix, x0, x1) = interp(xx, sx, x.w);
            for c in 0..x.c {
                let g = |yy: usize, xq: usize| x.v[(yy * x.w + xq) * x.c + c];
                let (dy, dx) = (iy - y0 as f32, ix - x0 as f32);
                out[(y * ow + xx) * x.c + c] = g(y0, x0) * (1.0 - dy) * (1.0 - dx)
                    + g(y0, x1) * (1.0 - dy) * dx
                    + g(y1, x0) * dy * (1.0 - dx)
                    + g(y1, x1) * dy * dx;
            }
        }
    }
    out
}

#[test]
fn resize_bilinear_matches_tflite_for_each_coordinate_mode() {
    let mut rng = StdRng::seed_from_u64(4);
    for (align_corners, half_pixel) in [(false, true), (false, false), (true, false)] {
        for (h, w, oh, ow) in [(4usize, 5usize, 8usize, 10usize), (6, 6, 12, 12), (8, 6, 3, 4), (5, 7, 9, 4)] {
            let c = 3;
            let x = rand_vec(&mut rng, h * w * c);
            let want = resize_ref(&Nhwc { v: &x, h, w, c }, oh, ow, align_corners, half_pixel);
            let mut g = Graph::new();
            let xi = g.input(&[1, h as i32, w as i32, c as i32]);
            let si = g.ci(&[2], &[oh as i32, ow as i32]);
            let o = g.output(&[1, oh as i32, ow as i32, c as i32]);
            g.op(
                op::RESIZE_BILINEAR,
                &[xi, si],
                &[o],
                Options::ResizeBilinear { align_corners, half_pixel_centers: half_pixel },
            );
            assert_close(
                &g.run(&[&x])[0],
                &want,
                1e-5,
                &format!("resize ac={align_corners} hp={half_pixel} {h}x{w}->{oh}x{ow}"),
            );
        }
    }
}

#[test]
fn add_broadcasts_and_applies_fused_relu() {
    let mut rng = StdRng::seed_from_u64(5);
    let (h, w, c) = (3usize, 4usize, 5usize);
    let a = rand_vec(&mut rng, h * w * c);
    let b = rand_vec(&mut rng, h * w * c);
    let bias = rand_vec(&mut rng, c);
    let mut g = Graph::new();
    let ai = g.input(&[1, h as i32, w as i32, c as i32]);
    let bi = g.input(&[1, h as i32, w as i32, c as i32]);
    let ci = g.cf(&[c as i32], &bias);
    let mid = g.inner(&[1, h as i32, w as i32, c as i32]);
    let o = g.output(&[1, h as i32, w as i32, c as i32]);
    g.op(op::ADD, &[ai, bi], &[mid], Options::Add { activation: Activation::Relu });
    g.op(op::ADD, &[mid, ci], &[o], Options::Add { activation: Activation::None });
    let want: Vec<f32> = (0..h * w * c).map(|k| (a[k] + b[k]).max(0.0) + bias[k % c]).collect();
    assert_close(&g.run(&[&a, &b])[0], &want, 1e-6, "add");
}

#[test]
fn pad_reshape_concatenation_logistic() {
    let mut rng = StdRng::seed_from_u64(6);
    let (h, w, c) = (3usize, 4usize, 2usize);
    let x = rand_vec(&mut rng, h * w * c);
    let y = rand_vec(&mut rng, h * w * 3);
    let mut g = Graph::new();
    let xi = g.input(&[1, h as i32, w as i32, c as i32]);
    let yi = g.input(&[1, h as i32, w as i32, 3]);
    // PAD: 1 row above, 2 below, 0 left, 1 right, 1 extra channel after.
    let pads = g.ci(&[4, 2], &[0, 0, 1, 2, 0, 1, 0, 1]);
    let padded = g.output(&[1, h as i32 + 3, w as i32 + 1, c as i32 + 1]);
    g.op(op::PAD, &[xi, pads], &[padded], Options::None);
    // CONCATENATION on channels (axis -1), then RESHAPE to [1, h*w, 5], LOGISTIC.
    let cat = g.inner(&[1, h as i32, w as i32, c as i32 + 3]);
    g.op(op::CONCATENATION, &[xi, yi], &[cat], Options::Concatenation { axis: -1, activation: Activation::None });
    let shape = g.ci(&[3], &[1, -1, 5]);
    let flat = g.inner(&[1, (h * w) as i32, 5]);
    g.op(op::RESHAPE, &[cat, shape], &[flat], Options::None);
    let sig = g.output(&[1, (h * w) as i32, 5]);
    g.op(op::LOGISTIC, &[flat], &[sig], Options::None);
    let got = g.run(&[&x, &y]);

    let (ph, pw, pc) = (h + 3, w + 1, c + 1);
    let mut want_pad = vec![0f32; ph * pw * pc];
    for yy in 0..h {
        for xx in 0..w {
            for ch in 0..c {
                want_pad[((yy + 1) * pw + xx) * pc + ch] = x[(yy * w + xx) * c + ch];
            }
        }
    }
    assert_close(&got[0], &want_pad, 0.0, "pad");
    let mut want_sig = Vec::new();
    for p in 0..h * w {
        for ch in 0..c {
            want_sig.push(x[p * c + ch]);
        }
        for ch in 0..3 {
            want_sig.push(y[p * 3 + ch]);
        }
    }
    let want_sig: Vec<f32> = want_sig.iter().map(|v| 1.0 / (1.0 + (-v).exp())).collect();
    assert_close(&got[1], &want_sig, 1e-6, "concat+reshape+logistic");
}

#[test]
fn narrow_and_wide_convolutions_match_reference_and_take_only_the_image() {
    // 8 output channels: weights declared as overridable graph inputs (kept out of NCHWc);
    // 32: ordinary initialisers. Both must compute the reference, and the session's inputs are
    // the model's image only.
    let mut rng = StdRng::seed_from_u64(17);
    for cout in [8usize, 32] {
        let (h, w, cin, k) = (12usize, 10usize, 16usize, 3usize);
        let x = rand_vec(&mut rng, h * w * cin);
        let f = rand_vec(&mut rng, cout * k * k * cin);
        let b = rand_vec(&mut rng, cout);
        let (oh, ow, _, want) = conv_ref(
            &Nhwc { v: &x, h, w, c: cin },
            &f,
            [cout, k, k, cin],
            &b,
            false,
            Padding::Same,
            [1, 1],
            [1, 1],
            Activation::Relu6,
        );
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, cin as i32]);
        let fi = g.cf(&[cout as i32, k as i32, k as i32, cin as i32], &f);
        let bi = g.cf(&[cout as i32], &b);
        let o = g.output(&[1, oh as i32, ow as i32, cout as i32]);
        let conv = Options::Conv2d {
            padding: Padding::Same,
            stride_w: 1,
            stride_h: 1,
            activation: Activation::Relu6,
            dilation_w: 1,
            dilation_h: 1,
        };
        g.op(op::CONV_2D, &[xi, fi, bi], &[o], conv);
        let proto = convert::convert(&g.m, "test.tflite").unwrap();
        let graph = proto.graph.as_ref().unwrap();
        let narrow = (cout as i64) < convert::NARROW_CONV_CHANNELS;
        assert_eq!(graph.input.len(), if narrow { 3 } else { 1 }, "cout {cout}: graph inputs");
        let model = Model::from_onnx_bytes(&proto.to_bytes(), "test", &RuntimeOptions::default()).unwrap();
        assert_eq!(model.inputs().len(), 1, "cout {cout}: session inputs");
        assert_close(&g.run(&[&x])[0], &want, 1e-4, &format!("conv cout {cout}"));
    }
}

#[test]
fn channel_only_pad_is_exact() {
    // Converted to a 1x1 identity convolution (no Pad node): values must still be exactly
    // Pad's, zeros before and after the channels, for blocked (16) and odd channel counts.
    let mut rng = StdRng::seed_from_u64(16);
    for (c, before, after) in [(16usize, 0usize, 16usize), (3, 2, 1), (32, 5, 0)] {
        let (h, w) = (5usize, 6usize);
        let x: Vec<f32> = rand_vec(&mut rng, h * w * c).iter().map(|v| v * 1e3).collect();
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, c as i32]);
        let pads = g.ci(&[4, 2], &[0, 0, 0, 0, 0, 0, before as i32, after as i32]);
        let pc = before + c + after;
        let padded = g.output(&[1, h as i32, w as i32, pc as i32]);
        g.op(op::PAD, &[xi, pads], &[padded], Options::None);
        let proto = convert::convert(&g.m, "test.tflite").unwrap();
        assert!(proto.graph.as_ref().unwrap().node.iter().all(|n| n.op_type != "Pad"), "channel pad as a conv");
        let got = g.run(&[&x]);
        let mut want = vec![0f32; h * w * pc];
        for p in 0..h * w {
            want[p * pc + before..p * pc + before + c].copy_from_slice(&x[p * c..(p + 1) * c]);
        }
        assert_close(&got[0], &want, 0.0, &format!("channel pad c{c} +{before}/+{after}"));
    }
}

#[test]
fn prelu_with_per_channel_alpha() {
    let mut rng = StdRng::seed_from_u64(7);
    let (h, w, c) = (4usize, 3usize, 6usize);
    let x = rand_vec(&mut rng, h * w * c);
    // Per-channel alpha (converted to depthwise convolutions) and a full-shape alpha (ONNX PRelu).
    for alpha_shape in [vec![1, 1, c as i32], vec![h as i32, w as i32, c as i32]] {
        let n: i32 = alpha_shape.iter().product();
        let alpha = rand_vec(&mut rng, n as usize);
        let mut g = Graph::new();
        let xi = g.input(&[1, h as i32, w as i32, c as i32]);
        let ai = g.cf(&alpha_shape, &alpha);
        let o = g.output(&[1, h as i32, w as i32, c as i32]);
        g.op(op::PRELU, &[xi, ai], &[o], Options::None);
        let want: Vec<f32> =
            x.iter().enumerate().map(|(k, &v)| if v >= 0.0 { v } else { v * alpha[k % n as usize] }).collect();
        assert_close(&g.run(&[&x])[0], &want, 1e-6, &format!("prelu alpha {alpha_shape:?}"));
    }
}

#[test]
fn depth_to_space_uses_tflite_channel_order() {
    let mut rng = StdRng::seed_from_u64(8);
    let (h, w, b, cout) = (3usize, 2usize, 2usize, 3usize);
    let cin = b * b * cout;
    let x = rand_vec(&mut rng, h * w * cin);
    let (oh, ow) = (h * b, w * b);
    let mut want = vec![0f32; oh * ow * cout];
    for oy in 0..oh {
        for ox in 0..ow {
            for c in 0..cout {
                let (iy, ix, by, bx) = (oy / b, ox / b, oy % b, ox % b);
                want[(oy * ow + ox) * cout + c] = x[(iy * w + ix) * cin + (by * b + bx) * cout + c];
            }
        }
    }
    let mut g = Graph::new();
    let xi = g.input(&[1, h as i32, w as i32, cin as i32]);
    let o = g.output(&[1, oh as i32, ow as i32, cout as i32]);
    g.op(op::DEPTH_TO_SPACE, &[xi], &[o], Options::DepthToSpace { block_size: b as i32 });
    assert_close(&g.run(&[&x])[0], &want, 0.0, "depth_to_space");
}

#[test]
fn mean_over_spatial_axes_then_fully_connected() {
    let mut rng = StdRng::seed_from_u64(9);
    let (h, w, c, units) = (4usize, 5usize, 6usize, 7usize);
    let x = rand_vec(&mut rng, h * w * c);
    let wts = rand_vec(&mut rng, units * c);
    let bias = rand_vec(&mut rng, units);
    let mut g = Graph::new();
    let xi = g.input(&[1, h as i32, w as i32, c as i32]);
    let axes = g.ci(&[2], &[1, 2]);
    let mean = g.output(&[1, c as i32]);
    g.op(op::MEAN, &[xi, axes], &[mean], Options::Reducer { keep_dims: false });
    let wi = g.cf(&[units as i32, c as i32], &wts);
    let bi = g.cf(&[units as i32], &bias);
    let fc = g.output(&[1, units as i32]);
    g.op(
        op::FULLY_CONNECTED,
        &[mean, wi, bi],
        &[fc],
        Options::FullyConnected {
            activation: Activation::Relu,
            weights_format: 0,
            keep_num_dims: false,
            asymmetric_quantize_inputs: false,
        },
    );
    // FULLY_CONNECTED flattens a 4-D input to [rows, depth]; no bias.
    let fc2 = g.output(&[3, units as i32]);
    let w2 =
        g.cf(&[units as i32, (h * w * c / 3) as i32], &rand_vec(&mut StdRng::seed_from_u64(10), units * h * w * c / 3));
    g.op(
        op::FULLY_CONNECTED,
        &[xi, w2, -1],
        &[fc2],
        Options::FullyConnected {
            activation: Activation::None,
            weights_format: 0,
            keep_num_dims: false,
            asymmetric_quantize_inputs: false,
        },
    );
    let got = g.run(&[&x]);

    let want_mean: Vec<f32> =
        (0..c).map(|ch| (0..h * w).map(|p| x[p * c + ch]).sum::<f32>() / (h * w) as f32).collect();
    assert_close(&got[0], &want_mean, 1e-6, "mean");
    let want_fc: Vec<f32> =
        (0..units).map(|u| ((0..c).map(|k| want_mean[k] * wts[u * c + k]).sum::<f32>() + bias[u]).max(0.0)).collect();
    assert_close(&got[1], &want_fc, 1e-5, "fully_connected");
    let w2v = rand_vec(&mut StdRng::seed_from_u64(10), units * h * w * c / 3);
    let depth = h * w * c / 3;
    let want_fc2: Vec<f32> = (0..3)
        .flat_map(|r| {
            let (x, w2v) = (&x, &w2v);
            (0..units).map(move |u| (0..depth).map(|k| x[r * depth + k] * w2v[u * depth + k]).sum::<f32>())
        })
        .collect();
    assert_close(&got[2], &want_fc2, 1e-4, "fully_connected flattening");
}

#[test]
fn strided_slice_with_masks_negative_stride_and_shrink() {
    let mut rng = StdRng::seed_from_u64(11);
    let (h, w, c) = (6usize, 7usize, 4usize);
    let x = rand_vec(&mut rng, h * w * c);
    let mut g = Graph::new();
    let xi = g.input(&[1, h as i32, w as i32, c as i32]);
    // [:, 1:6:2, ::-1 (end masked), 2] -> shrink the channel axis.
    let begin = g.ci(&[4], &[0, 1, 0, 2]);
    let end = g.ci(&[4], &[1, 6, 0, 3]);
    let strides = g.ci(&[4], &[1, 2, -1, 1]);
    let o = g.output(&[1, 3, w as i32]);
    g.op(
        op::STRIDED_SLICE,
        &[xi, begin, end, strides],
        &[o],
        Options::StridedSlice {
            begin_mask: 0b0100,
            end_mask: 0b0100,
            ellipsis_mask: 0,
            new_axis_mask: 0,
            shrink_axis_mask: 0b1000,
            offset: false,
        },
    );
    let mut want = Vec::new();
    for y in [1usize, 3, 5] {
        for xx in (0..w).rev() {
            want.push(x[(y * w + xx) * c + 2]);
        }
    }
    assert_close(&g.run(&[&x])[0], &want, 0.0, "strided_slice");
}

fn f32_to_f16_bits(v: f32) -> u16 {
    // Inputs below are exact in half precision (multiples of 1/64 in [-2, 2]): truncation is exact.
    let b = v.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    if v == 0.0 {
        return sign;
    }
    let exp = ((b >> 23) & 0xff) as i32 - 127 + 15;
    assert!(exp > 0 && exp < 31, "value {v} not a normal half");
    sign | ((exp as u16) << 10) | ((b >> 13) & 0x3ff) as u16
}

#[test]
fn dequantize_of_float16_and_densify_of_sparse_weights_fold_into_constants() {
    let mut rng = StdRng::seed_from_u64(12);
    let c = 4usize;
    // A 4x4 block-sparse weight (2x2 blocks, blocks (0,1) and (1,0)) stored as float16 and
    // densified, then dequantized, used as a per-channel addend row by row; plus a dense float16
    // constant through DEQUANTIZE.
    let vals: Vec<f32> = (1..=8).map(|v| v as f32 / 4.0 - 1.0).collect();
    let f16: Vec<u8> = vals.iter().flat_map(|&v| f32_to_f16_bits(v).to_le_bytes()).collect();
    let dim = |sparse: bool, n: i32, seg: &[u32], idx: &[u32]| tflite::DimensionMetadata {
        sparse_csr: sparse,
        dense_size: n,
        array_segments: seg.to_vec(),
        array_indices: idx.to_vec(),
    };
    let sparsity = tflite::Sparsity {
        traversal_order: vec![0, 1, 2, 3],
        block_map: vec![0, 1],
        dim_metadata: vec![
            dim(false, 2, &[], &[]),
            dim(true, 0, &[0, 1, 2], &[1, 0]),
            dim(false, 2, &[], &[]),
            dim(false, 2, &[], &[]),
        ],
    };
    let mut g = Graph::new();
    let xi = g.input(&[1, 4, c as i32]);
    let sparse = g.push(Tensor {
        name: "sparse".into(),
        shape: vec![4, 4],
        dtype: TensorType::Float16,
        data: Some(f16),
        quantization: None,
        sparsity: Some(sparsity),
    });
    let dense16 = g.push(Tensor { dtype: TensorType::Float16, ..Tensor::activation("dense16", &[4, 4]) });
    g.op(op::DENSIFY, &[sparse], &[dense16], Options::None);
    let dense32 = g.inner(&[4, 4]);
    g.op(op::DEQUANTIZE, &[dense16], &[dense32], Options::None);
    let mid = g.inner(&[1, 4, c as i32]);
    g.op(op::ADD, &[xi, dense32], &[mid], Options::Add { activation: Activation::None });
    let halves: Vec<f32> = (0..c).map(|k| k as f32 * 0.5 - 0.75).collect();
    let h16 = g.push(Tensor {
        name: "h16".into(),
        shape: vec![c as i32],
        dtype: TensorType::Float16,
        data: Some(halves.iter().flat_map(|&v| f32_to_f16_bits(v).to_le_bytes()).collect()),
        quantization: None,
        sparsity: None,
    });
    let h32 = g.inner(&[c as i32]);
    g.op(op::DEQUANTIZE, &[h16], &[h32], Options::None);
    let o = g.output(&[1, 4, c as i32]);
    g.op(op::ADD, &[mid, h32], &[o], Options::Add { activation: Activation::None });

    let x = rand_vec(&mut rng, 4 * c);
    #[rustfmt::skip]
    let dense = [
        0., 0., vals[0], vals[1],
        0., 0., vals[2], vals[3],
        vals[4], vals[5], 0., 0.,
        vals[6], vals[7], 0., 0.,
    ];
    let want: Vec<f32> = (0..4 * c).map(|k| x[k] + dense[k] + halves[k % c]).collect();
    assert_close(&g.run(&[&x])[0], &want, 1e-6, "densify+dequantize");
}

fn one_op_error(code: i32, options: Options) -> ConvertError {
    let mut g = Graph::new();
    let xi = g.input(&[1, 4, 4, 2]);
    let o = g.output(&[1, 4, 4, 2]);
    g.op(code, &[xi, xi], &[o], options);
    convert::convert(&g.m, "some_model.tflite").unwrap_err()
}

#[test]
fn unsupported_operator_or_option_is_an_error_naming_operator_option_and_model() {
    let e = one_op_error(18, Options::Unknown(21)).to_string(); // MUL
    assert!(e.contains("some_model.tflite") && e.contains("MUL") && e.contains("unsupported operator"), "{e}");
    let e = one_op_error(op::ADD, Options::Add { activation: Activation::SignBit }).to_string();
    assert!(
        e.contains("some_model.tflite") && e.contains("ADD") && e.contains("fused_activation_function=SignBit"),
        "{e}"
    );
    let e =
        one_op_error(op::RESIZE_BILINEAR, Options::ResizeBilinear { align_corners: true, half_pixel_centers: true })
            .to_string();
    assert!(e.contains("RESIZE_BILINEAR"), "{e}");
    let e = one_op_error(
        op::STRIDED_SLICE,
        Options::StridedSlice {
            begin_mask: 0,
            end_mask: 0,
            ellipsis_mask: 1,
            new_axis_mask: 0,
            shrink_axis_mask: 0,
            offset: false,
        },
    )
    .to_string();
    assert!(e.contains("STRIDED_SLICE") && e.contains("ellipsis_mask=1"), "{e}");
    let e = one_op_error(
        op::FULLY_CONNECTED,
        Options::FullyConnected {
            activation: Activation::None,
            weights_format: 1,
            keep_num_dims: false,
            asymmetric_quantize_inputs: false,
        },
    )
    .to_string();
    assert!(e.contains("FULLY_CONNECTED") && e.contains("weights_format=1"), "{e}");
}

#[test]
fn quantized_activations_are_rejected() {
    let mut g = Graph::new();
    let xi = g.input(&[1, 4]);
    let q = g.push(Tensor {
        dtype: TensorType::Int8,
        quantization: Some(tflite::Quantization { scale: vec![0.1], zero_point: vec![0], quantized_dimension: 0 }),
        ..Tensor::activation("q", &[1, 4])
    });
    g.m.outputs.push(q as usize);
    g.op(op::LOGISTIC, &[xi], &[q], Options::None);
    let e = convert::convert(&g.m, "quant.tflite").unwrap_err().to_string();
    assert!(e.contains("quant.tflite") && e.contains("LOGISTIC") && e.contains("Int8"), "{e}");
}
