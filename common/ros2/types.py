"""ROS 2 message types, CDR and type hashes, from rosbags' Jazzy type store.

Nothing here is hand-written serialization: rosbags holds the message
definitions of ROS 2 Jazzy, serializes and deserializes CDR (with its
encapsulation header), writes the ``.msg`` text with dependencies that a
ROS 2-profile MCAP schema carries, and computes REP-2016 RIHS01 hashes (the
same ones rmw_zenoh puts in its keys). :func:`build` makes a message from
nested dicts, every field not given at its zero value (a quaternion at
identity), so converters write only what they mean.

One type of our own, ``gridnav_msgs/msg/Envelope``, carries a gridnav message
untouched (its key, schema name and msgpack bytes): a ROS 2 recording keeps
those next to the ROS topics, so ``gridnav replay`` replays it exactly.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

ENVELOPE = "gridnav_msgs/msg/Envelope"
ENVELOPE_MSG = """\
# A gridnav message as it went over Zenoh: its key (without namespace), schema and msgpack bytes.
string key
string schema
uint8[] data
"""

_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
          "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
          "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "float32": np.float32,
          "float64": np.float64}


@functools.cache
def store() -> Any:
    """The Jazzy type store, with gridnav's envelope registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(ENVELOPE_MSG, ENVELOPE))
    return ts


def dds_name(typename: str) -> str:
    """``nav_msgs/msg/Odometry`` -> ``nav_msgs::msg::dds_::Odometry_`` (rmw_zenoh's keys)."""
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@functools.cache
def type_hash(typename: str) -> str:
    """The REP-2016 hash, ``RIHS01_<sha256 hex>``."""
    return str(store().hash_rihs01(typename))


@functools.cache
def msgdef(typename: str) -> str:
    """The ``.msg`` text with its dependencies (a ``ros2msg`` MCAP schema)."""
    return str(store().generate_msgdef(typename, ros_version=2)[0])


def serialize(msg: Any, typename: str) -> bytes:
    """CDR, little-endian, with the 4-byte encapsulation header."""
    return bytes(store().serialize_cdr(msg, typename))


def deserialize(data: bytes | memoryview, typename: str) -> Any:
    """A message from CDR; ValueError (never anything else) if the bytes are not one."""
    try:
        return store().deserialize_cdr(bytes(data), typename)
    except Exception as exc:  # rosbags raises several types on malformed input
        raise ValueError(f"not a {typename} in CDR: {type(exc).__name__}: {exc}") from None


def build(typename: str, values: dict[str, Any] | None = None) -> Any:
    """A message of ``typename`` from nested dicts; fields not given are zero."""
    ts = store()
    values = values or {}
    _, fields = ts.fielddefs[typename]
    unknown = set(values) - {name for name, _ in fields}
    if unknown:
        raise KeyError(f"{typename} has no field {sorted(unknown)[0]!r}")
    kwargs: dict[str, Any] = {}
    for name, (node, spec) in fields:
        given = values.get(name)
        kwargs[name] = _field(node.name, spec, given, typename == "geometry_msgs/msg/Quaternion"
                              and name == "w")
    return ts.types[typename](**kwargs)


def _field(node: str, spec: Any, given: Any, unit: bool) -> Any:
    if node == "BASE":
        base = spec[0]
        if given is not None:
            return given
        if base == "string":
            return ""
        if base == "bool":
            return False
        return 1.0 if unit else (0.0 if base.startswith("float") else 0)
    if node == "NAME":
        return given if given is not None and not isinstance(given, dict) else build(spec, given)
    # ARRAY (fixed length) or SEQUENCE: ((node, spec), length)
    (inner_node, inner_spec), length = spec
    if inner_node.name == "BASE" and inner_spec[0] != "string":
        dtype = _NUMPY[inner_spec[0]]
        if given is None:
            return np.zeros(length if node == "ARRAY" else 0, dtype=dtype)
        if isinstance(given, (bytes, bytearray, memoryview)):
            return np.frombuffer(given, dtype=dtype)
        return np.asarray(given, dtype=dtype)
    items = list(given or ())
    if inner_node.name == "NAME":
        return [v if not isinstance(v, dict) else build(inner_spec, v) for v in items]
    return items


# --- the pieces every converter uses ----------------------------------------------------

def stamp(t_s: float) -> dict[str, int]:
    """builtin_interfaces/Time of ``t_s`` seconds."""
    ns = max(0, int(round(t_s * 1e9)))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(t_s: float, frame: str) -> dict[str, Any]:
    return {"stamp": stamp(t_s), "frame_id": frame}


def yaw_quaternion(yaw_rad: float) -> dict[str, float]:
    return {"z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)}


def quaternion_yaw(q: Any) -> float:
    """The yaw of a quaternion (rotation about z), from a message's orientation."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def pose(x_m: float, y_m: float, yaw_rad: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": float(x_m), "y": float(y_m)}, "orientation": yaw_quaternion(yaw_rad)}
