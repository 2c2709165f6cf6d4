"""Peer: Open3D registration on the OpenCalib lidar2lidar rig (top, left, right LiDARs standing
still, three road scenes), each side LiDAR registered to the top one, every scene on its own.

Two starts per pair:
- "guess": upstream's initial_extrinsic.txt (side LiDARs level, yaw +-90 deg);
- "ours": a start given on the command line (our result for that scene), to see whether an
  independent method stays where ours ended.
Methods: "as_given" (the start itself, to score it with the same residual), point-to-plane ICP and Generalized ICP (Open3D 0.19), multi-scale (voxel 0.8, 0.4,
0.2 m; correspondence distance 2.5x the voxel), normals from 20 neighbours.

Usage: multilidar_open3d_icp.py DATA_DIR [STARTS_JSON]
STARTS_JSON: {"<scene>": {"1": [16 row-major], "2": [...]}} (top_from_side).
Prints one JSON line per scene, sensor, start and method: the 4x4 result (row-major), seconds,
and the point-to-plane RMS / median |r| over pairs within 0.5 m after the last scale.
"""
import glob
import json
import os
import sys
import time

import numpy as np
import open3d as o3d

o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
data = sys.argv[1]
starts = json.load(open(sys.argv[2])) if len(sys.argv) > 2 else {}


def rpy_t(r, p, y, t):
    r, p, y = np.radians([r, p, y])
    cx, sx, cy, sy, cz, sz = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx
    m[:3, 3] = t
    return m


guess = {1: rpy_t(0, 0, 90, [-0.06763169358385032, 0.6257701373941718, -0.35145357319239473]),
         2: rpy_t(0, 0, -90, [-0.0001307057033816915, -0.4632752877792159, -0.46602840121078765])}


def load(d, name):
    path = sorted(glob.glob(os.path.join(d, name + "*.pcd")))[0]
    pc = o3d.io.read_point_cloud(path)
    pts = np.asarray(pc.points)
    keep = np.isfinite(pts).all(1) & (np.linalg.norm(pts, axis=1) > 1.0) & (np.linalg.norm(pts, axis=1) < 130.0)
    return pc.select_by_index(np.nonzero(keep)[0])


def residual(src, tgt, T):
    s = src.voxel_down_sample(0.2).transform(T.copy())
    t = tgt.voxel_down_sample(0.2)
    t.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    tree = o3d.geometry.KDTreeFlann(t)
    tp, tn = np.asarray(t.points), np.asarray(t.normals)
    r = []
    for p in np.asarray(s.points):
        k, idx, d2 = tree.search_knn_vector_3d(p, 1)
        if k and d2[0] < 0.25:
            r.append(float(np.dot(p - tp[idx[0]], tn[idx[0]])))
    r = np.abs(np.array(r))
    return (float(np.sqrt(np.mean(r**2))) if len(r) else float("nan"), float(np.median(r)) if len(r) else float("nan"), len(r))


def register(src, tgt, T0, method):
    T = T0.copy()
    for vox in (0.8, 0.4, 0.2):
        s, t = src.voxel_down_sample(vox), tgt.voxel_down_sample(vox)
        for c in (s, t):
            c.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
            c.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(20))
        est = (o3d.pipelines.registration.TransformationEstimationPointToPlane() if method == "point_to_plane"
               else o3d.pipelines.registration.TransformationEstimationForGeneralizedICP())
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50)
        T = o3d.pipelines.registration.registration_icp(s, t, 2.5 * vox, T, est, crit).transformation
    return T


for scene in sorted(os.listdir(data)):
    d = os.path.join(data, scene)
    if not os.path.isdir(d):
        continue
    top, side = load(d, "top"), {1: load(d, "left"), 2: load(d, "right")}
    for s in (1, 2):
        inits = [("guess", guess[s])]
        if scene in starts and str(s) in starts[scene]:
            inits.append(("ours", np.array(starts[scene][str(s)]).reshape(4, 4)))
        for start, T0 in inits:
            methods = ("as_given", "point_to_plane", "gicp") if start == "ours" else ("point_to_plane", "gicp")
            for method in methods:
                t0 = time.perf_counter()
                T = T0 if method == "as_given" else register(side[s], top, T0, method)
                dt = time.perf_counter() - t0
                rms, med, n = residual(side[s], top, T)
                print(json.dumps({"scene": scene, "sensor": s, "start": start, "method": method,
                                  "seconds": dt, "T": T.ravel().tolist(), "rms_m": rms, "median_m": med,
                                  "pairs": n}), flush=True)
