#!/usr/bin/env bash
# Runs the IK side-by-side benchmark: mimic-daemon's global IK (Rust, bench profile) against the
# PyPI package mink on the same random reachable poses, in one invocation (bench/ik_vs_mink.py).
# Installs the pinned Python dependencies with pip if they are missing. Respects
# CARGO_TARGET_DIR. Both sides run pinned to one CPU (default: the last one; `--cpu none` leaves
# them unpinned), single-threaded, as in bench/run_promp_compare.sh.
#
# The Rust side is built with the bench profile; MIMIC_BENCH_PROFILE=ci uses the test suite's
# profile instead (release code generation without LTO; already built by ./x test).
#
# Usage: bench/run_ik_compare.sh [--cpu N|none] [--poses N] [--seed S] [--max-iters K] [--json]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
MINK_VERSION=1.3.0
MUJOCO_VERSION=4.1.0
cpu=$(( $(nproc) - 1 ))
args=()
while [ $# -gt 0 ]; do
    case "$1" in
        --cpu)
            [ $# -ge 2 ] || { echo "--cpu needs a CPU number or 'none'" >&2; exit 2; }
            cpu=$2; shift 2 ;;
        --cpu=*) cpu=${1#--cpu=}; shift ;;
        *) args+=("$1"); shift ;;
    esac
done
if ! "$PY" -c "import mink, mujoco, sys; from importlib.metadata import version; sys.exit(version('mink') != '$MINK_VERSION')" 2>/dev/null; then
    echo "installing mink==$MINK_VERSION mujoco==$MUJOCO_VERSION with pip" >&2
    "$PY" -m pip install --quiet "mink==$MINK_VERSION" "mujoco==$MUJOCO_VERSION"
fi
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1} OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
# Build unpinned first (both cores), so compilation is neither timed nor crawls on one CPU.
MIMIC_IK_BENCH=$(cargo bench --profile "${MIMIC_BENCH_PROFILE:-bench}" -p mimic-daemon --bench global_ik --no-run \
        --message-format=json 2>/dev/null \
    | "$PY" -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "global_ik":
        print(m["executable"])')
export MIMIC_IK_BENCH
[ -x "$MIMIC_IK_BENCH" ] || { echo "could not build the global_ik benchmark" >&2; exit 1; }
if [ "$cpu" = none ]; then
    export MIMIC_BENCH_CPU=none
    exec "$PY" bench/ik_vs_mink.py ${args[@]+"${args[@]}"}
fi
case "$cpu" in
    ''|*[!0-9]*) echo "--cpu: expected a CPU number or 'none', got '$cpu'" >&2; exit 2 ;;
esac
export MIMIC_BENCH_CPU=$cpu
exec taskset -c "$cpu" "$PY" bench/ik_vs_mink.py ${args[@]+"${args[@]}"}
