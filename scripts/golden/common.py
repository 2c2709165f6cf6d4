"""Shared helpers of the golden / peer scripts: the rosbags typestore with every type of
calib-msgs registered, and conversion between rosbags message objects and plain JSON values."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.typesys.store import Nodetype

REPO = Path(__file__).resolve().parents[2]
MSG_DIR = REPO / 'msgs' / 'msg'
REGISTRY_RS = REPO / 'msgs' / 'src' / 'registry.rs'

# The request / response of sensor_msgs/srv/SetCameraInfo are not in rosbags' Jazzy store.
EXTRA_TYPES = {
    'sensor_msgs/srv/SetCameraInfo_Request': 'sensor_msgs/CameraInfo camera_info\n',
    'sensor_msgs/srv/SetCameraInfo_Response': 'bool success\nstring status_message\n',
}

NUMPY_DTYPES = {
    'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'uint8': np.uint8, 'int8': np.int8,
    'uint16': np.uint16, 'int16': np.int16, 'uint32': np.uint32, 'int32': np.int32,
    'uint64': np.uint64, 'int64': np.int64, 'float32': np.float32, 'float64': np.float64,
}


def typestore():
    """rosbags' ROS2_JAZZY store plus arbicalib_msgs (from msgs/msg/*.msg) and SetCameraInfo."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(MSG_DIR.glob('*.msg')):
        types.update(get_types_from_msg(f.read_text(), f'arbicalib_msgs/msg/{f.stem}'))
    for name, text in EXTRA_TYPES.items():
        # get_types_from_msg normalizes every name to pkg/msg/Type (`sensor_msgs/srv/msg/...`).
        (parsed,) = get_types_from_msg(text, name).values()
        types[name] = parsed
    ts.register(types)
    return ts


def registry_types() -> list[str]:
    """Every ROS name of calib-msgs' registry, read from the `info!(module::Type, ...)` lines of
    msgs/src/registry.rs and the `ros_message!` names in the sources (so a type added there shows
    up here without editing this script)."""
    names = set()
    for rs in (REPO / 'msgs' / 'src').glob('*.rs'):
        for m in re.finditer(r'ros_message!\(\s*\w+(?:<\w+>)?,\s*"([^"]+)"', rs.read_text()):
            names.add(m.group(1))
    count = len(re.findall(r'^\s*info!\(', REGISTRY_RS.read_text(), re.M))
    if count != len(names):
        raise SystemExit(f'registry.rs has {count} info! entries but the sources name {len(names)} types')
    return sorted(names)


def file_stem(name: str) -> str:
    return name.replace('/', '__')


def to_msg(ts, typename: str, value: dict):
    """Build a rosbags message object from a JSON value."""
    cls = ts.types[typename]
    kwargs = {}
    for fname, desc in ts.fielddefs[typename][1]:
        kwargs[fname] = _to_field(ts, desc, value[fname])
    return cls(**kwargs)


def _to_field(ts, desc, v):
    kind = desc[0]
    if kind == Nodetype.BASE:
        return v
    if kind == Nodetype.NAME:
        return to_msg(ts, desc[1], v)
    (sub_kind, sub), _n = desc[1]
    if sub_kind == Nodetype.BASE:
        if sub[0] == 'string':
            return list(v)
        return np.array(v, dtype=NUMPY_DTYPES[sub[0]])
    return [to_msg(ts, sub, x) for x in v]


def from_msg(ts, typename: str, msg) -> dict:
    """A rosbags message object as a JSON value (field names as in ROS)."""
    out = {}
    for fname, desc in ts.fielddefs[typename][1]:
        attr = fname if hasattr(msg, fname) else fname + '_'
        out[fname] = _from_field(ts, desc, getattr(msg, attr))
    return out


def _from_field(ts, desc, v):
    kind = desc[0]
    if kind == Nodetype.BASE:
        if isinstance(v, np.generic):
            return v.item()
        return v
    if kind == Nodetype.NAME:
        return from_msg(ts, desc[1], v)
    (sub_kind, sub), _n = desc[1]
    if sub_kind == Nodetype.BASE:
        if sub[0] == 'string':
            return list(v)
        if isinstance(v, (bytes, bytearray, memoryview)):
            return list(bytes(v))
        return np.asarray(v).tolist()
    return [from_msg(ts, sub, x) for x in v]
