"""rmw_zenoh's protocol (ROS 2 Jazzy and later), as far as a node with topics needs it.

- Data key: ``<domain>/<topic without its leading />/<dds type>/<RIHS01 hash>``.
- Payload: CDR with its encapsulation header (:mod:`common.ros2.types`).
- Attachment of every sample: int64 sequence number, int64 source timestamp
  [ns since the epoch] (both little-endian), one byte with the GID's length
  (16), the 16-byte publisher GID.
- Graph: liveliness tokens under ``@ros2_lv/<domain>/<session id>/...``, one for
  the node (``NN``) and one per publisher (``MP``) or subscription (``MS``),
  names mangled (``/`` -> ``%``, empty -> ``%``), the QoS as rmw_zenoh writes
  it (each of its 11 components empty when it is the default).
- TRANSIENT_LOCAL publishers are Zenoh advanced publishers with a cache and
  publisher detection; an advanced subscriber that detects late publishers
  gets their last sample when it joins.
"""

from __future__ import annotations

import dataclasses
import os
import struct

from common.ros2 import types as rt

NODE_ID = 0
GID_LEN = 16
_ATTACHMENT = struct.Struct("<qqB")
ROS_NAME_OK = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_/")


def check_ros_namespace(ns: str) -> str:
    """``/lab`` (or '' for none) if it is a ROS namespace; ValueError if not."""
    if not ns:
        return ""
    if not ns.startswith("/") or ns.endswith("/") or "//" in ns or not set(ns) <= ROS_NAME_OK \
            or any(part[:1].isdigit() for part in ns.split("/")):
        raise ValueError(f"{ns!r} is not a ROS namespace: /NAME, letters, digits and _ "
                         "(a part may not start with a digit)")
    return ns


def mangle(name: str) -> str:
    """A ROS name in a liveliness token: every '/' becomes '%', '' is '%'."""
    return name.replace("/", "%") if name else "%"


def data_key(domain: int, topic: str, typename: str, type_hash: str | None = None) -> str:
    return (f"{domain}/{topic.lstrip('/')}/{rt.dds_name(typename)}/"
            f"{type_hash if type_hash is not None else rt.type_hash(typename)}")


def qos_text(transient_local: bool = False, depth: int = 10) -> str:
    """rmw_zenoh's QoS chunk: reliable, keep last ``depth``, volatile or transient local."""
    durability = "1" if transient_local else ""
    return f":{durability}:,{'' if depth == 10 else depth}:,:,:,,"


def attachment(sequence: int, source_ns: int, gid: bytes) -> bytes:
    return _ATTACHMENT.pack(sequence, source_ns, GID_LEN) + gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence, source timestamp ns, gid); ValueError if it is not rmw_zenoh's layout."""
    if len(data) != _ATTACHMENT.size + GID_LEN:
        raise ValueError(f"attachment of {len(data)} bytes, not {_ATTACHMENT.size + GID_LEN}")
    seq, ts, n = _ATTACHMENT.unpack_from(data)
    if n != GID_LEN:
        raise ValueError(f"GID length {n}, not {GID_LEN}")
    return seq, ts, data[_ATTACHMENT.size:]


@dataclasses.dataclass(frozen=True)
class Node:
    """A ROS node's identity in the graph: domain, session id, namespace, name."""

    domain: int
    zid: str
    namespace: str   # '' or /lab
    name: str

    def token(self) -> str:
        return (f"@ros2_lv/{self.domain}/{self.zid}/{NODE_ID}/{NODE_ID}/NN/%/"
                f"{mangle(self.namespace)}/{self.name}")

    def endpoint_token(self, entity_id: int, kind: str, topic: str, typename: str,
                       qos: str) -> str:
        return (f"@ros2_lv/{self.domain}/{self.zid}/{NODE_ID}/{entity_id}/{kind}/%/"
                f"{mangle(self.namespace)}/{self.name}/{mangle(topic)}/"
                f"{rt.dds_name(typename)}/{rt.type_hash(typename)}/{qos}")


def new_gid() -> bytes:
    return os.urandom(GID_LEN)
