//! `mimic models`: fetch, convert, inspect, run and benchmark the MediaPipe models
//! (logic in `mimic_vision::cli`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use mimic_vision::cli;
use mimic_vision::{Optimization, RuntimeOptions};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Bring the MediaPipe models and ONNX Runtime into models/ (wraps scripts/fetch-models.sh; idempotent).
    Fetch {
        /// Set-up script to run instead of scripts/fetch-models.sh.
        #[arg(long)]
        script: Option<PathBuf>,
    },
    /// Convert a .tflite (or every model of a .task: OUT.<inner>.onnx) to ONNX.
    Convert {
        /// The .tflite model or .task bundle to convert.
        input: PathBuf,
        /// The .onnx file to write (for a .task, the stem of one file per inner model).
        output: PathBuf,
    },
    /// Run a model (.tflite, .task, .onnx or a name from config/models.toml) on .npy inputs;
    /// writes each output as <tensor name>.npy (float32 little-endian).
    Run {
        /// A model file (.tflite, .task, .onnx) or a model name from config/models.toml.
        model: String,
        /// Input tensors in model input order (float32 .npy, NHWC); repeat for each input.
        #[arg(long = "input", required = true)]
        inputs: Vec<PathBuf>,
        /// Folder for the output tensors (created if missing).
        #[arg(long, alias = "output-dir")]
        out_dir: PathBuf,
        /// Inner model of a .task bundle.
        #[arg(long)]
        inner: Option<String>,
        /// ONNX Runtime's intra-op threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Only these outputs (indices in the model's output order), the graph pruned to what
        /// computes them [default: every output].
        #[arg(long, value_delimiter = ',')]
        outputs: Option<Vec<usize>>,
    },
    /// Inputs, outputs, operators and their counts of MODEL (a file or a name from
    /// config/models.toml), then this CPU, its features and the precision each landmark model
    /// runs in here (config/pose.toml, hands.toml); without MODEL only the latter.
    Info {
        /// A model file (.tflite, .task, .onnx) or a model name from config/models.toml.
        model: Option<String>,
    },
    /// Activation ranges for int8 models (`landmark_precision = "int8"`): runs the pose and hands
    /// stages in float32 over sample images (static mode, then video mode), records the inputs
    /// they feed each model, and writes one calibration file per model into config/models.toml's
    /// `[runtime].calibration_dir`.
    Calibrate {
        /// Images or videos, in order [default: the bundled sample, samples/gesture/*.jpg].
        inputs: Vec<PathBuf>,
        /// Most inputs kept per model.
        #[arg(long, default_value_t = 200)]
        max_inputs: usize,
        /// Folder for the calibration files [default: config/models.toml's calibration_dir].
        #[arg(long)]
        out_dir: Option<PathBuf>,
        /// Do nothing when every landmark model that config/pose.toml and hands.toml run in int8
        /// already has a valid calibration file (what scripts/setup.sh runs).
        #[arg(long)]
        if_missing: bool,
        /// Stop at the first input that cannot be read instead of skipping it with a warning.
        #[arg(long)]
        strict: bool,
    },
    /// ort latency (median, p95) per model, graph (full / pipeline-pruned), intra-op threads, spinning and
    /// optimisation level, conversion time, and TFLite's latency alongside (when ai-edge-litert is installed).
    Bench {
        /// Models (names from config/models.toml or files) [default: all six MediaPipe models].
        models: Vec<String>,
        /// Timed runs per model and setting (at least 1).
        #[arg(long, default_value_t = 50)]
        iterations: usize,
        /// Untimed runs before the timed ones.
        #[arg(long, default_value_t = 5)]
        warmup: usize,
        /// Intra-op thread counts to compare, a comma-separated list.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Optimisation levels to compare, a comma-separated list of disable, basic, extended, layout, all.
        #[arg(long, value_delimiter = ',', default_value = "basic,extended,all")]
        levels: Vec<Optimization>,
        /// Pool-thread spinning settings to compare with more than one thread, a comma-separated
        /// list of on, off (off: the services').
        #[arg(long, value_delimiter = ',', default_value = "off,on", value_parser = parse_on_off)]
        spin: Vec<bool>,
        /// Only the full graphs (not also the pruned graphs the pipelines run).
        #[arg(long)]
        full_only: bool,
        /// Skip the TFLite comparison.
        #[arg(long)]
        no_tflite: bool,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Cmd::Fetch { script } => cli::fetch(script.as_deref()).context("fetching models"),
        Cmd::Convert { input, output } => {
            for p in cli::convert_file(&input, &output).with_context(|| format!("converting {}", input.display()))? {
                println!("{}", p.display());
            }
            Ok(())
        }
        Cmd::Run { model, inputs, out_dir: output_dir, inner, threads, outputs } => {
            let path = cli::resolve_model(&model)?;
            let opts = RuntimeOptions { intra_threads: threads, outputs, ..Default::default() };
            for p in cli::run_model(&path, inner.as_deref(), &inputs, &output_dir, &opts)
                .with_context(|| format!("running {model}"))?
            {
                println!("{}", p.display());
            }
            Ok(())
        }
        Cmd::Info { model } => {
            if let Some(model) = model {
                print!("{}", cli::info(&cli::resolve_model(&model)?)?);
                println!();
            }
            print!("{}", precision_report()?);
            Ok(())
        }
        Cmd::Calibrate { inputs, max_inputs, out_dir, if_missing, strict } => {
            calibrate(inputs, max_inputs, out_dir, if_missing, mimic_common::inputs::InputPolicy { strict })
        }
        Cmd::Bench { models, iterations, warmup, threads, levels, spin, full_only, no_tflite } => {
            let defaults = cli::BenchOptions::defaults();
            let opts = cli::BenchOptions {
                models: if models.is_empty() { defaults.models } else { models },
                iterations: iterations.max(1),
                warmup,
                threads,
                levels,
                spin,
                pipeline_outputs: if full_only { Vec::new() } else { defaults.pipeline_outputs },
                tflite: !no_tflite,
            };
            cli::bench(&opts, &mut std::io::stdout())?;
            Ok(())
        }
    }
}

