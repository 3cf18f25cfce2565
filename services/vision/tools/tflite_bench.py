#!/usr/bin/env python3
"""TFLite interpreter latency for the same models and inputs as `mimic models bench`.

Needs `pip install ai-edge-litert numpy` (optional; used only for the comparison figures).
`mimic models bench` runs this script itself with the first Python that can import
ai_edge_litert ($MIMIC_TFLITE_PYTHON, $MIMIC_PYTHON, .venv-reference/bin/python, .venv/bin/python,
python3).

Usage: tflite_bench.py [--iterations N] [--warmup W] [--threads 1,2] [--golden DIR] [--json]
                       MODEL.tflite...
Times set_tensor + invoke + reading every output (what ort's run does: input in, outputs out),
default delegate (XNNPACK), on the golden input_1.npy of the model (by file stem) when there is
one, else uniform random values in [0, 1). Prints median / p95 / min ms per model and thread
count; --json prints one JSON object per line instead.
"""
import argparse
import importlib.metadata
import json
import os
import time

import numpy as np
from ai_edge_litert.interpreter import Interpreter


def litert_version():
    try:
        return importlib.metadata.version("ai-edge-litert")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--golden", default=None, help="folder with <model>/input_1.npy")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("models", nargs="+")
    a = ap.parse_args()
    threads = [int(t) for t in a.threads.split(",") if t]
    if not a.json:
        print(f"TFLite (ai-edge-litert {litert_version()}, XNNPACK) latency in ms over {a.iterations} runs "
              f"after {a.warmup} warm-up runs")
        print(f"{'model':<22} {'threads':>8} {'median':>9} {'p95':>9} {'min':>9}")
    for path in a.models:
        name = os.path.splitext(os.path.basename(path))[0]
        for th in threads:
            it = Interpreter(model_path=path, num_threads=th)
            it.allocate_tensors()
            inp = it.get_input_details()[0]
            outs = it.get_output_details()
            golden = os.path.join(a.golden, name, "input_1.npy") if a.golden else ""
            x = np.load(golden) if golden and os.path.exists(golden) else None
            if x is None or tuple(x.shape) != tuple(inp["shape"]):
                x = np.random.default_rng(1).random(inp["shape"], np.float32)
            x = x.astype(np.float32)
            for _ in range(a.warmup):
                it.set_tensor(inp["index"], x)
                it.invoke()
            ms = []
            for _ in range(a.iterations):
                t0 = time.perf_counter()
                it.set_tensor(inp["index"], x)
                it.invoke()
                for o in outs:
                    it.get_tensor(o["index"])
                ms.append((time.perf_counter() - t0) * 1e3)
            ms.sort()
            q = lambda p: ms[round((len(ms) - 1) * p)]
            if a.json:
                print(json.dumps({"model": name, "path": path, "threads": th, "median_ms": q(0.5), "p95_ms": q(0.95),
                                  "min_ms": ms[0], "litert": litert_version()}), flush=True)
            else:
                print(f"{name:<22} {th:>8} {q(0.5):>9.2f} {q(0.95):>9.2f} {ms[0]:>9.2f}", flush=True)


if __name__ == "__main__":
    main()
