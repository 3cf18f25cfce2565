#!/usr/bin/env bash
# Sets up NICO Mimic on a Debian machine that has Rust and Python: system packages, a Python
# virtual environment for the tools we borrow from PyPI, MediaPipe's models and ONNX Runtime
# (scripts/fetch-models.sh), then builds the workspace. Idempotent; safe to re-run.
#
#   scripts/setup.sh            # what the main job needs (release build)
#   scripts/setup.sh --test     # also the test-only tools (ROBOTIS DynamixelSDK), debug build
#   scripts/setup.sh --reference  # also .venv-reference: MediaPipe 0.10.14 (from the wheel the
#                                 # model fetch downloads) and ai-edge-litert, the baselines that
#                                 # the perception and model benchmarks time side by side
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
want_test=0
want_reference=0
for arg in "$@"; do
  case "$arg" in
    --test) want_test=1 ;;
    --reference) want_reference=1 ;;
    *) echo "setup: unknown option '$arg' (--test, --reference)" >&2; exit 2 ;;
  esac
done

say() { echo "setup: $*" >&2; }

# 1. System packages (Debian names). ffmpeg: video files in capture (and its tests);
#    libclang-dev: bindgen in iceoryx2's POSIX layer and nokhwa's V4L2 (the camera);
#    python3-venv: the venv below; fonts-dejavu-core: text in evaluation plots; pkg-config, gcc:
#    the C parts of zstd and libjpeg-turbo; nasm: libjpeg-turbo's SIMD (JPEG decode in capture and
#    encode in the recorder 2-2.5x faster; without it the C code is built, same pixels).
pkgs=(ffmpeg libclang-dev python3-venv fonts-dejavu-core pkg-config gcc nasm)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  say "installing system packages: ${missing[*]}"
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -q >&2
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >&2
fi

# 2. Python virtual environment (Debian's system Python refuses pip installs, PEP 668).
if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  python3 -m venv .venv
fi
export MIMIC_PYTHON="$root/.venv/bin/python"
# The tests also run the int8 models as an AVX2 CPU without VNNI would, under QEMU user-mode
# emulation (scripts/test.sh).
if [ $want_test = 1 ] && ! command -v qemu-x86_64 >/dev/null 2>&1; then
  say "installing qemu-user (the int8 tests as an AVX2-only CPU runs them)"
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q qemu-user >&2 \
    || { $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -q >&2 && $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -q qemu-user >&2; }
fi
if [ $want_test = 1 ] && ! .venv/bin/python -c "import dynamixel_sdk" 2>/dev/null; then
  say "installing dynamixel-sdk (ROBOTIS' SDK: the servo emulator's conformance client)"
  .venv/bin/python -m pip install -q --disable-pip-version-check "dynamixel-sdk==4.1.0" >&2
fi

# 3. Models and runtime library.
scripts/fetch-models.sh

# 3b. Reference implementations for the benchmarks (not needed to run or test NICO Mimic).
#     The mediapipe wheel is cp311: it needs a Python 3.11 (Debian 12's python3).
if [ $want_reference = 1 ]; then
  if [ ! -x .venv-reference/bin/python ]; then
    say "creating .venv-reference"
    python3 -m venv .venv-reference
  fi
  # onnxruntime too (the fetched wheel): the model bench then times ort and TFLite alternating in
  # one process, so both see the same machine load.
  if ! .venv-reference/bin/python -c "import mediapipe, ai_edge_litert, onnxruntime" 2>/dev/null; then
    say "installing mediapipe 0.10.14 and onnxruntime 1.31.1 (downloaded wheels) and ai-edge-litert into .venv-reference"
    .venv-reference/bin/python -m pip install -q --disable-pip-version-check \
      models/wheels/mediapipe-0.10.14-*.whl models/wheels/onnxruntime-1.31.1-*.whl "ai-edge-litert==2.3.0" >&2
  fi
  say "reference python: $root/.venv-reference/bin/python (benchmarks find it; MIMIC_PYTHON overrides)"
fi

# 4. Build.
if [ $want_test = 1 ]; then
  say "building (debug, all binaries: the integration tests spawn them)"
  cargo build --workspace --bins >&2
else
  say "building (release)"
  cargo build --release --workspace --bins >&2
fi

# 5. int8 activation ranges for the landmark models that config/hands.toml / pose.toml run in int8
#    (landmark_precision), from the bundled sample; skipped when valid ones exist.
bin=target/release/mimic
[ $want_test = 1 ] && bin=target/debug/mimic
say "calibrating the int8 landmark models (once)"
"$bin" models calibrate --if-missing >&2
say "done"
