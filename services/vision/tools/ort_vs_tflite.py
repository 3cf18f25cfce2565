#!/usr/bin/env python3
"""ort and TFLite on the same model and input, alternating in one process.

On a shared machine the load changes from second to second; timing ort and TFLite in turns,
in blocks of a few runs (a block's first run discarded), lets both see the same load, which
`mimic models bench` (ort, then TFLite in a subprocess) cannot. Needs
`pip install onnxruntime==1.31.1 ai-edge-litert numpy` (the same ONNX Runtime as the Rust runtime
loads). The ONNX files are the converter's: `mimic models bench` writes them (full and pipeline graphs)
and runs this script when its Python has onnxruntime too; by hand,
`mimic models convert MODEL.tflite OUT.onnx`, or the conversion cache
(models/cache/<sha256>-c<version>[-o<outputs>].onnx).

Usage: ort_vs_tflite.py [--threads 1,2] [--spin 0,1] [--blocks 8] [--block 5] ONNX=TFLITE...
Prints min / median ms of each and ort/TFLite (min); for a pruned ONNX graph, the TFLite model
is still the full one (TFLite cannot skip outputs).
"""
import argparse
import time

import numpy as np
import onnxruntime as ort
from ai_edge_litert.interpreter import Interpreter


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--spin", default="0,1", help="ort intra-op spinning settings (with more than one thread)")
    ap.add_argument("--blocks", type=int, default=8)
    ap.add_argument("--block", type=int, default=5)
    ap.add_argument("pairs", nargs="+", metavar="ONNX=TFLITE")
    a = ap.parse_args()
    ort.set_default_logger_severity(3)
    print(f"{'onnx':<44} {'thr':>3} {'spin':>4} {'ort min':>8} {'ort med':>8} {'tfl min':>8} {'tfl med':>8} {'ort/tfl':>8}")
    for th in [int(t) for t in a.threads.split(",")]:
        for spin in a.spin.split(",") if th > 1 else ["0"]:
            for pair in a.pairs:
                onnx_path, tfl_path = pair.split("=")
                so = ort.SessionOptions()
                so.intra_op_num_threads = th
                so.add_session_config_entry("session.intra_op.allow_spinning", spin)
                s = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
                it = Interpreter(model_path=tfl_path, num_threads=th)
                it.allocate_tensors()
                d = it.get_input_details()[0]
                outs = it.get_output_details()
                x = np.random.default_rng(1).random(d["shape"], np.float32)
                name = s.get_inputs()[0].name

                def run_ort():
                    s.run(None, {name: x})

                def run_tfl():
                    it.set_tensor(d["index"], x)
                    it.invoke()
                    for o in outs:
                        it.get_tensor(o["index"])

                times = {"ort": [], "tfl": []}
                for _ in range(2):
                    run_ort()
                    run_tfl()
                for _ in range(a.blocks):
                    for key, f in (("ort", run_ort), ("tfl", run_tfl)):
                        f()
                        for _ in range(a.block):
                            t0 = time.perf_counter()
                            f()
                            times[key].append((time.perf_counter() - t0) * 1e3)
                o, t = sorted(times["ort"]), sorted(times["tfl"])
                label = onnx_path.rsplit("/", 1)[-1].removesuffix(".onnx")
                label = label if len(label) <= 44 else label[:20] + "..." + label[-21:]
                print(f"{label:<44} {th:>3} {spin:>4} {o[0]:>8.2f} {o[len(o) // 2]:>8.2f} {t[0]:>8.2f} "
                      f"{t[len(t) // 2]:>8.2f} {o[0] / t[0]:>8.2f}", flush=True)


if __name__ == "__main__":
    main()
