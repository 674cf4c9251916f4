#!/usr/bin/env python3
"""Side-by-side timing of mimic-promp (Rust) and the PyPI package movement_primitives.

Both run in this one invocation on identical data (10 demonstrations x 1000 samples x 6 dims,
written to a temporary CSV) with identical basis counts, basis centres (mimic's midpoints,
set on every movement_primitives ProMP), basis width (movement_primitives' own
h = -1 / (8 n^2 ln 0.7)), ridge factor and via points:

  fit          per-demo ridge weights (movement_primitives: ProMP.weights) + mean/covariance
               (np.mean, np.cov with N-1, ProMP.from_weight_distribution);
               mimic: ProMp::fit (min_variance 0, the same estimator).
  condition 1  one via point, all 6 dims, at phase 1 (condition_position / ProMp::condition).
  condition 3  three via points at phases 0.2, 0.6, 1 (three chained condition_position calls /
               one stacked ProMp::condition).

The EM learner ProMP.imitate is not timed: it builds (T*dims)^2 matrices per demonstration
(6000 x 6000 here) and solves a different estimation problem.

Prints a table of median times and the speed-up ratio (Python time / Rust time), plus the largest
difference between the two implementations' mean trajectories as a correctness check.
Usage: promp_vs_movement_primitives.py [--repeat R] [--n-basis N] [--json]
"""
import argparse
import json
import os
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


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7, help="repetitions per measurement (median reported)")
    ap.add_argument("--n-basis", type=int, default=18)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()

    n = a.n_basis
    h = float(-1.0 / (8.0 * n ** 2 * np.log(0.7)))  # movement_primitives' basis width
    lmbda = 1e-12
    t, demos = make_data()
    dims = demos[0].shape[1]
    goal = np.array([0.05 * (d + 1) for d in range(dims)])
    ycov = np.eye(dims) * 1e-8

    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "demos.csv")
        write_csv(data, t, demos)
        # Build first so compilation is not timed, then run the Rust side of this comparison.
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "mimic-promp", "--example", "bench_compare"],
                       cwd=ROOT, check=True)
        exe = os.path.join(ROOT, "target", "release", "examples", "bench_compare")
        out = subprocess.run([exe, data, "--n-basis", str(n), "--width", repr(h), "--lambda", repr(lmbda),
                              "--repeat", str(max(a.repeat, 5) * 3)],
                             cwd=ROOT, capture_output=True, text=True)
        if out.returncode != 0:
            sys.exit("bench_compare failed: " + out.stderr.strip())
        rust = json.loads(out.stdout)

    # mimic's basis centres: midpoints of n equal intervals, (i + 1/2) / n. movement_primitives
    # keeps them in `centers` (its default is linspace(0, 1, n)); every ProMP it creates,
    # including the one condition_position returns, gets ours before it is used.
    centres = (np.arange(n) + 0.5) / n

    def ours(p):
        p.centers = centres
        return p

    def fit():
        p = ours(ProMP(dims, n))
        w = np.array([p.weights(t.copy(), y, lmbda) for y in demos])
        p.from_weight_distribution(w.mean(axis=0), np.cov(w, rowvar=False))
        return p

    def condition3(p):
        c = ours(p.condition_position(goal, ycov, t=0.2))
        c = ours(c.condition_position(goal, ycov, t=0.6))
        return ours(c.condition_position(goal, ycov, t=1.0))

    py_fit = median_us(a.repeat, fit)
    p = fit()
    py_c1 = median_us(a.repeat * 20, lambda: ours(p.condition_position(goal, ycov, t=1.0)))
    py_c3 = median_us(a.repeat * 20, lambda: condition3(p))

    phases = np.array(rust["phases"])
    c1 = ours(p.condition_position(goal, ycov, t=1.0))
    c3 = condition3(p)
    diff = {
        "mean": float(np.abs(p.mean_trajectory(phases.copy()) - np.array(rust["mean"])).max()),
        "mean_cond1": float(np.abs(c1.mean_trajectory(phases.copy()) - np.array(rust["mean_cond1"])).max()),
        "mean_cond3": float(np.abs(c3.mean_trajectory(phases.copy()) - np.array(rust["mean_cond3"])).max()),
    }
    rows = [
        ("fit (10 demos x 1000 x 6 dims, %d basis)" % n, py_fit, rust["fit_us"]),
        ("condition, 1 via point (6 dims)", py_c1, rust["condition1_us"]),
        ("condition, 3 via points (6 dims)", py_c3, rust["condition3_us"]),
    ]
    result = {
        "rows": [{"what": w, "movement_primitives_us": py, "mimic_us": rs, "speedup": py / rs} for w, py, rs in rows],
        "evaluator_update_ns": rust["update_ns"],
        "sample_us": rust["sample_us"],
        "max_abs_mean_difference": diff,
    }
    if a.json:
        print(json.dumps(result))
        return 0
    print(f"{'operation':44s} {'movement_primitives':>20s} {'mimic-promp':>14s} {'speed-up':>10s}")
    for w, py, rs in rows:
        print(f"{w:44s} {py:17.1f} us {rs:11.1f} us {py / rs:9.1f}x")
    print(f"mimic Evaluator::update (6 dims, {n} basis): {rust['update_ns']:.0f} ns; "
          f"weight sample: {rust['sample_us']:.1f} us")
    print("max |mean difference| between implementations: " +
          ", ".join(f"{k} {v:.2e}" for k, v in diff.items()))
    worst = max(diff.values())
    if worst > 1e-6:
        print(f"WARNING: implementations disagree by {worst:.2e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
