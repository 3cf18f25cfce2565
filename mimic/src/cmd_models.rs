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
    Convert { input: PathBuf, output: PathBuf },
    /// Run a model (.tflite, .task, .onnx or a name from config/models.toml) on .npy inputs;
    /// writes each output as <tensor name>.npy (float32 little-endian).
    Run {
        model: String,
        /// Input tensors in model input order (float32 .npy, NHWC).
        #[arg(long = "input", required = true)]
        inputs: Vec<PathBuf>,
        #[arg(long)]
        output_dir: PathBuf,
        /// Inner model of a .task bundle.
        #[arg(long)]
        inner: Option<String>,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Only these outputs (indices in the model's output order), the graph pruned to what
        /// computes them; default: every output.
        #[arg(long, value_delimiter = ',')]
        outputs: Option<Vec<usize>>,
    },
    /// Inputs, outputs, operators and their counts.
    Info { model: String },
    /// ort latency (median, p95) per model, graph (full / pipeline-pruned), intra-op threads, spinning and
    /// optimisation level, conversion time, and TFLite's latency alongside (when ai-edge-litert is installed).
    Bench {
        /// Models (names from config/models.toml or files); default: all six MediaPipe models.
        models: Vec<String>,
        #[arg(long, default_value_t = 50)]
        iterations: usize,
        #[arg(long, default_value_t = 5)]
        warmup: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Optimisation levels to compare: disable, basic, extended, layout, all.
        #[arg(long, value_delimiter = ',', default_value = "basic,extended,all")]
        levels: Vec<Optimization>,
        /// Pool-thread spinning settings to compare with more than one thread (off: the services').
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
        Cmd::Run { model, inputs, output_dir, inner, threads, outputs } => {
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
            print!("{}", cli::info(&cli::resolve_model(&model)?)?);
            Ok(())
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

fn parse_on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("{s:?}: expected on or off")),
    }
}
