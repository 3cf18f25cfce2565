//! Logic behind `mimic models ...`: fetch, convert, run, info, bench.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::catalog::ModelCatalog;
use crate::convert::{self, operator_counts};
use crate::onnx;
use crate::runtime::{
    self, read_task_entry, sha256_hex, task_models, Model, Optimization, RuntimeError, RuntimeOptions,
};
use crate::tflite;

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{0}")]
    Usage(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io { path: path.to_path_buf(), source }
}

/// A model named on the command line: a file, or a name from config/models.toml.
pub fn resolve_model(spec: &str) -> Result<PathBuf, CliError> {
    let p = PathBuf::from(spec);
    if p.exists() || spec.contains('/') || spec.contains('.') {
        return Ok(p);
    }
    Ok(ModelCatalog::load_default().map_err(RuntimeError::from)?.path(spec).map_err(RuntimeError::from)?)
}

fn is_task(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("task"))
}

/// Loads a .tflite / .onnx file, or the `inner` model of a .task (required when it has several).
pub fn load_model(path: &Path, inner: Option<&str>, opts: &RuntimeOptions) -> Result<Model, CliError> {
    if is_task(path) {
        let inner = match inner {
            Some(i) => i.to_string(),
            None => {
                let models = task_models(path)?;
                match models.as_slice() {
                    [one] => one.clone(),
                    _ => {
                        return Err(CliError::Usage(format!(
                            "{} holds {} models ({}): choose one with --inner",
                            path.display(),
                            models.len(),
                            models.join(", ")
                        )))
                    }
                }
            }
        };
        Ok(Model::load_from_task(path, &inner, opts)?)
    } else {
        Ok(Model::load(path, opts)?)
    }
}

/// Runs `scripts/fetch-models.sh` (idempotent; it prints each step and pip shows download progress).
pub fn fetch(script: Option<&Path>) -> Result<(), CliError> {
    let script = script
        .map(Path::to_path_buf)
        .unwrap_or_else(|| mimic_common::config::repo_root().join("scripts/fetch-models.sh"));
    if !script.is_file() {
        return Err(CliError::Usage(format!("set-up script {} not found", script.display())));
    }
    let status = std::process::Command::new("bash").arg(&script).status().map_err(io_err(&script))?;
    if !status.success() {
        return Err(CliError::Usage(format!("{} failed ({status})", script.display())));
    }
    Ok(())
}

/// Converts `input` (.tflite or .task) to ONNX. For a .task, one file per inner model:
/// `OUT.onnx` becomes `OUT.<inner name>.onnx`. Returns the files written.
pub fn convert_file(input: &Path, output: &Path) -> Result<Vec<PathBuf>, CliError> {
    let mut written = Vec::new();
    let mut write_one = |bytes: &[u8], label: &str, out: PathBuf| -> Result<(), CliError> {
        let t0 = Instant::now();
        let proto = convert::convert_tflite(bytes, label).map_err(RuntimeError::from)?;
        let onnx_bytes = proto.to_bytes();
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        std::fs::write(&out, &onnx_bytes).map_err(io_err(&out))?;
        tracing::info!(model = label, output = %out.display(), ms = format!("{:.1}", t0.elapsed().as_secs_f64() * 1e3), bytes = onnx_bytes.len(), "converted");
        written.push(out);
        Ok(())
    };
    if is_task(input) {
        let stem = output.with_extension("");
        for inner in task_models(input)? {
            let (name, bytes) = read_task_entry(input, &inner)?;
            let inner_stem =
                Path::new(&name).file_stem().map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
            let out = PathBuf::from(format!("{}.{inner_stem}.onnx", stem.display()));
            write_one(&bytes, &format!("{}:{name}", input.display()), out)?;
        }
    } else {
        let bytes = std::fs::read(input).map_err(io_err(input))?;
        write_one(&bytes, &input.display().to_string(), output.to_path_buf())?;
    }
    Ok(written)
}

pub fn read_npy_f32(path: &Path) -> Result<(Vec<u64>, Vec<f32>), CliError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(io_err(path))?;
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype();
    let data = npy
        .into_vec::<f32>()
        .map_err(|e| CliError::Usage(format!("{}: need a float32 array ({dtype:?}): {e}", path.display())))?;
    Ok((shape, data))
}

