#!/usr/bin/env python3
"""Golden CDR files from the Python rosbags serializer, for every type of calib-msgs.

usage: gen_cdr_golden.py OUT_DIR

For each type (ROS names read from msgs/src): `<pkg>__<kind>__<Type>.json` holds a list of
sample values (field names as in ROS, uint8[] as lists of ints, floats k/1024 so that JSON and
binary agree exactly); `<stem>.<i>.bin` is rosbags' little-endian `serialize_cdr` of sample i, and
for the types in BIG_ENDIAN also `<stem>.<i>.be.bin`. `hashes.json` maps each type to rosbags'
`hash_rihs01`, `schemas.json` to rosbags' `generate_msgdef(..., ros_version=2)` text.

Sample 0 is "typical" (non-empty strings and sequences), sample 1 "edges" (empty strings and
sequences, integer extremes). Values come from a per-type seeded RNG: the output is identical on
every run, which is what scripts/golden/check.sh verifies.
"""
from __future__ import annotations

import json
import random
import sys
import zlib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import file_stem, registry_types, to_msg, typestore  # noqa: E402
from rosbags.typesys.store import Nodetype  # noqa: E402

BIG_ENDIAN = {
    'sensor_msgs/msg/Imu', 'sensor_msgs/msg/PointCloud2', 'sensor_msgs/msg/CameraInfo',
    'arbicalib_msgs/msg/ExtrinsicCalibration', 'diagnostic_msgs/msg/DiagnosticArray',
    'sensor_msgs/msg/NavSatFix',
}

# rosbags packs `byte` with struct format 'b' (signed), calib-msgs holds it as u8 (the IDL
# `octet`): 0..127 is the range where both agree.
INT_RANGES = {
    'byte': (0, 127), 'char': (0, 255), 'uint8': (0, 255), 'int8': (-128, 127),
    'uint16': (0, 2**16 - 1), 'int16': (-2**15, 2**15 - 1),
    'uint32': (0, 2**32 - 1), 'int32': (-2**31, 2**31 - 1),
    'uint64': (0, 2**64 - 1), 'int64': (-2**63, 2**63 - 1),
}
WORDS = ['imu_link', 'base_link', 'x', 'ok', 'plumb_bob', 'rgb8', 'Grüße', 'a b', '/robot7/node']


class Gen:
    def __init__(self, ts, seed: int, edge: bool):
        self.ts = ts
        self.rng = random.Random(seed)
        self.edge = edge

    def message(self, typename: str) -> dict:
        return {name: self.field(desc) for name, desc in self.ts.fielddefs[typename][1]}

    def field(self, desc):
        kind = desc[0]
        if kind == Nodetype.BASE:
            return self.base(desc[1][0])
        if kind == Nodetype.NAME:
            return self.message(desc[1])
        sub, n = desc[1]
        if kind == Nodetype.SEQUENCE:
            if self.edge:
                n = 0
            elif sub == (Nodetype.BASE, ('uint8', 0)) or sub == (Nodetype.BASE, ('byte', 0)):
                n = self.rng.randrange(1, 48)
            else:
                n = self.rng.randrange(1, 4)
        return [self.field(sub) for _ in range(n)]

    def base(self, name: str):
        r = self.rng
        if name == 'bool':
            return r.random() < 0.5
        if name == 'string':
            return '' if self.edge else r.choice(WORDS) + str(r.randrange(100))
        if name in INT_RANGES:
            lo, hi = INT_RANGES[name]
            if self.edge:
                return r.choice([lo, hi])
            return r.randint(lo, hi)
        if name == 'float64':
            return r.randint(-2**30, 2**30) / 1024
        if name == 'float32':
            # 14 bits of integer part, 10 fractional: exact in a float32 mantissa.
            return r.randint(-2**14, 2**14) / 1024
        raise SystemExit(f'unsupported base type {name}')


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    ts = typestore()
    hashes, schemas = {}, {}
    for name in registry_types():
        seed = zlib.crc32(name.encode())
        samples = [Gen(ts, seed, edge=False).message(name), Gen(ts, seed + 1, edge=True).message(name)]
        stem = file_stem(name)
        (out / f'{stem}.json').write_text(json.dumps(samples, indent=1, ensure_ascii=False) + '\n')
        for i, value in enumerate(samples):
            msg = to_msg(ts, name, value)
            (out / f'{stem}.{i}.bin').write_bytes(bytes(ts.serialize_cdr(msg, name, little_endian=True)))
            if name in BIG_ENDIAN:
                (out / f'{stem}.{i}.be.bin').write_bytes(bytes(ts.serialize_cdr(msg, name, little_endian=False)))
        hashes[name] = ts.hash_rihs01(name)
        schemas[name] = ts.generate_msgdef(name, ros_version=2)[0]
    (out / 'hashes.json').write_text(json.dumps(hashes, indent=1, sort_keys=True) + '\n')
    (out / 'schemas.json').write_text(json.dumps(schemas, indent=1, sort_keys=True) + '\n')
    print(f'{len(hashes)} types written to {out}')


if __name__ == '__main__':
    main()
