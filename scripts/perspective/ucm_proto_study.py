"""Run the spec's numpy prototype (perspective-proto/lm.py, verify_lm.py section 2) on the
UCM accuracy setup with more trials, to get the spec's own median vFoV error for UCM.

Setup exactly as verify_lm.py: 80x60 field = image, vfov ~ U[20,105], xi ~ U[0, 0.9],
roll/pitch ~ U[-45,45] deg, 1 deg noise, 10 % outliers, Huber a = 0.01, trivial start,
classic LM, 30 iterations, xi clamped to [0, 1.5]. vFoV error = |2 atan(H/2/f) - vfov|.

usage: python ucm_proto_study.py [trials] [model]
"""
import sys, os
import numpy as np
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../../shared/spec/perspective-proto"))
from pf import u_from_rp  # noqa: E402
from lm import Problem  # noqa: E402

trials = int(sys.argv[1]) if len(sys.argv) > 1 else 50
model = sys.argv[2] if len(sys.argv) > 2 else "ucm"
krng, kr = {"ucm": ((0.0, 0.9), (0.0, 1.5)), "division": ((-0.5, 0.1), (-3, 3)),
            "pinhole": ((0, 0), (-1, 1))}[model]
W, H = 80, 60
rng = np.random.default_rng(7)
# make_views (and its helpers) exactly as verify_lm.py defines them, with our seeded rng
PROTO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../../shared/spec/perspective-proto")
vv = {}
exec(open(os.path.join(PROTO, "verify_lm.py")).read().split("def trivial_init")[0], vv)
vv["rng"] = rng

for N in (1, 5):
    e, sig, ek = [], [], []
    for t in range(trials):
        vfov = np.radians(rng.uniform(20, 105))
        f = H / 2 / np.tan(vfov / 2)
        k = rng.uniform(*krng)
        rps = [(np.radians(rng.uniform(-45, 45)), np.radians(rng.uniform(-45, 45))) for _ in range(N)]
        views, c = vv["make_views"](model, N, W, H, f, k, rps, outl=0.1)
        pr = Problem(model, views, W, H, c)
        us0, l0, k0 = [u_from_rp(0.0, 0.0) for _ in range(N)], np.log(0.7 * max(W, H)), 0.0
        us, l, kk, hist, _ = pr.solve(us0, l0, k0, iters=30, schedule="classic", krange=kr)
        e.append(abs(np.degrees(2 * np.arctan(H / 2 / np.exp(l)) - vfov)))
        ek.append(abs(kk - k))
    e = np.array(e)
    print(f"proto {model} N={N}: {trials} trials, median vfov err {np.median(e):.4f} deg, p90 "
          f"{np.percentile(e, 90):.4f}, max {e.max():.3f}, within 1 deg {np.mean(e < 1):.2f}, median |dxi| {np.median(ek):.4f}",
          flush=True)
