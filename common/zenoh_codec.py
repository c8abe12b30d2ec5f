"""A msgpack codec for the ``zenoh`` command of zenoh-cli, so its output is readable.

Registered under zenoh-cli's entry-point groups, so after installing this
project::

    zenoh --mode client --connect tcp/127.0.0.1:7447 subscribe -k 'nxt/**' --decoder msgpack
    zenoh --mode client --connect tcp/127.0.0.1:7447 get -s nav/cmd \\
        --value '{"op": "scan"}' --encoder msgpack --decoder msgpack

The decoder prints each message as one line of JSON; long byte fields (the
grid's packed mask and field) are shown by their size.
"""

from __future__ import annotations

import base64
import json
from typing import Any

import msgpack

SHOW_BYTES = 32  # byte fields longer than this are shown by their size [bytes]


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        if len(value) > SHOW_BYTES:
            return f"<{len(value)} bytes>"
        return "base64:" + base64.b64encode(bytes(value)).decode()
    if isinstance(value, float) and value != value:
        return "NaN"
    return value


def decode_msgpack(key: str, payload: bytes) -> str:
    """One line of JSON for a msgpack payload (zenoh-cli decoder signature)."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return json.dumps({"undecodable": len(payload)})
    return json.dumps(_jsonable(body), separators=(", ", ": "))


def encode_msgpack(key: str, value: str) -> bytes:
    """msgpack from a JSON text (zenoh-cli encoder signature)."""
    return msgpack.packb(json.loads(value), use_bin_type=True)