pub fn write_npy_f32(path: &Path, shape: &[u64], data: &[f32]) -> Result<(), CliError> {
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    use npyz::WriterBuilder;
    let mut w = npyz::WriteOptions::<f32>::new()
        .default_dtype()
        .shape(shape)
        .writer(std::io::BufWriter::new(f))
        .begin_nd()
        .map_err(io_err(path))?;
    w.extend(data.iter().copied()).map_err(io_err(path))?;
    w.finish().map_err(io_err(path))
}

/// A tensor name usable as a file name.
pub fn file_name_for(tensor: &str) -> String {
    tensor.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}

/// `mimic models run`: inputs from .npy files in model input order, one `<name>.npy` per output.
pub fn run_model(
    model: &Path,
    inner: Option<&str>,
    inputs: &[PathBuf],
    output_dir: &Path,
    opts: &RuntimeOptions,
) -> Result<Vec<PathBuf>, CliError> {
    let mut m = load_model(model, inner, opts)?;
    if inputs.len() != m.inputs().len() {
        let names: Vec<_> = m.inputs().iter().map(|i| format!("{} {:?}", i.name, i.shape)).collect();
        return Err(CliError::Usage(format!(
            "{} takes {} inputs ({}), got {}",
            model.display(),
            names.len(),
            names.join(", "),
            inputs.len()
        )));
    }
    let mut arrays = Vec::new();
    for (p, info) in inputs.iter().zip(m.inputs()) {
        let (shape, data) = read_npy_f32(p)?;
        let want: Vec<u64> = info.shape.iter().map(|&d| d.max(1) as u64).collect();
        if shape != want {
            return Err(CliError::Usage(format!(
                "{}: shape {shape:?}, but input {} needs {:?}",
                p.display(),
                info.name,
                info.shape
            )));
        }
        arrays.push(data);
    }
    let refs: Vec<&[f32]> = arrays.iter().map(Vec::as_slice).collect();
    let outs = m.run(&refs)?;
    std::fs::create_dir_all(output_dir).map_err(io_err(output_dir))?;
    let mut written = Vec::new();
    for (info, data) in m.outputs().iter().zip(&outs) {
        let path = output_dir.join(format!("{}.npy", file_name_for(&info.name)));
        let shape: Vec<u64> = info.shape.iter().map(|&d| d.max(1) as u64).collect();
        write_npy_f32(&path, &shape, data)?;
        written.push(path);
    }
    Ok(written)
}

fn tflite_info(bytes: &[u8], label: &str, out: &mut String) -> Result<(), CliError> {
    let m = tflite::parse(bytes)
        .map_err(|source| RuntimeError::Convert(convert::ConvertError::Flatbuffer { model: label.into(), source }))?;
    let _ = writeln!(out, "{label}: TFLite, sha256 {}", sha256_hex(bytes));
    let tensor_line = |i: usize| {
        let t = &m.tensors[i];
        format!("  {} {:?} {}", t.name, t.shape, t.dtype)
    };
    let _ = writeln!(out, "inputs:");
    for &i in &m.inputs {
        let _ = writeln!(out, "{}", tensor_line(i));
    }
    let _ = writeln!(out, "outputs:");
    for &i in &m.outputs {
        let _ = writeln!(out, "{}", tensor_line(i));
    }
    let _ = writeln!(out, "operators ({} in {} tensors):", m.operators.len(), m.tensors.len());
    for (name, count) in operator_counts(&m) {
        let _ = writeln!(out, "  {name:<20} {count}");
    }
    let sparse = m.tensors.iter().filter(|t| t.sparsity.is_some()).count();
    let f16 = m.tensors.iter().filter(|t| t.data.is_some() && t.dtype == tflite::TensorType::Float16).count();
    let _ = writeln!(out, "constants: {f16} float16, {sparse} sparse");
    match convert::convert(&m, label) {
        Ok(p) => {
            let g = p.graph.unwrap_or_default();
            let _ = writeln!(out, "converts: yes ({} ONNX nodes, {} initialisers)", g.node.len(), g.initializer.len());
        }
        Err(e) => {
            let _ = writeln!(out, "converts: NO: {e}");
        }
    }
    Ok(())
}

