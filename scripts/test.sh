#!/usr/bin/env bash
# Sets up everything the tests need, then runs the whole test suite. `.ci/run` calls exactly this.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
scripts/setup.sh --test
export MIMIC_PYTHON="$root/.venv/bin/python"
# No user config folder: a NICO calibrated on this machine (~/.config/nico-mimic/nico.toml) must
# not change what the tests check against the shipped config/nico.toml.
export MIMIC_USER_CONFIG_DIR=
status=0
cargo test --workspace --no-fail-fast || status=$?
# The build without the camera (`--no-default-features`: no nokhwa, no bindgen): capture's unit
# tests, including the error that names the missing feature.
cargo test -p mimic-capture --no-default-features --lib || status=$?
# The int8 models as an AVX2 CPU without VNNI runs them, whatever CPU runs the suite: QEMU's
# user-mode emulation reports a Haswell CPU, and both ONNX Runtime's kernel choice and ours follow
# it (QEMU cannot emulate AVX-512, so the VNNI side is checked natively, above). The features
# removed are ones QEMU's TCG cannot emulate anyway (it warns about each); none matters to ONNX
# Runtime. Slow: about two minutes.
quantize_test=$(cargo test -p mimic-vision --test quantize --no-run 2>&1 | grep -o 'target/debug/deps/quantize-[0-9a-f]*' | head -n 1)
if [ "$(uname -m)" != x86_64 ]; then
  echo "test.sh: not an x86-64 machine: the AVX2 emulation run is skipped" >&2
elif [ -z "$quantize_test" ]; then
  echo "test.sh: could not find the int8 test binary" >&2
  status=1
else
  echo "test.sh: int8 tests as an AVX2 CPU without VNNI (qemu-x86_64 -cpu Haswell)" >&2
  qemu-x86_64 -cpu Haswell,-pcid,-x2apic,-tsc-deadline,-hle,-invpcid,-rtm "$quantize_test" --exact \
    int8_hand_model_runs_integer_convolutions_and_stays_near_float int8_without_calibration_tells_how_to_make_one \
    || status=$?
fi
exit $status
