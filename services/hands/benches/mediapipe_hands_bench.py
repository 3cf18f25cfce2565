#!/usr/bin/env python3
# MediaPipe 0.10.14 legacy Hands alone (exactly the graph of shared/tools/mediapipe_reference.py),
# per-frame wall and process CPU time on the same frames, repeats and format as the Rust bench
# `hands` (benches/hands.rs), for side-by-side figures:
#   python3 -m venv /tmp/mpvenv && /tmp/mpvenv/bin/pip install mediapipe==0.10.14
#   taskset -c 0 /tmp/mpvenv/bin/python services/hands/benches/mediapipe_hands_bench.py
import glob, os, sys, time
import numpy as np
SHARED = os.environ.get('MIMIC_SHARED_DIR', '/work/shared')
sys.path.insert(0, os.path.join(SHARED, 'tools'))
import cv2
from mediapipe_reference import make_hands

REPEATS = int(os.environ.get('HANDS_BENCH_REPEATS', '3'))


def stats(v):
    s = sorted(v); q = lambda p: s[round((len(s) - 1) * p)]
    return f"median {q(0.5):6.2f} p95 {q(0.95):6.2f} min {s[0]:6.2f}"


dev = sorted(glob.glob(os.path.join(SHARED, 'data/dev/images/*.jpg')))
seq = sorted(glob.glob(os.path.join(SHARED, 'data/dev-sequence/*.jpg')))
load = lambda ps: [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB) for p in ps]
dev, seq = load(dev), load(seq)
blank = np.zeros_like(seq[0])
for name, frames, static in [('dev images (66), static', dev, True), ('dev sequence (49), static', seq, True),
                             ('dev sequence (49), video', seq, False)]:
    wall, cpu = [], []
    for _ in range(REPEATS):
        # A fresh graph per pass is a fresh track; the warm-up on a blank frame sets the graph up
        # (model loading, first inference) without leaving a hand to track.
        hands = make_hands(static, 2, 0.5, 0.5, False)
        hands.process(blank)
        for f in frames:
            w0, c0 = time.perf_counter(), time.process_time()
            hands.process(f)
            wall.append((time.perf_counter() - w0) * 1e3); cpu.append((time.process_time() - c0) * 1e3)
        hands.close()
    print(f"{name:<27} MediaPipe hands wall {stats(wall)} cpu {stats(cpu)} (ms)")
