#!/usr/bin/env bash
# Sets up everything the tests need, then runs the whole test suite. `.ci/run` calls exactly this.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
scripts/setup.sh --test
export MIMIC_PYTHON="$root/.venv/bin/python"
status=0
cargo test --workspace --no-fail-fast || status=$?
# The build without the camera (`--no-default-features`: no nokhwa, no bindgen): capture's unit
# tests, including the error that names the missing feature.
cargo test -p mimic-capture --no-default-features --lib || status=$?
exit $status
