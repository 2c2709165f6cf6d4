"""Peer timing: the spec's numpy prototype (../shared/spec/perspective-proto, lm.Problem) doing one
LM iteration (residuals + Jacobians + normal equations for every view, then the Schur solve) on
the same problem size as our bench: pinhole, 160x120 fields, 1 degree noise, 10 % outliers.

Usage: perspective_proto_lm.py PROTO_DIR N [N ...]
Prints one JSON line per N: {"n": N, "pixels": P, "iteration_s": T, "ns_per_pixel": X}.
"""
import json
import sys
import time

import numpy as np

sys.path.insert(0, sys.argv[1])
from pf import field_and_jac, grid, u_from_rp  # noqa: E402
from lm import Problem  # noqa: E402

W, H = 160, 120
rng = np.random.default_rng(7)


def views_for(n, f):
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    P = grid(W, H)
    views = []
    for _ in range(n):
        r, p = np.radians(rng.uniform(-30, 30)), np.radians(rng.uniform(-30, 30))
        u = u_from_rp(r, p)
        U, S = field_and_jac("pinhole", P, c, np.log(f), 0.0, u, jac=False)
        a = rng.normal(0, np.radians(1.0), len(P))
        U = np.stack([np.cos(a) * U[:, 0] - np.sin(a) * U[:, 1], np.sin(a) * U[:, 0] + np.cos(a) * U[:, 1]], -1)
        lat = np.arcsin(np.clip(S, -1, 1)) + rng.normal(0, np.radians(1.0), len(P))
        o = rng.random(len(P)) < 0.1
        b = rng.uniform(-np.pi, np.pi, o.sum())
        U[o] = np.stack([np.cos(b), np.sin(b)], -1)
        views.append(dict(P=P, U=U, S=np.sin(lat), cu=np.ones(len(P)), cl=np.ones(len(P)), u=u))
    return views, c


for n in map(int, sys.argv[2:]):
    f = 60.0 / np.tan(np.radians(25.0))
    views, c = views_for(n, f)
    pr = Problem("pinhole", views, W, H, c)
    us = [v["u"] for v in views]
    reps = max(1, 16 // n)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            _, Hs, bs = pr.build(us, np.log(f * 1.05), 0.0)
            Problem.schur_solve(Hs, bs, 1e-3, pr.p)
        best = min(best, (time.perf_counter() - t0) / reps)
    px = n * W * H
    print(json.dumps({"n": n, "pixels": px, "iteration_s": best, "ns_per_pixel": best / px * 1e9}), flush=True)
