#!/bin/sh
# Hands stage, ours vs MediaPipe 0.10.14, on one core, in one run (same frames, same machine),
# two alternating passes: the shared runner, hands only (see there for MIMIC_PYTHON etc.):
#   sh services/hands/benches/run.sh
exec sh "$(dirname "$0")/../../pose/benches/run.sh" hands
