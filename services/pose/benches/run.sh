#!/bin/sh
# Pose and hands stages, ours vs MediaPipe 0.10.14, each on one core (taskset -c 0), in one run
# (same frames, same machine), two alternating passes; CPU time is the figure to compare on a
# busy machine:
#   sh services/pose/benches/run.sh [pose] [hands]     (default: both)
# MIMIC_PYTHON: a python with mediapipe==0.10.14 (default .venv-reference/bin/python, made by scripts/setup.sh --reference);
# POSE_BENCH_REPEATS / HANDS_BENCH_REPEATS: passes over each frame set per run (default 3).
set -e
cd "$(dirname "$0")/../../.."
STAGES=${*:-pose hands}
PY=${MIMIC_PYTHON:-.venv-reference/bin/python}
# The release bench binary of a stage (built here, before any timing).
bench_bin() { # package bench
  cargo bench -p "$1" --bench "$2" --no-run --message-format=json \
    | grep -o "\"executable\":\"[^\"]*/$2-[^\"]*\"" | tail -1 | cut -d'"' -f4
}
for s in $STAGES; do
  case $s in
    pose) POSE_BIN=$(bench_bin mimic-pose landmarks); [ -n "$POSE_BIN" ] || { echo "pose bench build failed" >&2; exit 1; } ;;
    hands) HANDS_BIN=$(bench_bin mimic-hands hands); [ -n "$HANDS_BIN" ] || { echo "hands bench build failed" >&2; exit 1; } ;;
    *) echo "unknown stage '$s' (pose, hands)" >&2; exit 2 ;;
  esac
done
"$PY" -c 'import mediapipe' || { echo "no mediapipe in $PY (set MIMIC_PYTHON)" >&2; exit 1; }
uptime
for pass in 1 2; do
  for s in $STAGES; do
    echo "== pass $pass, $s"
    if [ "$s" = pose ]; then taskset -c 0 "$POSE_BIN"; else taskset -c 0 "$HANDS_BIN"; fi
    # MediaPipe's (glog/absl) start-up chatter goes to stderr.
    taskset -c 0 "$PY" services/pose/benches/mediapipe_bench.py --stage "$s" 2>/dev/null
  done
done
uptime
