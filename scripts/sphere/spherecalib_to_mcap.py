#!/usr/bin/env python3
"""Write a rosbag2 MCAP bag of SphereCalib example 3 (Toth et al., ICRA 2020; MIT) for one camera.

Usage: .venv/bin/python scripts/sphere/spherecalib_to_mcap.py C1|C2 OUT_DIR [--as-named] [--data DIR]

Topics (same as ../shared/data/tools/to_mcap.py): /c1/image/compressed (PNG), /c1/camera_info
(plumb_bob, D = 0, K from input3C<k>.mat with the MATLAB 1-based principal point made 0-based),
/lidar/points (x, y, z float32, frame "lidar"); scene k at 1700000000 + k s.

Unlike to_mcap.py, the images of scenes 2, 3, 4 and 6 are taken from the OTHER camera's file
(unless --as-named): upstream C1_S{2,3,4,6}.png and C2_S{2,3,4,6}.png are swapped. Evidence: the
LiDAR background is identical in all eight scans (the rig did not move), but the image background
(wall corner, door, plant) sits in one of two places, ~150 px apart, and in every scene the C1 and
C2 files show the opposite places; with the files as named a single pose leaves 18 px (C1) /
21 px (C2) RMS, with the four swapped back 3 px. Camera C1 is the camera of C1_S1.png (the
upstream result figure outputC1camRansac2 shows C1_S1).
"""
import argparse
import os
import shutil
from pathlib import Path

import numpy as np
import scipy.io as sio
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

SWAPPED = (2, 3, 4, 6)
T0 = 1_700_000_000 * 10**9


def main():
    here = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser()
    ap.add_argument("camera", choices=["C1", "C2"])
    ap.add_argument("out")
    ap.add_argument("--as-named", action="store_true", help="use the files as named upstream (no swap)")
    ap.add_argument("--data", default=str(here.parent / "shared/data/spherecalib/examples/example3"))
    a = ap.parse_args()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    CImg, CamInfo, ROI = T["sensor_msgs/msg/CompressedImage"], T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/RegionOfInterest"]
    PC2, PF = T["sensor_msgs/msg/PointCloud2"], T["sensor_msgs/msg/PointField"]

    def hdr(t, frame):
        return Header(stamp=Time(sec=int(t // 10**9), nanosec=int(t % 10**9)), frame_id=frame)

    cam = a.camera
    other = "C2" if cam == "C1" else "C1"
    m = sio.loadmat(f"{a.data}/input3{cam}.mat")
    fx, fy, cx, cy = m["fu"].item(), m["fv"].item(), m["u0"].item() - 1.0, m["v0"].item() - 1.0
    if os.path.exists(a.out):
        shutil.rmtree(a.out)
    frame = cam.lower()
    with Writer(Path(a.out), version=8, storage_plugin=StoragePlugin.MCAP) as w:
        ci_c = w.add_connection(f"/{frame}/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        im_c = w.add_connection(f"/{frame}/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts)
        cl_c = w.add_connection("/lidar/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        for s in range(1, 9):
            t = T0 + s * 10**9
            xyz = np.loadtxt(f"{a.data}/data3D/L1_S{s}.xyz").astype("<f4")
            fields = [PF(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
            pc = PC2(header=hdr(t, "lidar"), height=1, width=len(xyz), fields=fields, is_bigendian=False,
                     point_step=12, row_step=12 * len(xyz), data=np.frombuffer(xyz.tobytes(), np.uint8), is_dense=True)
            w.write(cl_c, t, ts.serialize_cdr(pc, "sensor_msgs/msg/PointCloud2"))
            src = other if (s in SWAPPED and not a.as_named) else cam
            png = open(f"{a.data}/data2D/{src}_S{s}.png", "rb").read()
            img = CImg(header=hdr(t, frame), format="png", data=np.frombuffer(png, np.uint8))
            w.write(im_c, t, ts.serialize_cdr(img, "sensor_msgs/msg/CompressedImage"))
            K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], float)
            P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], float)
            ci = CamInfo(header=hdr(t, frame), height=1024, width=1280, distortion_model="plumb_bob", d=np.zeros(5),
                         k=K, r=np.eye(3).ravel(), p=P, binning_x=0, binning_y=0,
                         roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            w.write(ci_c, t, ts.serialize_cdr(ci, "sensor_msgs/msg/CameraInfo"))
    print("wrote", a.out, "camera", cam, "as named" if a.as_named else f"scenes {SWAPPED} from {other}'s files")


if __name__ == "__main__":
    main()
