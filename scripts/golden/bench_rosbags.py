#!/usr/bin/env python3
"""Time Python rosbags reading and deserializing every message of a bag (best of up to 3 passes;
one pass when it takes more than 3 s).

usage: bench_rosbags.py BAG        (a bare .mcap or a rosbag2 folder)
Prints one line: messages/s and MB/s of serialized message data.
"""
import sys
import time
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore


def one_pass(path, ts):
    n = nbytes = 0
    with Reader(path) as r:
        for conn, _t, raw in r.messages():
            ts.deserialize_cdr(raw, conn.msgtype)
            n += 1
            nbytes += len(raw)
    return n, nbytes


def main():
    path = Path(sys.argv[1])
    ts = get_typestore(Stores.ROS2_JAZZY)
    best = None
    for _ in range(3):
        t0 = time.perf_counter()
        n, nbytes = one_pass(path, ts)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
        if dt > 3:
            break
    print(f'rosbags   {n / best:>10.0f} msg/s {nbytes / 1e6 / best:>8.1f} MB/s  ({n} msgs in {best:.3f} s)')


if __name__ == '__main__':
    main()
