#!/bin/sh
# Hands stage, ours vs MediaPipe 0.10.14, on one core, in one run (same frames, same machine),
# two alternating passes:
#   sh services/hands/benches/run.sh      (MIMIC_PYTHON: a python with mediapipe==0.10.14,
#                                          default /tmp/mpvenv/bin/python)
set -e
cd "$(dirname "$0")/../../.."
BIN=$(cargo bench -p mimic-hands --bench hands --no-run --message-format=json \
  | grep -o '"executable":"[^"]*/hands-[^"]*"' | tail -1 | cut -d'"' -f4)
[ -n "$BIN" ] || { echo "bench build failed" >&2; exit 1; }
uptime
for pass in 1 2; do
  taskset -c 0 "$BIN"
  taskset -c 0 "${MIMIC_PYTHON:-/tmp/mpvenv/bin/python}" services/hands/benches/mediapipe_hands_bench.py 2>/dev/null
done
uptime
