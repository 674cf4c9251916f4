#!/usr/bin/env bash
# Runs the ProMP side-by-side benchmark: mimic-promp (Rust, release build) against the PyPI
# package movement_primitives, in one invocation on identical data, interleaving the two sides
# operation by operation over K rounds so each speed-up ratio compares times taken moments apart.
# Installs the Python dependencies (movement_primitives, numpy, scipy) with pip if they are missing.
# Respects CARGO_TARGET_DIR.
# Usage: bench/run_promp_compare.sh [--rounds K] [--repeat R] [--n-basis N] [--json]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if ! "$PY" -c 'import movement_primitives, numpy, scipy' 2>/dev/null; then
    echo "installing movement_primitives numpy scipy with pip" >&2
    "$PY" -m pip install --quiet movement_primitives numpy scipy
fi
# Single-threaded BLAS by default, like the Rust side (override by exporting these).
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1} OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
exec "$PY" bench/promp_vs_movement_primitives.py "$@"
