#!/usr/bin/env python3
"""Read a rosbag2 MCAP bag (folder or bare .mcap) with three Python readers and dump every
message as JSON, so a Rust test can compare each field with what it wrote.

usage: python -W error peer_read.py BAG OUT_JSON

OUT_JSON: {"anyreader": [...], "rosbag2": [...], "mcap_ros2": [...], "qos": {topic: [...]}}, each
list of {"topic", "type", "log_time", "value"} in the reader's order. Readers:
- rosbags.highlevel.AnyReader with no default typestore (types come from the bag's schemas),
- rosbags.rosbag2.Reader + deserialize_cdr with the Jazzy store plus arbicalib_msgs,
- mcap.reader + mcap_ros2.decoder.DecoderFactory (Foxglove's decoder of the ros2msg schema text).
Any warning (run with -W error) or any log record at WARNING or above makes it exit non-zero.
"""
from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import from_msg, typestore  # noqa: E402


class Fail(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records = []

    def emit(self, record):
        self.records.append(f'{record.name}: {record.getMessage()}')


def main() -> None:
    bag, out = Path(sys.argv[1]), Path(sys.argv[2])
    handler = Fail()
    logging.getLogger().addHandler(handler)
    logging.getLogger().setLevel(logging.WARNING)

    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ts = typestore()
    result = {'anyreader': [], 'rosbag2': [], 'mcap_ros2': [], 'qos': {}}
    with AnyReader([bag]) as r:
        for conn, t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            result['anyreader'].append({'topic': conn.topic, 'type': conn.msgtype, 'log_time': t,
                                        'value': from_msg(r.typestore, conn.msgtype, msg)})
        for c in r.connections:
            result['qos'][c.topic] = [[q.reliability.name, q.durability.name, q.history.name, q.depth]
                                      for q in c.ext.offered_qos_profiles]
    with Reader(bag) as r:
        for conn, t, raw in r.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            result['rosbag2'].append({'topic': conn.topic, 'type': conn.msgtype, 'log_time': t,
                                      'value': from_msg(ts, conn.msgtype, msg)})
    files = [bag] if bag.is_file() else sorted(bag.glob('*.mcap'))
    for f in files:
        with f.open('rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                result['mcap_ros2'].append({'topic': channel.topic, 'type': schema.name,
                                            'log_time': message.log_time,
                                            'value': from_msg(ts, schema.name, decoded)})
    if handler.records:
        raise SystemExit('log records at WARNING or above:\n' + '\n'.join(handler.records))
    out.write_text(json.dumps(result))
    print({k: len(v) for k, v in result.items()})


if __name__ == '__main__':
    main()
