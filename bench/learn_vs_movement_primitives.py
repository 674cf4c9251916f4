#!/usr/bin/env python3
"""Whole-process timing of `mimic learn` (release build) beside its Python peer.

Three processes, each started anew as a user would start it, interleaved round by round (the
order alternates) so their times are taken moments apart on this drifting VM:

  lasa        mimic learn --format lasa data/lasa/SHAPE.csv --basis N -o skill.json
  python      bench/movement_primitives_learn.py on the same CSV: the same 6-D demonstrations,
              fit and figures with movement_primitives (interpreter start and imports included)
  recordings  mimic learn --format recording over 10 synthetic digit recordings made once with
              `mimic synth digits --demos 10 --digit D` (depth PNG decoding included); the
              Python package has no recording pipeline, so this one has no peer

Per process: the median wall time over rounds and the median CPU time (user + system, from the
children's resource usage). Both processes inherit this script's CPU affinity
(bench/run_promp_compare.sh --learn pins them to one CPU).
Usage: learn_vs_movement_primitives.py [--rounds K] [--shape NAME] [--basis N] [--digit D] [--json]
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def run(cmd):
    """Wall and CPU seconds of one process run to completion (its output discarded)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: exit code {done.returncode}\n{done.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--shape", default="CShape")
    ap.add_argument("--basis", type=int, default=18)
    ap.add_argument("--digit", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.rounds < 1:
        ap.error("--rounds must be at least 1")
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "mimic-client", "--bin", "mimic"], cwd=ROOT, check=True)
    target = os.path.join(ROOT, os.environ.get("CARGO_TARGET_DIR") or "target")
    mimic = os.path.join(target, "release", "mimic")
    csv = os.path.join(ROOT, "data", "lasa", f"{a.shape}.csv")
    with tempfile.TemporaryDirectory() as tmp:
        synth = os.path.join(tmp, "synth")
        subprocess.run([mimic, "synth", "digits", "--demos", "10", "--digit", str(a.digit), "--output", synth],
                       cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        recordings = sorted(os.path.join(synth, d) for d in os.listdir(synth))
        procs = {
            "lasa": [mimic, "learn", "--format", "lasa", csv, "--basis", str(a.basis),
                     "-o", os.path.join(tmp, "lasa.json")],
            "python": [sys.executable, os.path.join(HERE, "movement_primitives_learn.py"), csv,
                       "--basis", str(a.basis), "-o", os.path.join(tmp, "python.json")],
            "recordings": [mimic, "learn", "--format", "recording", *recordings, "--basis", str(a.basis),
                           "-o", os.path.join(tmp, "recordings.json")],
        }
        times = {k: [] for k in procs}
        for r in range(a.rounds):
            order = list(procs) if r % 2 == 0 else list(reversed(procs))
            for k in order:
                times[k].append(run(procs[k]))
    labels = {
        "lasa": f"mimic learn, LASA {a.shape} (7 x 1000, {a.basis} basis)",
        "python": f"movement_primitives, LASA {a.shape} (same)",
        "recordings": f"mimic learn, 10 recordings of digit {a.digit}",
    }
    rows = [{"what": labels[k], "process": k,
             "wall_ms": statistics.median(w for w, _ in v) * 1e3,
             "wall_min_ms": min(w for w, _ in v) * 1e3,
             "cpu_ms": statistics.median(c for _, c in v) * 1e3} for k, v in times.items()]
    result = {"rows": rows, "rounds": a.rounds, "cpu": os.environ.get("MIMIC_BENCH_CPU", "unknown")}
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{'whole process':52s} {'wall (median)':>14s} {'wall (min)':>11s} {'CPU (median)':>13s}")
    for row in rows:
        print(f"{row['what']:52s} {row['wall_ms']:11.1f} ms {row['wall_min_ms']:8.1f} ms {row['cpu_ms']:10.1f} ms")
    py = next(r for r in rows if r["process"] == "python")
    lasa = next(r for r in rows if r["process"] == "lasa")
    print(f"({a.rounds} interleaved rounds on CPU {result['cpu']}; LASA speed-up over the Python peer "
          f"{py['wall_ms'] / lasa['wall_ms']:.0f}x wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