fn onnx_info(bytes: &[u8], label: &str, out: &mut String) -> Result<(), CliError> {
    let p =
        onnx::ModelProto::from_bytes(bytes).map_err(|e| CliError::Usage(format!("{label}: not an ONNX model: {e}")))?;
    let g = p.graph.unwrap_or_default();
    let _ = writeln!(
        out,
        "{label}: ONNX (ir {}, producer {} {}), sha256 {}",
        p.ir_version,
        p.producer_name,
        p.producer_version,
        sha256_hex(bytes)
    );
    let inits: std::collections::HashSet<&str> = g.initializer.iter().map(|t| t.name.as_str()).collect();
    let _ = writeln!(out, "inputs:");
    for v in g.input.iter().filter(|v| !inits.contains(v.name.as_str())) {
        let _ = writeln!(out, "  {} {:?}", v.name, onnx::value_info_shape(v));
    }
    let _ = writeln!(out, "outputs:");
    for v in &g.output {
        let _ = writeln!(out, "  {} {:?}", v.name, onnx::value_info_shape(v));
    }
    let mut counts: Vec<(String, usize)> = Vec::new();
    for n in &g.node {
        match counts.iter_mut().find(|(k, _)| *k == n.op_type) {
            Some((_, c)) => *c += 1,
            None => counts.push((n.op_type.clone(), 1)),
        }
    }
    let _ = writeln!(out, "operators ({} nodes, {} initialisers):", g.node.len(), g.initializer.len());
    for (name, count) in counts {
        let _ = writeln!(out, "  {name:<20} {count}");
    }
    Ok(())
}

/// `mimic models info`'s CPU section: the CPU, its features, how its integer kernels sum, and
/// for each `(stage, configured precision, runs in video mode)` what its landmark model runs in.
pub fn precision_report(stages: &[(&str, crate::LandmarkPrecision, bool)]) -> String {
    let cpu = crate::cpu::host();
    let mut out = String::new();
    let _ = writeln!(out, "cpu: {} ({})", cpu.model, cpu.arch);
    let _ = writeln!(out, "features: {}", cpu.features_text());
    let _ = writeln!(out, "int8 arithmetic: {}; int8 graphs run {}", cpu.int8.name(), cpu.int8.weights().name());
    let _ = writeln!(out, "landmark models on this CPU:");
    for (stage, precision, video) in stages {
        let mode = if *video { "video" } else { "static" };
        let _ = writeln!(
            out,
            "  {stage:<6} {} in {mode} mode, {} in {} mode",
            precision.describe(*video),
            precision.for_mode(!*video).name(),
            if *video { "static" } else { "video" }
        );
    }
    out
}

