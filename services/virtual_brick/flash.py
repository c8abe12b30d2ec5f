"""The brick's files: what a host downloads with the system commands (a program, most often).

OPEN_WRITE (a name of up to 19 characters and the file's size), WRITE (a
handle and the bytes), CLOSE, DELETE, OPEN_READ and READ, with the firmware's
status codes (``shared/NXT-FACTS.md``; nxt-python's ``nxt.telegram``): a
name already there 0x8F, not there 0x87, a bad handle 0x93, more bytes than
the size said 0x8E, a size the flash has no room for 0x82 (a brick full of
other programs: its room is what GET_DEVICE_INFO says is free). A file is
there once it is closed. Pure code.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

FILENAME_BYTES = 20   # 19 characters and the null, as a telegram carries a name
MAX_HANDLES = 16
OK = 0x00
NO_MORE_HANDLES, NO_SPACE, END_OF_FILE, FILE_NOT_FOUND = 0x81, 0x82, 0x85, 0x87
FILE_IS_FULL, FILE_EXISTS, ILLEGAL_FILE_NAME, ILLEGAL_HANDLE = 0x8E, 0x8F, 0x92, 0x93


def file_name(raw: bytes) -> str | None:
    """A telegram's name field as a name (None: not a legal one)."""
    name = raw[:FILENAME_BYTES].split(b"\0", 1)[0]
    try:
        text = name.decode("ascii")
    except UnicodeDecodeError:
        return None
    return text if 0 < len(text) < FILENAME_BYTES else None


@dataclass
class _Open:
    name: str
    size: int
    data: bytearray
    writing: bool
    at: int = 0  # where a READ goes on from


@dataclass
class Flash:
    files: dict[str, bytes] = field(default_factory=dict)
    handles: dict[int, _Open] = field(default_factory=dict)
    room_bytes: int = 60_000  # for the user's files, those being written included

    def free_bytes(self) -> int:
        written = sum(o.size for o in self.handles.values() if o.writing)
        return self.room_bytes - written - sum(map(len, self.files.values()))

    def _handle(self) -> int | None:
        return next((h for h in range(MAX_HANDLES) if h not in self.handles), None)

    def open_write(self, body: bytes) -> tuple[int, bytes]:
        name, size = file_name(body[:FILENAME_BYTES]), struct.unpack_from("<I", body, 20)[0]
        if name is None:
            return ILLEGAL_FILE_NAME, b"\0"
        if name in self.files or any(o.name == name for o in self.handles.values()):
            return FILE_EXISTS, b"\0"
        handle = self._handle()
        if handle is None:
            return NO_MORE_HANDLES, b"\0"
        if size > self.free_bytes():
            return NO_SPACE, b"\0"
        self.handles[handle] = _Open(name, size, bytearray(), writing=True)
        return OK, bytes((handle,))

    def write(self, body: bytes) -> tuple[int, bytes]:
        handle, data = body[0], body[1:]
        o = self.handles.get(handle)
        if o is None or not o.writing:
            return ILLEGAL_HANDLE, struct.pack("<BH", handle, 0)
        room = o.size - len(o.data)
        o.data += data[:room]
        status = FILE_IS_FULL if len(data) > room else OK
        return status, struct.pack("<BH", handle, min(len(data), room))

    def close(self, body: bytes) -> tuple[int, bytes]:
        handle = body[0]
        o = self.handles.pop(handle, None)
        if o is None:
            return ILLEGAL_HANDLE, bytes((handle,))
        if o.writing:
            self.files[o.name] = bytes(o.data)
        return OK, bytes((handle,))

    def delete(self, body: bytes) -> tuple[int, bytes]:
        name = file_name(body)
        echo = body[:FILENAME_BYTES].ljust(FILENAME_BYTES, b"\0")
        if name is None or name not in self.files:
            return FILE_NOT_FOUND, echo
        del self.files[name]
        return OK, echo

    def open_read(self, body: bytes) -> tuple[int, bytes]:
        name = file_name(body)
        if name is None or name not in self.files:
            return FILE_NOT_FOUND, struct.pack("<BI", 0, 0)
        handle = self._handle()
        if handle is None:
            return NO_MORE_HANDLES, struct.pack("<BI", 0, 0)
        data = self.files[name]
        self.handles[handle] = _Open(name, len(data), bytearray(data), writing=False)
        return OK, struct.pack("<BI", handle, len(data))

    def read(self, body: bytes) -> tuple[int, bytes]:
        handle, n = body[0], struct.unpack_from("<H", body, 1)[0]
        o = self.handles.get(handle)
        if o is None or o.writing:
            return ILLEGAL_HANDLE, struct.pack("<BH", handle, 0)
        chunk = bytes(o.data[o.at:o.at + n])
        o.at += len(chunk)
        status = END_OF_FILE if len(chunk) < n else OK
        return status, struct.pack("<BH", handle, len(chunk)) + chunk
