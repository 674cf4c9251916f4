#!/usr/bin/env python3
"""Side-by-side timing of mimic-promp (Rust) and the PyPI package movement_primitives.

Both run in this one invocation on identical data (10 demonstrations x 1000 samples x 6 dims,
written to a temporary CSV) with identical basis counts, basis centres (evenly spaced from 0
to 1 on both sides: movement_primitives' default, checked below), basis width
(movement_primitives' own h = -1 / (8 n^2 ln 0.7)), ridge factor and via points:

  fit          per-demo ridge weights (movement_primitives: ProMP.weights) + mean/covariance
               (np.mean, np.cov with N-1, ProMP.from_weight_distribution);
               mimic: ProMp::fit (min_variance 0, the same estimator).
  condition 1  one via point, all 6 dims, at phase 1 (condition_position / ProMp::condition).
  condition 3  three via points at phases 0.2, 0.6, 1 (three chained condition_position calls /
               one stacked ProMp::condition).

The EM learner ProMP.imitate is not timed: it builds (T*dims)^2 matrices per demonstration
(6000 x 6000 here) and solves a different estimation problem.

The Rust side runs as one `bench_compare --serve` process that fits once and then times on
request, so the two sides are interleaved: in each of K rounds (--rounds), for each operation,
Python times it and Rust times it right after (or before: the order alternates from round to round),
so the two halves of each ratio are measured within milliseconds of each other, under the same
machine conditions. This VM's speed drifts by up to 2x within seconds to minutes; measuring all
Rust first and all Python afterwards made the ratio swing between runs.

Prints a table with, per operation, the median over rounds of each side's per-round median time,
the median of the per-round speed-up ratios (Python time / Rust time) and their range (min-max),
plus the largest difference between the two implementations' mean trajectories as a correctness
check (exit code 1 if it exceeds 1e-6).
Both processes inherit this script's CPU affinity: bench/run_promp_compare.sh pins them to one
CPU (MIMIC_BENCH_CPU says which, and is reported as "cpu").
Usage: promp_vs_movement_primitives.py [--rounds K] [--repeat R] [--n-basis N] [--json]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from movement_primitives.promp import ProMP

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def make_data(n_demos=10, n_steps=1000, dims=6, seed=3):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)
    demos = []
    for k in range(n_demos):
        amp = 1.0 + 0.1 * rng.standard_normal(dims)
        phase = 0.2 * rng.standard_normal(dims)
        y = np.stack([0.1 * amp[d] * np.sin((d + 2) * t * np.pi + phase[d]) + 0.02 * d
                      for d in range(dims)], axis=1)
        demos.append(y)
    return t, demos


def write_csv(path, t, demos):
    dims = demos[0].shape[1]
    with open(path, "w") as f:
        f.write("demo,t," + ",".join(f"y{d}" for d in range(dims)) + "\n")
        for k, y in enumerate(demos):
            for i in range(len(t)):
                f.write(f"{k},{float(t[i])!r}," + ",".join(repr(float(v)) for v in y[i]) + "\n")


def median_us(repeat, fn):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e6)
    times.sort()
    return times[len(times) // 2]


class RustServer:
    """`bench_compare --serve`: fits once, then answers one timing request per line."""

    def __init__(self, cmd):
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.correctness = self._reply()  # sizes, phases and mean trajectories

    def time(self, op, count):
        """Rust's median us of `count` runs of `op` (for "update": mean ns per call)."""
        try:
            self.proc.stdin.write(f"{op} {count}\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            self._fail("exited early")
        reply = self._reply()
        return reply["ns" if op == "update" else "us"]

    def quit(self):
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
        except BrokenPipeError:
            pass  # the exit code below tells
        if self.proc.wait() != 0:
            self._fail(f"exited with code {self.proc.returncode}")

    def _reply(self):
        line = self.proc.stdout.readline()
        if not line:
            self._fail("exited early")
        reply = json.loads(line)
        if "error" in reply:
            self._fail(reply["error"])
        return reply

    def _fail(self, why):
        self.proc.kill()
        self.proc.wait()
        sys.exit(f"bench_compare --serve: {why}\n{self.proc.stderr.read().strip()}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=9,
                    help="interleaved rounds; each side's time is the median over rounds (default 9)")
    ap.add_argument("--repeat", type=int, default=7,
                    help="repetitions per round: Python fit R, conditioning 20R; "
                         "Rust (faster, so more) fit 3*max(R, 5), conditioning 60*max(R, 5)")
    ap.add_argument("--n-basis", type=int, default=18)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()
    if a.rounds < 1 or a.repeat < 1:
        ap.error("--rounds and --repeat must be at least 1")

    n = a.n_basis
    h = float(-1.0 / (8.0 * n ** 2 * np.log(0.7)))  # movement_primitives' basis width
    lmbda = 1e-12
    t, demos = make_data()
    dims = demos[0].shape[1]
    goal = np.array([0.05 * (d + 1) for d in range(dims)])
    ycov = np.eye(dims) * 1e-8

    # Rust's calls are 10-100x shorter, so it gets more repetitions for an equally stable median.
    rust_repeat = max(a.repeat, 5) * 3
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "demos.csv")
        write_csv(data, t, demos)
        # Build first so compilation is not timed.
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "mimic-promp", "--example", "bench_compare"],
                       cwd=ROOT, check=True)
        # Relative CARGO_TARGET_DIR is relative to ROOT, where cargo ran.
        target = os.path.join(ROOT, os.environ.get("CARGO_TARGET_DIR") or "target")
        exe = os.path.join(target, "release", "examples", "bench_compare")
        # The server reads the data and fits before its first line, so the CSV may go after that.
        rust = RustServer([exe, data, "--serve", "--n-basis", str(n), "--width", repr(h),
                           "--lambda", repr(lmbda)])

    # mimic's basis centres, i / (n - 1), are movement_primitives' default linspace(0, 1, n);
    # the comparison is only meaningful while that holds.
    if not np.allclose(ProMP(dims, n).centers, np.linspace(0.0, 1.0, n), rtol=0.0, atol=1e-15):
        sys.exit("movement_primitives' basis centres are not linspace(0, 1, n); the comparison assumes they are")

    def fit():
        p = ProMP(dims, n)
        w = np.array([p.weights(t.copy(), y, lmbda) for y in demos])
        p.from_weight_distribution(w.mean(axis=0), np.cov(w, rowvar=False))
        return p

    def condition3(p):
        c = p.condition_position(goal, ycov, t=0.2)
        c = c.condition_position(goal, ycov, t=0.6)
        return c.condition_position(goal, ycov, t=1.0)

    p = fit()
    ops = [  # (server command, label, Python function, Python / Rust repetitions per round)
        ("fit", "fit (10 demos x 1000 x 6 dims, %d basis)" % n, fit, a.repeat, rust_repeat),
        ("cond1", "condition, 1 via point (6 dims)", lambda: p.condition_position(goal, ycov, t=1.0),
         a.repeat * 20, rust_repeat * 20),
        ("cond3", "condition, 3 via points (6 dims)", lambda: condition3(p), a.repeat * 20, rust_repeat * 20),
    ]
    py_us = {op: [] for op, *_ in ops}
    rust_us = {op: [] for op, *_ in ops}
    for r in range(a.rounds):
        for op, _, fn, py_repeat, rs_repeat in ops:
            # Alternate who goes first so neither side always gets the earlier slot.
            if r % 2 == 0:
                py_us[op].append(median_us(py_repeat, fn))
                rust_us[op].append(rust.time(op, rs_repeat))
            else:
                rust_us[op].append(rust.time(op, rs_repeat))
                py_us[op].append(median_us(py_repeat, fn))
    update_ns = rust.time("update", 100_000)
    sample_us = rust.time("sample", rust_repeat * 20)
    rust.quit()

    phases = np.array(rust.correctness["phases"])
    c1 = p.condition_position(goal, ycov, t=1.0)
    c3 = condition3(p)
    diff = {
        "mean": float(np.abs(p.mean_trajectory(phases.copy()) - np.array(rust.correctness["mean"])).max()),
        "mean_cond1": float(np.abs(c1.mean_trajectory(phases.copy()) - np.array(rust.correctness["mean_cond1"])).max()),
        "mean_cond3": float(np.abs(c3.mean_trajectory(phases.copy()) - np.array(rust.correctness["mean_cond3"])).max()),
    }
    rows = []
    for op, label, *_ in ops:
        ratios = [py / rs for py, rs in zip(py_us[op], rust_us[op])]
        rows.append({"what": label, "movement_primitives_us": statistics.median(py_us[op]),
                     "mimic_us": statistics.median(rust_us[op]), "speedup": statistics.median(ratios),
                     "speedup_min": min(ratios), "speedup_max": max(ratios), "rounds": a.rounds})
    result = {
        "rows": rows,
        "evaluator_update_ns": update_ns,
        "sample_us": sample_us,
        "max_abs_mean_difference": diff,
        "cpu": os.environ.get("MIMIC_BENCH_CPU", "unknown"),
    }
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{'operation':44s} {'movement_primitives':>20s} {'mimic-promp':>14s} {'speed-up':>10s} {'range':>14s}")
    for row in rows:
        spread = f"{row['speedup_min']:.1f}-{row['speedup_max']:.1f}x"
        print(f"{row['what']:44s} {row['movement_primitives_us']:17.1f} us {row['mimic_us']:11.1f} us "
              f"{row['speedup']:9.1f}x {spread:>14s}")
    print(f"({a.rounds} interleaved rounds on CPU {result['cpu']}: times are medians over rounds, "
          f"speed-up is the median of the per-round ratios, range their min-max)")
    print(f"mimic Evaluator::update (6 dims, {n} basis): {update_ns:.0f} ns; "
          f"weight sample: {sample_us:.1f} us")
    print("max |mean difference| between implementations: " +
          ", ".join(f"{k} {v:.2e}" for k, v in diff.items()))
    worst = max(diff.values())
    if worst > 1e-6:
        print(f"WARNING: implementations disagree by {worst:.2e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