/// `mimic models info`: inputs, outputs, operators and their counts (each inner model of a .task).
pub fn info(path: &Path) -> Result<String, CliError> {
    let mut out = String::new();
    if is_task(path) {
        let entries = runtime::task_entries(path)?;
        let _ = writeln!(out, "{}: .task bundle with {}", path.display(), entries.join(", "));
        for inner in entries.iter().filter(|n| n.ends_with(".tflite")) {
            let (name, bytes) = read_task_entry(path, inner)?;
            let _ = writeln!(out);
            tflite_info(&bytes, &name, &mut out)?;
        }
        return Ok(out);
    }
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let label = path.display().to_string();
    if bytes.len() >= 8 && &bytes[4..8] == b"TFL3" {
        tflite_info(&bytes, &label, &mut out)?;
    } else {
        onnx_info(&bytes, &label, &mut out)?;
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Benchmark

/// What `mimic models bench` measures when no model is named: every model the set-up fetches.
pub const DEFAULT_BENCH_MODELS: [&str; 6] = [
    "pose_detection",
    "pose_landmark_full",
    "palm_detection_full",
    "palm_detection_lite",
    "hand_landmark_full",
    "hand_landmark_lite",
];

#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub models: Vec<String>,
    pub iterations: usize,
    pub warmup: usize,
    pub threads: Vec<usize>,
    pub levels: Vec<Optimization>,
    /// Pool-thread spinning settings measured with more than one thread (false is what the
    /// services use; true is ONNX Runtime's default).
    pub spin: Vec<bool>,
    /// Models also measured pruned to the outputs their pipeline reads (model name, outputs).
    pub pipeline_outputs: Vec<(String, Vec<usize>)>,
    /// Also time the TFLite interpreter (ai-edge-litert) when a Python that has it is found.
    pub tflite: bool,
}

impl BenchOptions {
    /// Every fetched model, 1 and 2 threads, the levels that differ, both spinning settings,
    /// the pose pipeline's pruned landmark graph, TFLite alongside.
    pub fn defaults() -> Self {
        Self {
            models: DEFAULT_BENCH_MODELS.map(String::from).to_vec(),
            iterations: 50,
            warmup: 5,
            threads: vec![1, 2],
            levels: vec![Optimization::Basic, Optimization::Extended, Optimization::All],
            spin: vec![false, true],
            pipeline_outputs: default_pipeline_outputs(),
            tflite: true,
        }
    }
}

/// The graphs the pipelines run where they differ from the full model: the pose stage's
/// landmark session without the segmentation mask.
pub fn default_pipeline_outputs() -> Vec<(String, Vec<usize>)> {
    vec![("pose_landmark_full".to_string(), crate::catalog::POSE_LANDMARK_PIPELINE_OUTPUTS.to_vec())]
}

#[derive(Debug, Clone)]
pub struct LatencyStats {
    pub median_ms: f64,
    pub p95_ms: f64,
    pub min_ms: f64,
}

pub fn stats(mut ms: Vec<f64>) -> LatencyStats {
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    LatencyStats { median_ms: q(0.5), p95_ms: q(0.95), min_ms: ms[0] }
}

/// Deterministic input in [0, 1) (golden input 1 when the model has one).
fn bench_input(name: &str, len: usize) -> Vec<f32> {
    let golden = mimic_common::config::shared_dir().join("golden/models").join(name).join("input_1.npy");
    if let Ok((_, v)) = read_npy_f32(&golden) {
        if v.len() == len {
            return v;
        }
    }
    let mut s: u32 = 0x9e37_79b9;
    (0..len)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 8) as f32 / (1u32 << 24) as f32
        })
        .collect()
}

/// A Python interpreter that can import ai_edge_litert: `$MIMIC_TFLITE_PYTHON`, `$MIMIC_PYTHON`,
/// `.venv-reference/bin/python` (scripts/setup.sh --reference), `.venv/bin/python`, `python3`,
/// the first that works.
pub fn tflite_python() -> Option<PathBuf> {
    let mut candidates: Vec<PathBuf> = ["MIMIC_TFLITE_PYTHON", "MIMIC_PYTHON"]
        .iter()
        .filter_map(|v| std::env::var_os(v).filter(|p| !p.is_empty()).map(PathBuf::from))
        .collect();
    let root = mimic_common::config::repo_root();
    candidates.push(root.join(".venv-reference/bin/python"));
    candidates.push(root.join(".venv/bin/python"));
    candidates.push(PathBuf::from("python3"));
    candidates.into_iter().find(|py| python_imports(py, "ai_edge_litert, numpy"))
}