/// This CPU and what each landmark model runs in on it, as configured.
fn precision_report() -> anyhow::Result<String> {
    let pose = mimic_pose::PoseConfig::load_default().context("pose configuration")?;
    let hands = mimic_hands::HandsConfig::load_default().context("hands configuration")?;
    Ok(mimic_vision::cli::precision_report(&[
        ("pose", pose.landmark_precision, pose.mode == mimic_pose::RunMode::Video),
        ("hands", hands.landmark_precision, hands.mode == mimic_hands::RunMode::Video),
    ]))
}

/// The bundled sample's frames, in name order.
fn sample_frames() -> anyhow::Result<Vec<PathBuf>> {
    let dir = mimic_common::config::resolve_in_repo(std::path::Path::new("samples/gesture"));
    let mut frames: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot read the bundled sample {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("jpg")))
        .collect();
    frames.sort();
    anyhow::ensure!(!frames.is_empty(), "no .jpg frames in {}", dir.display());
    Ok(frames)
}

fn calibrate(
    inputs: Vec<PathBuf>,
    max_inputs: usize,
    out_dir: Option<PathBuf>,
    if_missing: bool,
    policy: mimic_common::inputs::InputPolicy,
) -> anyhow::Result<()> {
    use mimic_perception::landmarks::{self, RunOptions};
    use mimic_vision::calibrate as cal;
    use mimic_vision::runtime::{load_calibration, sha256_hex};
    use mimic_vision::LandmarkPrecision;

    anyhow::ensure!(max_inputs >= 1, "--max-inputs must be at least 1");
    let catalog = mimic_vision::ModelCatalog::load_default().context("config/models.toml")?;
    let out_dir = out_dir.unwrap_or_else(|| catalog.calibration_dir());
    let mut pose = mimic_pose::PoseConfig::load_default().context("pose configuration")?;
    let mut hands = mimic_hands::HandsConfig::load_default().context("hands configuration")?;
    if if_missing {
        // Only the landmark models the configuration runs in int8 (in either mode) need ranges.
        let valid = |precision: LandmarkPrecision, bytes: anyhow::Result<Vec<u8>>| -> anyhow::Result<bool> {
            Ok(precision == LandmarkPrecision::Float32 || load_calibration(&out_dir, &sha256_hex(&bytes?), "").is_ok())
        };
        let pose_ok =
            valid(pose.landmark_precision, mimic_pose::models::landmark_model_bytes(&pose).map_err(Into::into))?;
        let hands_ok =
            valid(hands.landmark_precision, mimic_hands::models::landmark_model_bytes(&hands).map_err(Into::into))?;
        if pose_ok && hands_ok {
            println!("calibration up to date in {}", out_dir.display());
            return Ok(());
        }
    }
    let inputs = if inputs.is_empty() { sample_frames()? } else { inputs };
    // The stages as configured, their landmark models marked int8: while recording, those run
    // in float32 and report their inputs (the ranges are the float graph's).
    pose.landmark_precision = LandmarkPrecision::Int8;
    hands.landmark_precision = LandmarkPrecision::Int8;

    cal::start_recording(max_inputs);
    let mut frames = 0;
    for (mode, hands_from_pose) in [(mimic_pose::RunMode::Static, true), (mimic_pose::RunMode::Video, false)] {
        let opts = RunOptions {
            inputs: inputs.clone(),
            mode,
            pose: Some(pose.clone()),
            hands: Some(hands.clone()),
            flip_for_handedness: false,
            hands_from_pose,
            policy,
        };
        match landmarks::run(&opts, &mut std::io::sink()) {
            Ok(summary) => frames += summary.frames,
            Err(e) => {
                cal::stop_recording();
                return Err(e).context("running the stages on the calibration inputs");
            }
        }
    }
    let recorded = cal::stop_recording();
    let source = format!(
        "mimic models calibrate: {} files, {frames} frames in static then video mode ({} ... {})",
        inputs.len(),
        inputs.first().map(|p| p.display().to_string()).unwrap_or_default(),
        inputs.last().map(|p| p.display().to_string()).unwrap_or_default(),
    );
    let opts = RuntimeOptions::default();
    let mut written = 0;
    for (sha, model) in &recorded {
        if model.inputs.is_empty() {
            println!("{}: not run on these inputs, skipped", model.label);
            continue;
        }
        match cal::calibrate(sha, model, &source, &opts) {
            Ok(c) => {
                let path = mimic_vision::runtime::save_calibration(&out_dir, &c)
                    .with_context(|| format!("writing the calibration of {}", model.label))?;
                println!(
                    "{}: {} tensors from {} of {} inputs -> {}",
                    model.label,
                    c.ranges.len(),
                    c.samples,
                    model.seen,
                    path.display()
                );
                written += 1;
            }
            Err(mimic_vision::RuntimeError::Quantize { .. }) => {
                println!("{}: nothing to quantise, skipped", model.label);
            }
            Err(e) => return Err(e).with_context(|| format!("calibrating {}", model.label)),
        }
    }
    anyhow::ensure!(
        written > 0,
        "no landmark model ran on the {} input files (unreadable, or no person or hand in them?)",
        inputs.len()
    );
    Ok(())
}

fn parse_on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("{s:?}: expected on or off")),
    }
}
