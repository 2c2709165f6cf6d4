#!/usr/bin/env python3
"""Peer comparison for the IMU calibrator on the sensor_fusion_mpu6050_hmc5883l set-2 data.

Fits PyPI `magcal` (1.0.1, ellipsoid mode: centre = sample mean, centred quadric without
linear terms) and a standard 9-parameter algebraic ellipsoid fit (numpy) on ALL magnetometer
samples of the given recordings, and prints JSON with, per recording, the coefficient of
variation (std / mean) of the calibrated field magnitude.

usage: magcal_compare.py SET2_DIR RECORDING [RECORDING ...]
"""
import io
import json
import os
import sys
import contextlib

os.environ.setdefault("MPLBACKEND", "Agg")
import numpy as np  # noqa: E402
from magcal.core import MagnetometerCalibrator  # noqa: E402


def load(d, name):
    return np.loadtxt(os.path.join(d, name, "hmc5883l_compass.csv"), delimiter=",", skiprows=1)[:, 1:4] * 1e-4


def cv(v):
    n = np.linalg.norm(v, axis=1)
    return float(np.std(n) / np.mean(n))


def ellipsoid9(y):
    s = np.mean(np.linalg.norm(y, axis=1))
    p = y / s
    x, yy, z = p[:, 0], p[:, 1], p[:, 2]
    d = np.column_stack([x * x, yy * yy, z * z, 2 * x * yy, 2 * x * z, 2 * yy * z, 2 * x, 2 * yy, 2 * z])
    q = np.linalg.lstsq(d, np.ones(len(p)), rcond=None)[0]
    a = np.array([[q[0], q[3], q[4]], [q[3], q[1], q[5]], [q[4], q[5], q[2]]])
    c = -np.linalg.solve(a, q[6:9])
    k = 1.0 + c @ a @ c
    w, v = np.linalg.eigh(a / k)
    t = v @ np.diag(np.sqrt(np.abs(w))) @ v.T
    return t / s, c * s


def main():
    d, names = sys.argv[1], sys.argv[2:]
    data = {n: load(d, n) for n in names}
    allm = np.vstack([data[n] for n in names])
    cal = MagnetometerCalibrator.__new__(MagnetometerCalibrator)  # no serial port
    cal.raw_data = allm.tolist()
    cal.calibration_params = None
    with contextlib.redirect_stdout(io.StringIO()):
        params = cal.calibrate(method="ellipsoid")
    t, c = params["transform_matrix"], params["center"]
    t9, c9 = ellipsoid9(allm)
    out = {
        "samples": int(len(allm)),
        "magcal_center_t": [float(v) for v in c],
        "magcal_cv": {n: cv((data[n] - c) @ t.T) for n in names},
        "ellipsoid9_cv": {n: cv((data[n] - c9) @ t9.T) for n in names},
        "raw_cv": {n: cv(data[n]) for n in names},
    }
    json.dump(out, sys.stdout, indent=1)


if __name__ == "__main__":
    main()
