#!/usr/bin/env python3
"""Reference calibration of the OpenCV chessboard sample (left and right cameras) with OpenCV's
calibrateCamera (9x6 inner corners, 25 mm squares), printed as JSON. The perspective node's
real-data test compares its focal length from ordinary views with these numbers.

usage: .venv/bin/python scripts/perspective/chessboard_reference.py [DATA_DIR] > scripts/perspective/chessboard_reference.json
"""
import glob
import json
import os
import sys

import cv2
import numpy as np

data = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "../../../shared/data/opencv_chessboard_stereo")
pattern = (9, 6)
obj = np.zeros((pattern[0] * pattern[1], 3), np.float32)
obj[:, :2] = np.mgrid[0 : pattern[0], 0 : pattern[1]].T.reshape(-1, 2) * 0.025
out = {"tool": f"opencv {cv2.__version__} calibrateCamera", "pattern": list(pattern), "square_m": 0.025}
for side in ("left", "right"):
    objs, imgs, names = [], [], []
    size = None
    for f in sorted(glob.glob(os.path.join(data, f"{side}*.jpg"))):
        g = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        size = g.shape[::-1]
        ok, c = cv2.findChessboardCorners(g, pattern)
        if not ok:
            continue
        c = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3))
        objs.append(obj)
        imgs.append(c)
        names.append(os.path.basename(f))
    res = {}
    for label, flags in (("plumb_bob", 0), ("k1_only_square", cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)):
        k0 = np.array([[500.0, 0, size[0] / 2], [0, 500.0, size[1] / 2], [0, 0, 1]])
        rms, k, d, rv, tv = cv2.calibrateCamera(objs, imgs, size, k0.copy(), None, flags=flags | (cv2.CALIB_USE_INTRINSIC_GUESS if flags else 0))
        # Board "up" (−y of the board, the direction of decreasing row index) in each camera.
        ups = []
        for r in rv:
            R, _ = cv2.Rodrigues(r)
            ups.append((R @ np.array([0.0, -1.0, 0.0])).tolist())
        res[label] = {"rms_px": rms, "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2], "dist": d.ravel().tolist(), "board_up_in_camera": dict(zip(names, ups))}
    out[side] = {"views_used": names, "image_size": list(size), **res}
json.dump(out, sys.stdout, indent=1)
print()
