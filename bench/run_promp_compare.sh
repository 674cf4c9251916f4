#!/usr/bin/env bash
# Runs the ProMP side-by-side benchmark: mimic-promp (Rust, release build) against the PyPI
# package movement_primitives, in one invocation on identical data, interleaving the two sides
# operation by operation over K rounds so each speed-up ratio compares times taken moments apart.
# Installs the Python dependencies (movement_primitives, numpy, scipy) with pip if they are missing.
# Respects CARGO_TARGET_DIR.
#
# Both sides run pinned to one CPU (default: the last one; `--cpu none` leaves them unpinned).
# On this kind of VM the two vCPUs are not equally fast at any given moment, and memory-bound
# code feels it most: the same conditioning call measured 5.4 us on one vCPU and 8.2 us on the
# other a minute apart. Unpinned, a ratio could compare Python on the fast vCPU with Rust on
# the slow one. Both sides are single-threaded (one BLAS thread), so sharing the CPU costs
# neither anything; the Python side waits while Rust times and the other way round.
#
# Usage: bench/run_promp_compare.sh [--cpu N|none] [--rounds K] [--repeat R] [--n-basis N] [--json]
#        bench/run_promp_compare.sh --learn [--cpu N|none] [--rounds K] [--shape NAME] [--basis N] [--json]
# With --learn: whole processes instead of operations, `mimic learn` against its Python peer
# (bench/learn_vs_movement_primitives.py).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
cpu=$(( $(nproc) - 1 ))
args=()
script=bench/promp_vs_movement_primitives.py
while [ $# -gt 0 ]; do
    case "$1" in
        --learn) script=bench/learn_vs_movement_primitives.py; shift ;;
        --cpu)
            [ $# -ge 2 ] || { echo "--cpu needs a CPU number or 'none'" >&2; exit 2; }
            cpu=$2; shift 2 ;;
        --cpu=*) cpu=${1#--cpu=}; shift ;;
        *) args+=("$1"); shift ;;
    esac
done
# The peer's versions, pinned (the ones the README's figures were measured with).
MP_VERSION=0.9.1
NUMPY_VERSION=2.4.6
SCIPY_VERSION=1.17.1
if ! "$PY" -c "import sys; from importlib.metadata import version as v; sys.exit((v('movement_primitives'), v('numpy'), v('scipy')) != ('$MP_VERSION', '$NUMPY_VERSION', '$SCIPY_VERSION'))" 2>/dev/null; then
    echo "installing movement_primitives==$MP_VERSION numpy==$NUMPY_VERSION scipy==$SCIPY_VERSION with pip" >&2
    "$PY" -m pip install --quiet "movement_primitives==$MP_VERSION" "numpy==$NUMPY_VERSION" "scipy==$SCIPY_VERSION"
fi
# Single-threaded BLAS by default, like the Rust side (override by exporting these).
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1} OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
if [ "$cpu" = none ]; then
    export MIMIC_BENCH_CPU=none
    exec "$PY" "$script" ${args[@]+"${args[@]}"}
fi
case "$cpu" in
    ''|*[!0-9]*) echo "--cpu: expected a CPU number or 'none', got '$cpu'" >&2; exit 2 ;;
esac
# Build unpinned first (both cores), so compilation neither is timed nor crawls on one CPU.
if [ "$script" = bench/learn_vs_movement_primitives.py ]; then
    cargo build --release -q -p mimic-client --bin mimic
else
    cargo build --release -q -p mimic-promp --example bench_compare
fi
export MIMIC_BENCH_CPU=$cpu
exec taskset -c "$cpu" "$PY" "$script" ${args[@]+"${args[@]}"}