fn python_imports(python: &Path, modules: &str) -> bool {
    std::process::Command::new(python)
        .args(["-c", &format!("import {modules}")])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// ort and TFLite alternating in one process (services/vision/tools/ort_vs_tflite.py) on the
/// graphs in `onnx` (file, TFLite model), its table copied to `out`.
fn interleaved_comparison(
    python: &Path,
    onnx: &[(PathBuf, PathBuf)],
    opts: &BenchOptions,
    out: &mut dyn std::io::Write,
) -> Result<(), String> {
    let script = mimic_common::config::repo_root().join("services/vision/tools/ort_vs_tflite.py");
    let threads: Vec<String> = opts.threads.iter().map(usize::to_string).collect();
    let spin: Vec<&str> = opts.spin.iter().map(|&s| if s { "1" } else { "0" }).collect();
    let blocks = opts.iterations.div_ceil(5).max(1).to_string();
    let result = std::process::Command::new(python)
        .arg(&script)
        .args(["--threads", &threads.join(","), "--spin", &spin.join(","), "--blocks", &blocks])
        .args(onnx.iter().map(|(o, t)| format!("{}={}", o.display(), t.display())))
        .output()
        .map_err(|e| format!("{}: {e}", script.display()))?;
    if !result.status.success() {
        let err = String::from_utf8_lossy(&result.stderr);
        return Err(format!("{} failed: {}", script.display(), err.lines().last().unwrap_or("")));
    }
    let _ = out.write_all(&result.stdout);
    Ok(())
}

/// TFLite latency per thread count for one model file (services/vision/tools/tflite_bench.py),
/// and the ai-edge-litert version.
fn tflite_latency(
    python: &Path,
    model: &Path,
    opts: &BenchOptions,
) -> Result<(Vec<(usize, LatencyStats)>, String), String> {
    let script = mimic_common::config::repo_root().join("services/vision/tools/tflite_bench.py");
    let threads: Vec<String> = opts.threads.iter().map(usize::to_string).collect();
    let out = std::process::Command::new(python)
        .arg(&script)
        .args(["--json", "--iterations", &opts.iterations.to_string(), "--warmup", &opts.warmup.to_string()])
        .args(["--threads", &threads.join(",")])
        .arg("--golden")
        .arg(mimic_common::config::shared_dir().join("golden/models"))
        .arg(model)
        .output()
        .map_err(|e| format!("{}: {e}", script.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!("{} failed: {}", script.display(), err.lines().last().unwrap_or("")));
    }
    let mut rows = Vec::new();
    let mut version = String::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| format!("{line:?}: {e}"))?;
        let f = |k: &str| v[k].as_f64().ok_or_else(|| format!("{line:?}: no {k}"));
        rows.push((
            f("threads")? as usize,
            LatencyStats { median_ms: f("median_ms")?, p95_ms: f("p95_ms")?, min_ms: f("min_ms")? },
        ));
        version = v["litert"].as_str().unwrap_or("").to_string();
    }
    Ok((rows, version))
}

/// One measured configuration of a model under ort.
struct OrtResult {
    model: String,
    graph: String,
    convert_ms: f64,
    threads: usize,
    spin: bool,
    level: Optimization,
    stats: LatencyStats,
}

