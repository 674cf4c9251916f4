#!/usr/bin/env python3
"""The Python peer of `mimic learn --format lasa` as one process, for the whole-process timing of
bench/learn_vs_movement_primitives.py: reads a LASA CSV (demo,t,x_mm,y_mm), builds the same 6-D
demonstrations `mimic learn` learns from (x, y in metres, constant height, zero rotation vector),
fits a ProMP with movement_primitives (ProMP.weights per demonstration, mean and covariance of
the weights with N-1, plus the same 1e-10 regulariser), computes the three figures mimic reports
(mean fit error, mean reproduction error over x, y, z, and the log-likelihood of every sample
under the marginal Psi_t^T Sigma_w Psi_t + Sigma_y) and writes them with the weight distribution
as JSON. movement_primitives fixes its basis width from the basis count (overlap 0.7); the
amount of work does not depend on the width.

Usage: movement_primitives_learn.py LASA.csv --basis N -o OUT.json
"""
import argparse
import json
import sys

import numpy as np
from movement_primitives.promp import ProMP


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("--basis", type=int, default=18)
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args()
    raw = np.loadtxt(a.csv, delimiter=",", skiprows=1)
    demos = []
    for d in np.unique(raw[:, 0]):
        rows = raw[raw[:, 0] == d]
        t = rows[:, 1] - rows[0, 1]
        y = np.zeros((len(t), 6))
        y[:, 0] = 0.5 + rows[:, 2] * 1e-3
        y[:, 1] = rows[:, 3] * 1e-3
        y[:, 2] = 0.0005
        demos.append((t / t[-1], y))
    n, dims, reg, lam = a.basis, 6, 1e-10, 1e-6
    p = ProMP(dims, n)
    w = np.array([p.weights(t.copy(), y, lam) for t, y in demos])
    resid = []
    for (t, y), wi in zip(demos, w):
        resid.append(y - p.trajectory_from_weights(t.copy(), wi))
    sigma_y = sum(r.T @ r for r in resid) / sum(len(r) for r in resid) + reg * np.eye(dims)
    p.from_weight_distribution(w.mean(axis=0), np.cov(w, rowvar=False) + reg * np.eye(dims * n))
    fit = np.mean(np.concatenate([np.linalg.norm(r[:, :3], axis=1) for r in resid]))
    rep, ll = [], 0.0
    for t, y in demos:
        e = y - p.mean_trajectory(t.copy())
        rep.append(np.linalg.norm(e[:, :3], axis=1))
        # Per sample the dims x dims marginal from the block-diagonal activations.
        phi = p._rbfs_1d_sequence(t.copy())  # n x T
        sw = p.weight_cov.reshape(dims, n, dims, n)
        cov = np.einsum("it,aibj,jt->tab", phi, sw, phi) + sigma_y
        chol = np.linalg.cholesky(cov)
        sol = np.linalg.solve(chol, e[:, :, None])[:, :, 0]
        logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        ll += float(np.sum(-0.5 * ((sol ** 2).sum(axis=1) + logdet + dims * np.log(2 * np.pi))))
    out = {"fit_error_m": float(fit), "reproduction_error_m": float(np.mean(np.concatenate(rep))),
           "log_likelihood": ll, "mu_w": p.weight_mean.tolist(), "sigma_w": p.weight_cov.tolist()}
    with open(a.output, "w") as f:
        json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
