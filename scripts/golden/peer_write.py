#!/usr/bin/env python3
"""Write rosbag2 MCAP bags with rosbags for a Rust reader to check.

usage: python -W error peer_write.py OUT_DIR

Writes, under OUT_DIR, one rosbag2 folder per compression setting rosbags offers for MCAP:
`plain` (no compression), `storage_zstd` (zstd-compressed chunks, CompressionMode.STORAGE), `file_zstd` (the whole .mcap
zstd-compressed to .mcap.zstd, CompressionMode.FILE) and `message_zstd` (each message's bytes
zstd-compressed, CompressionMode.MESSAGE). Each holds the golden samples (tests/golden/cdr) of
several types on one topic per type, several messages per topic, with QoS profiles on /imu.
`values.json` lists {"topic", "type", "log_time", "value"} of every message in write order.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO, file_stem, to_msg, typestore  # noqa: E402
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer  # noqa: E402
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime  # noqa: E402

TYPES = [
    'sensor_msgs/msg/Imu', 'sensor_msgs/msg/PointCloud2', 'sensor_msgs/msg/Image', 'sensor_msgs/msg/CameraInfo',
    'tf2_msgs/msg/TFMessage', 'std_msgs/msg/String', 'nav_msgs/msg/Odometry', 'sensor_msgs/msg/NavSatFix',
    'diagnostic_msgs/msg/DiagnosticArray', 'arbicalib_msgs/msg/ImuCalibration',
    'arbicalib_msgs/msg/ExtrinsicCalibration',
]
MODES = {
    'plain': CompressionMode.NONE,
    'storage_zstd': CompressionMode.STORAGE,
    'file_zstd': CompressionMode.FILE,
    'message_zstd': CompressionMode.MESSAGE,
}
T0 = 1_750_000_000_000_000_000
REPEAT = 3


def main() -> None:
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    ts = typestore()
    golden = REPO / 'tests' / 'golden' / 'cdr'
    values = []
    k = 0
    for rep in range(REPEAT):
        for name in TYPES:
            for sample in json.loads((golden / f'{file_stem(name)}.json').read_text()):
                topic = '/' + name.split('/')[-1].lower()
                values.append({'topic': topic, 'type': name, 'log_time': T0 + k * 1_000_000, 'value': sample})
                k += 1
    for label, mode in MODES.items():
        w = Writer(out / label, version=9, storage_plugin=StoragePlugin.MCAP)
        w.set_compression(mode, CompressionFormat.ZSTD)
        w.set_custom_data('written_by', 'peer_write.py')
        with w:
            conns = {}
            for v in values:
                if v['topic'] not in conns:
                    qos = ()
                    if v['topic'] == '/imu':
                        zero = QosTime(0, 0)
                        qos = (Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE,
                                   zero, zero, QosLiveliness.AUTOMATIC, zero, False),)
                    conns[v['topic']] = w.add_connection(v['topic'], v['type'], typestore=ts,
                                                         offered_qos_profiles=qos)
                data = ts.serialize_cdr(to_msg(ts, v['type'], v['value']), v['type'])
                w.write(conns[v['topic']], v['log_time'], bytes(data))
    (out / 'values.json').write_text(json.dumps(values))
    print(sorted(str(p.relative_to(out)) for p in out.rglob('*') if p.is_file()))


if __name__ == '__main__':
    main()