fn time_model(m: &mut Model, name: &str, opts: &BenchOptions) -> Result<LatencyStats, CliError> {
    let x = bench_input(name, m.inputs()[0].len());
    let inputs: Vec<Vec<f32>> =
        m.inputs().iter().enumerate().map(|(k, i)| if k == 0 { x.clone() } else { vec![0.0; i.len()] }).collect();
    let refs: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
    for _ in 0..opts.warmup {
        m.run(&refs)?;
    }
    let mut ms = Vec::with_capacity(opts.iterations);
    for _ in 0..opts.iterations.max(1) {
        let t0 = Instant::now();
        m.run(&refs)?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(stats(ms))
}

/// `mimic models bench`: per model, conversion time and ort latency for each graph (the full
/// model, and the pruned graph a pipeline runs), thread count, spinning setting and
/// optimisation level, then TFLite's latency for the same model file and input; ends with a
/// summary of the fastest setting per model, graph and thread count next to TFLite.
pub fn bench(opts: &BenchOptions, out: &mut dyn std::io::Write) -> Result<(), CliError> {
    let w = |out: &mut dyn std::io::Write, s: String| {
        let _ = writeln!(out, "{s}");
        let _ = out.flush();
    };
    let python = if opts.tflite { tflite_python() } else { None };
    w(
        out,
        format!(
            "latency in ms over {} runs after {} warm-up runs (input in, outputs out); convert = TFLite parse + \
             ONNX build (+ pruning) + encode, median of 5",
            opts.iterations, opts.warmup
        ),
    );
    match (&python, opts.tflite) {
        (Some(py), _) => w(out, format!("TFLite: ai-edge-litert via {} (XNNPACK delegate)", py.display())),
        (None, true) => w(
            out,
            "TFLite: not measured (no Python with ai_edge_litert: pip install ai-edge-litert, or set \
             MIMIC_TFLITE_PYTHON)"
                .into(),
        ),
        (None, false) => {}
    }
    let header = format!(
        "{:<20} {:<22} {:>8} {:>3} {:>4} {:>8} {:>8} {:>8} {:>8}",
        "model", "graph", "convert", "thr", "spin", "level", "median", "p95", "min"
    );
    w(out, header);
    let interleave_dir = std::env::temp_dir().join(format!("mimic-bench-{}", std::process::id()));
    let interleave = python.as_ref().filter(|py| python_imports(py, "onnxruntime"));
    let mut interleave_graphs: Vec<(PathBuf, PathBuf)> = Vec::new();
    let mut results: Vec<OrtResult> = Vec::new();
    let mut tflite: Vec<(String, usize, LatencyStats)> = Vec::new();
    let mut litert_version = String::new();
    for name in &opts.models {
        let path = resolve_model(name)?;
        let bytes = std::fs::read(&path).map_err(io_err(&path))?;
        let mut graphs: Vec<(String, Option<Vec<usize>>)> = vec![("full".into(), None)];
        for (model, outputs) in &opts.pipeline_outputs {
            if model == name {
                let list = outputs.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
                graphs.push((format!("pipeline[{list}]"), Some(outputs.clone())));
            }
        }
        // With a calibration (`mimic models calibrate`), each graph also in int8, where the
        // ranges cover it (a calibration made on the pruned graph lacks the pruned-away tensors).
        let calibration = ModelCatalog::load_default()
            .ok()
            .and_then(|c| crate::runtime::load_calibration(&c.calibration_dir(), &sha256_hex(&bytes), name).ok());
        let mut variants: Vec<(String, Option<Vec<usize>>, bool)> =
            graphs.iter().map(|(g, o)| (g.clone(), o.clone(), false)).collect();
        if calibration.is_some() {
            variants.extend(graphs.iter().map(|(g, o)| (format!("{g}-int8"), o.clone(), true)));
        }
        for (graph, outputs, int8) in &variants {
            let mut conv_ms = Vec::new();
            let mut onnx_bytes = Vec::new();
            let mut quantised = true;
            for _ in 0..5 {
                let t0 = Instant::now();
                let mut proto = convert::convert_tflite(&bytes, name).map_err(RuntimeError::from)?;
                if let Some(o) = outputs {
                    crate::runtime::prune(&mut proto, name, o)?;
                }
                if let (true, Some(c)) = (*int8, &calibration) {
                    quantised =
                        crate::quantize::quantize(&mut proto, &c.ranges, crate::cpu::host().int8.weights()).is_ok();
                }
                onnx_bytes = proto.to_bytes();
                conv_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            if !quantised {
                continue;
            }
            let convert_ms = stats(conv_ms).median_ms;
            if interleave.is_some() && path.extension().is_some_and(|e| e == "tflite") {
                let file =
                    interleave_dir.join(format!("{name}.{}.onnx", graph.replace(['[', ']'], "").replace(',', ".")));
                if std::fs::create_dir_all(&interleave_dir).and_then(|_| std::fs::write(&file, &onnx_bytes)).is_ok() {
                    interleave_graphs.push((file, path.clone()));
                }
            }
            for &threads in &opts.threads {
                let spins: Vec<bool> = if threads > 1 { opts.spin.clone() } else { vec![false] };
                for spin in spins {
                    for &level in &opts.levels {
                        let ro = RuntimeOptions {
                            intra_threads: threads,
                            intra_spinning: spin,
                            optimization: level,
                            ..Default::default()
                        };
                        let mut m = Model::from_onnx_bytes(&onnx_bytes, name, &ro)?;
                        let s = time_model(&mut m, name, opts)?;
                        w(
                            out,
                            format!(
                                "{name:<20} {graph:<22} {convert_ms:>8.1} {threads:>3} {:>4} {:>8} {:>8.2} {:>8.2} {:>8.2}",
                                if spin { "on" } else { "off" },
                                level.name(),
                                s.median_ms,
                                s.p95_ms,
                                s.min_ms
                            ),
                        );
                        results.push(OrtResult {
                            model: name.clone(),
                            graph: graph.clone(),
                            convert_ms,
                            threads,
                            spin,
                            level,
                            stats: s,
                        });
                    }
                }
            }
        }
        if let Some(py) = &python {
            match tflite_latency(py, &path, opts) {
                Ok((rows, version)) => {
                    litert_version = version;
                    for (threads, s) in rows {
                        w(
                            out,
                            format!(
                                "{name:<20} {:<22} {:>8} {threads:>3} {:>4} {:>8} {:>8.2} {:>8.2} {:>8.2}",
                                "TFLite", "", "", "xnnpack", s.median_ms, s.p95_ms, s.min_ms
                            ),
                        );
                        tflite.push((name.clone(), threads, s));
                    }
                }
                Err(e) => w(out, format!("{name:<20} TFLite: {e}")),
            }
        }
    }
    w(out, String::new());
    w(
        out,
        format!(
            "summary: fastest level per model, graph, threads and spinning (ort median / p95 ms){}",
            if tflite.is_empty() {
                String::new()
            } else {
                format!(
                    " vs TFLite (ai-edge-litert {litert_version}, XNNPACK). TFLite always runs the full \
                     model (it cannot prune outputs): 'full' rows compare the same model, 'pipeline' rows \
                     what the pipeline runs"
                )
            }
        ),
    );
    w(
        out,
        format!(
            "{:<20} {:<22} {:>8} {:>3} {:>4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "model",
            "graph",
            "convert",
            "thr",
            "spin",
            "level",
            "ort med",
            "ort p95",
            "ort min",
            "tfl med",
            "tfl p95",
            "tfl min",
            "ort/tfl"
        ),
    );
    let mut seen: Vec<(String, String, usize, bool)> = Vec::new();
    for r in &results {
        let key = (r.model.clone(), r.graph.clone(), r.threads, r.spin);
        if seen.contains(&key) {
            continue;
        }
        seen.push(key);
        let best = results
            .iter()
            .filter(|o| o.model == r.model && o.graph == r.graph && o.threads == r.threads && o.spin == r.spin)
            .min_by(|a, b| a.stats.median_ms.total_cmp(&b.stats.median_ms))
            .expect("r itself");
        let tfl = tflite.iter().find(|(m, t, _)| *m == r.model && *t == r.threads).map(|(_, _, s)| s);
        let (tm, tp, tmin, ratio) = match tfl {
            Some(s) => (
                format!("{:.2}", s.median_ms),
                format!("{:.2}", s.p95_ms),
                format!("{:.2}", s.min_ms),
                format!("{:.2}", best.stats.median_ms / s.median_ms),
            ),
            None => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        w(
            out,
            format!(
                "{:<20} {:<22} {:>8.1} {:>3} {:>4} {:>8} {:>8.2} {:>8.2} {:>8.2} {tm:>8} {tp:>8} {tmin:>8} {ratio:>8}",
                best.model,
                best.graph,
                best.convert_ms,
                best.threads,
                if best.spin { "on" } else { "off" },
                best.level.name(),
                best.stats.median_ms,
                best.stats.p95_ms,
                best.stats.min_ms
            ),
        );
    }
    if let (Some(py), None) = (&python, interleave) {
        w(out, String::new());
        w(
            out,
            format!(
                "ort and TFLite alternating in one process: not measured ({} has no onnxruntime: pip install \
                 models/wheels/onnxruntime-1.31.1-*.whl)",
                py.display()
            ),
        );
    }
    if let Some(py) = interleave {
        w(out, String::new());
        w(
            out,
            format!(
                "ort (Python onnxruntime, same library) and TFLite alternating in one process, {} runs each, \
                 ms (same load for both; TFLite runs the full model for 'pipeline' graphs):",
                opts.iterations.div_ceil(5).max(1) * 5
            ),
        );
        if let Err(e) = interleaved_comparison(py, &interleave_graphs, opts, out) {
            w(out, format!("interleaved comparison: {e}"));
        }
        let _ = std::fs::remove_dir_all(&interleave_dir);
    }
    Ok(())
}
