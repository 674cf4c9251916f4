#!/usr/bin/env python3
"""Global IK of mimic-daemon (Rust) beside the Python differential IK library mink, on the same
random reachable poses in the same run.

The Rust side (the `global_ik` benchmark of mimic-daemon, its path in MIMIC_IK_BENCH) draws the
poses: the TCP poses of joint configurations uniform inside the joint limits less the loop's
margin (SplitMix64, --seed), writes them to a CSV file and solves each from `home` with
mimic's global solver (`mimic_daemon::global_ik`). This script then solves the same poses with
mink on the project's own model (sim/models/panda.xml, plain MJCF, loaded by MuJoCo's Python
bindings), also from `home`.

mink is a differential IK: each iteration solves a QP for a joint velocity (FrameTask on the
`tcp` site, position and orientation cost 1, ConfigurationLimit on the model's joint ranges,
Levenberg-Marquardt damping --damping, solver daqp) and integrates it over dt. It is run to
convergence as mink's own examples do (`converge_ik`): iterate until the TCP is within the
tolerance or --max-iters iterations are used. The tolerance is the same on both sides: 1 mm and
0.01 rad, measured here from MuJoCo's site pose (not from the task's error vector), and a
solution counts only inside the joint limits. mimic's solver keeps polishing past the tolerance
(to 1e-10 m) on its own; mink stops at the tolerance, so its time is the time to the tolerance.

Prints the success rate and the time per solve (p50, p99, max) of both.
Usage: ik_vs_mink.py [--poses N] [--seed S] [--max-iters K] [--damping D] [--json]
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version

import mink
import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
POS_TOL, ROT_TOL = 1e-3, 1e-2


def percentile(values, p):
    v = sorted(values)
    return v[int(round((len(v) - 1) * p))]


def residuals(model, data, site, target_pos, target_wxyz):
    p = data.site_xpos[site]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[site])
    dot = abs(float(np.dot(quat, target_wxyz)))
    return float(np.linalg.norm(p - target_pos)), 2.0 * float(np.arccos(min(1.0, dot)))


def solve_with_mink(poses, seed_q, max_iters, damping, dt=0.01):
    model = mujoco.MjModel.from_xml_path(os.path.join(ROOT, "sim", "models", "panda.xml"))
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    arm = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}")]
           for i in range(1, 8)]
    lo = np.array([model.jnt_range[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}")][0]
                   for i in range(1, 8)])
    hi = np.array([model.jnt_range[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}")][1]
                   for i in range(1, 8)])
    configuration = mink.Configuration(model)
    task = mink.FrameTask(frame_name="tcp", frame_type="site", position_cost=1.0,
                          orientation_cost=1.0, lm_damping=1.0)
    limits = [mink.ConfigurationLimit(model)]
    q0 = model.qpos0.copy()
    q0[arm] = seed_q
    solved, times, iters_used = 0, [], []
    for pose in poses:
        target_pos = np.array(pose[7:10])
        target_wxyz = np.array(pose[10:14])
        target = mink.SE3.from_rotation_and_translation(mink.SO3(target_wxyz), target_pos)
        t0 = time.perf_counter()
        configuration.update(q0)
        task.set_target(target)
        ok, k = False, 0
        for k in range(1, max_iters + 1):
            vel = mink.solve_ik(configuration, [task], dt, "daqp", damping=damping, limits=limits)
            configuration.integrate_inplace(vel, dt)
            rp, rr = residuals(model, configuration.data, site, target_pos, target_wxyz)
            if rp <= POS_TOL and rr <= ROT_TOL:
                ok = True
                break
        times.append((time.perf_counter() - t0) * 1e3)
        iters_used.append(k)
        q = configuration.q[arm]
        if ok and np.all(q >= lo) and np.all(q <= hi):
            solved += 1
    return {
        "solved": solved, "total": len(poses), "success_rate": solved / len(poses),
        "p50_ms": percentile(times, 0.5), "p99_ms": percentile(times, 0.99),
        "max_ms": percentile(times, 1.0),
        "mean_iterations": float(np.mean(iters_used)), "max_iterations": max_iters,
        "damping": damping, "dt": dt,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--max-iters", type=int, default=500)
    ap.add_argument("--damping", type=float, default=1e-3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    bench = os.environ.get("MIMIC_IK_BENCH")
    if not bench:
        sys.exit("MIMIC_IK_BENCH: the path of mimic-daemon's global_ik benchmark (run bench/run_ik_compare.sh)")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "poses.csv")
        out = subprocess.run([bench, "--poses", str(a.poses), "--seed", str(a.seed),
                              "--write-poses", path, "--json"],
                             check=True, capture_output=True, text=True)
        ours = json.loads(out.stdout)
        with open(path) as f:
            rows = list(csv.reader(f))
    poses = [[float(x) for x in r] for r in rows[1:]]
    assert len(poses) == a.poses
    theirs = solve_with_mink(poses, np.array(ours["seed_q"]), a.max_iters, a.damping)
    result = {
        "poses": a.poses, "seed": a.seed, "tolerance": {"pos_m": POS_TOL, "rot_rad": ROT_TOL},
        "mimic_global_ik": ours["global"], "mimic_local_ik_500": ours["local_500"],
        "mimic_unreachable_reported": ours["unreachable_reported"],
        "mink": theirs, "versions": {"mink": version("mink"),
                                     "mujoco": mujoco.__version__, "python": sys.version.split()[0]},
        "cpu": os.environ.get("MIMIC_BENCH_CPU", "unpinned"),
    }
    if a.json:
        print(json.dumps(result))
        return
    print(f"IK on {a.poses} random reachable poses from home (seed {a.seed}), "
          f"success within 1 mm / 0.01 rad inside the limits (cpu {result['cpu']}):")
    for name, r in [("mimic global IK (Rust)", ours["global"]),
                    ("mimic local Ik::solve, 500 it", ours["local_500"]),
                    (f"mink {result['versions']['mink']} ({a.max_iters} it max)", theirs)]:
        print(f"  {name:32} {r['solved']:5}/{r['total']} ({100 * r['success_rate']:6.2f} %)  "
              f"p50 {r['p50_ms']:8.3f} ms  p99 {r['p99_ms']:8.3f} ms  max {r['max_ms']:8.3f} ms")
    u = ours["unreachable_reported"]
    print(f"  mimic, unreachable poses reported unreachable: {u['solved']}/{u['total']}, "
          f"p50 {u['p50_ms']:.3f} ms, max {u['max_ms']:.3f} ms")
    print(f"  mink mean iterations {theirs['mean_iterations']:.1f}; versions {result['versions']}")


if __name__ == "__main__":
    main()
