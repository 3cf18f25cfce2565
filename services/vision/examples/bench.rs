//! Same figures as `mimic models bench`, without building the whole CLI:
//! `cargo run --release -p mimic-vision --example bench [-- MODEL...]`.
//! TFLite's figures come from the first Python that has ai-edge-litert (`$MIMIC_TFLITE_PYTHON`,
//! `$MIMIC_PYTHON`, `.venv-reference/bin/python`, `.venv/bin/python`, `python3`); when it also has
//! onnxruntime (1.31.1, models/wheels), ort and TFLite are also timed alternating in one process.
//! `MIMIC_BENCH_ITERATIONS` overrides the 50 runs.

fn main() {
    let models: Vec<String> = std::env::args().skip(1).collect();
    let mut opts = mimic_vision::cli::BenchOptions::defaults();
    if !models.is_empty() {
        opts.models = models;
    }
    if let Some(n) = std::env::var("MIMIC_BENCH_ITERATIONS").ok().and_then(|v| v.parse().ok()) {
        opts.iterations = n;
    }
    if let Err(e) = mimic_vision::cli::bench(&opts, &mut std::io::stdout()) {
        eprintln!("bench: {e}");
        std::process::exit(1);
    }
}
