#!/usr/bin/env python3
# One MediaPipe 0.10.14 legacy stage alone, Pose or Hands (exactly the graphs of
# shared/tools/mediapipe_reference.py): per-frame wall and process CPU time on the same frames,
# with the same repeats and in the same format as our benches (services/pose/benches/landmarks.rs,
# services/hands/benches/hands.rs), for side-by-side figures:
#   scripts/setup.sh --reference    (creates .venv-reference with mediapipe==0.10.14)
#   taskset -c 0 .venv-reference/bin/python services/pose/benches/mediapipe_bench.py --stage pose|hands
# (both stages with ours, alternating: sh services/pose/benches/run.sh; the machine's table of
# figures: `mimic bench`, which runs this with --frames samples/gesture --json)
import argparse, glob, json, math, os, sys, time
import numpy as np
SHARED = os.environ.get('MIMIC_SHARED_DIR', '/work/shared')
sys.path.insert(0, os.path.join(SHARED, 'tools'))
import cv2
from mediapipe_reference import make_hands, make_pose

# The settings our estimators' defaults match: full models, 2 hands, thresholds 0.5, smoothing on.
MAKE = {'pose': lambda static: make_pose(static, True, 0.5, 0.5, False),
        'hands': lambda static: make_hands(static, 2, 0.5, 0.5, False)}


def stats(v):
    # Nearest rank rounded half up, as the Rust benches (Python's round() rounds half to even).
    s = sorted(v); q = lambda p: s[math.floor((len(s) - 1) * p + 0.5)]
    return f"median {q(0.5):6.2f} p95 {q(0.95):6.2f} min {s[0]:6.2f}"


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--stage', choices=sorted(MAKE), required=True)
    ap.add_argument('--repeats', type=int, help='passes over each frame set (default: '
                    '$POSE_BENCH_REPEATS / $HANDS_BENCH_REPEATS, else 3), as the Rust benches')
    ap.add_argument('--frames', help='one folder of .jpg frames, run in video mode only (as `mimic bench` '
                    'does on samples/gesture); default: the dev images and the dev sequence, both modes')
    ap.add_argument('--json', action='store_true', help='one JSON line per frame set with every '
                    "frame's wall and CPU ms (for `mimic bench`)")
    args = ap.parse_args()
    repeats = args.repeats or int(os.environ.get(f'{args.stage.upper()}_BENCH_REPEATS', '3'))
    load = lambda d: [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB)
                      for p in sorted(glob.glob(os.path.join(SHARED, d, '*.jpg')))]
    if args.frames:
        seq = load(os.path.abspath(args.frames))
        if not seq:
            sys.exit(f'no .jpg frames in {args.frames}')
        sets = [(f'{os.path.basename(os.path.normpath(args.frames))} ({len(seq)}), video', seq, False)]
    else:
        dev, seq = load('data/dev/images'), load('data/dev-sequence')
        sets = [('dev images (66), static', dev, True), ('dev sequence (49), static', seq, True),
                ('dev sequence (49), video', seq, False)]
    blank = np.zeros_like(seq[0])
    for name, frames, static in sets:
        wall, cpu = [], []
        for _ in range(repeats):
            # A fresh graph per pass is a fresh track. Warm-up: the first frame sets the graph up
            # and runs both models once (as our benches' warm-up frame); the blank frame after it
            # loses the track (video mode), so the pass starts by detecting, as ours after reset().
            graph = MAKE[args.stage](static)
            graph.process(frames[0]); graph.process(blank)
            for f in frames:
                w0, c0 = time.perf_counter(), time.process_time()
                graph.process(f)
                wall.append((time.perf_counter() - w0) * 1e3); cpu.append((time.process_time() - c0) * 1e3)
            graph.close()
        if args.json:
            print(json.dumps({'stage': args.stage, 'set': name, 'wall_ms': wall, 'cpu_ms': cpu}), flush=True)
        else:
            print(f"{name:<27} MediaPipe {args.stage} wall {stats(wall)} cpu {stats(cpu)} (ms)", flush=True)


if __name__ == '__main__':
    main()
