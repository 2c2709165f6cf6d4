"""Peer timing: OpenCV's circle detector on the same images as our sphere detection.

Per image: grey conversion, 5x5 Gaussian blur, cv2.HoughCircles (HOUGH_GRADIENT_ALT, the
sub-pixel variant) in the given radius range, then cv2.fitEllipse on the Canny edge points
within 8 px of the best circle. That is the usual OpenCV recipe for a ball; it has no
sphere-contour model, no size/depth check and no occlusion handling.

Usage: sphere_opencv_detect.py RMIN_PX RMAX_PX IMAGE [IMAGE ...]
Prints one JSON line per image: {"image", "seconds", "found", "cx", "cy", "r"}.
"""
import json
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(1)
rmin, rmax = float(sys.argv[1]), float(sys.argv[2])
for path in sys.argv[3:]:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        print(json.dumps({"image": path, "error": "unreadable"}), flush=True)
        continue
    best_t, out = float("inf"), None
    for _ in range(3):
        t0 = time.perf_counter()
        g = cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (5, 5), 1.5)
        circles = cv2.HoughCircles(g, cv2.HOUGH_GRADIENT_ALT, dp=1.5, minDist=rmin,
                                   param1=300, param2=0.8, minRadius=int(rmin), maxRadius=int(rmax) + 1)
        res = {"found": False}
        if circles is not None and len(circles[0]) > 0:
            cx, cy, r = (float(v) for v in circles[0][0])
            e = cv2.Canny(g, 50, 150)
            ys, xs = np.nonzero(e)
            d = np.abs(np.hypot(xs - cx, ys - cy) - r)
            pts = np.stack([xs[d < 8], ys[d < 8]], -1).astype(np.float32)
            if len(pts) >= 5:
                (ex, ey), (a, b), _ = cv2.fitEllipse(pts)
                cx, cy, r = ex, ey, 0.25 * (a + b)
            res = {"found": True, "cx": cx, "cy": cy, "r": r}
        dt = time.perf_counter() - t0
        if dt < best_t:
            best_t, out = dt, res
    out.update({"image": path, "seconds": best_t})
    print(json.dumps(out), flush=True)
