#!/usr/bin/env bash
# Sets up everything the tests need, then runs the whole test suite. `.ci/run` calls exactly this.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
scripts/setup.sh --test
export MIMIC_PYTHON="$root/.venv/bin/python"
status=0
cargo test --workspace --no-fail-fast || status=$?
# The camera path (nokhwa, behind the `camera` feature so that the default build needs no V4L2
# headers): build it and run capture's unit tests with it, including the "no such camera" error.
cargo test -p mimic-capture --features camera --lib
exit $status
