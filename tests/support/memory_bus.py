"""An in-process bus with the API of ``common.bus.Bus``, for unit tests of the roles.

Buses made with :meth:`MemoryBus.attach` share one network: a put reaches
every matching subscriber at once, on the caller's thread; a query reaches
every matching queryable and waits for it to finish; liveliness tokens and
their watchers behave as zenoh's do.
"""

from __future__ import annotations

import fnmatch
import threading
from dataclasses import dataclass, field
from typing import Any, Callable

from common.bus import Request


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression matching for ``*`` (one chunk) and ``**`` (any chunks)."""
    p = pattern.split("/")
    k = key.split("/")

    def match(i: int, j: int) -> bool:
        if i == len(p):
            return j == len(k)
        if p[i] == "**":
            return any(match(i + 1, jj) for jj in range(j, len(k) + 1))
        if j == len(k):
            return False
        return fnmatch.fnmatchcase(k[j], p[i].replace("$*", "*")) and match(i + 1, j + 1)

    return match(0, 0)


@dataclass
class _MemRequest:
    key: str
    parameters: str
    payload: bytes | None
    replies: list[bytes] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)

    def reply(self, payload: bytes) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes) -> None:
        pass

    def finish(self) -> None:
        self.done.set()


class MemoryBus:
    """An in-process :class:`Bus`; buses made with :meth:`attach` share one network."""

    def __init__(self, network: "MemoryBus | None" = None) -> None:
        self._net = network._net if network is not None else _MemNet()

    def attach(self) -> "MemoryBus":
        return MemoryBus(self)

    def put(self, key: str, payload: bytes, lossless: bool = False) -> None:
        for pattern, cb in list(self._net.subs):
            if key_matches(pattern, key):
                cb(key, bytes(payload))

    def subscribe(self, key: str, callback: Callable[[str, bytes], None]) -> Any:
        entry = (key, callback)
        self._net.subs.append(entry)
        return entry

    def queryable(self, key: str, callback: Callable[[Request], None]) -> Any:
        entry = (key, callback)
        self._net.queryables.append(entry)
        return entry

    def get(self, key: str, payload: bytes | None = None, timeout_s: float = 2.0,
            parameters: str = "") -> list[bytes]:
        out: list[bytes] = []
        for pattern, cb in list(self._net.queryables):
            if key_matches(pattern, key) or key_matches(key, pattern):
                req = _MemRequest(key, parameters, payload)
                cb(req)
                req.done.wait(timeout_s)
                out.extend(req.replies)
        return out

    def liveliness_token(self, key: str) -> "_MemToken":
        token = _MemToken(self._net, key)
        self._net.tokens.append(key)
        for pattern, cb in list(self._net.watchers):
            if key_matches(pattern, key):
                cb(key, True)
        return token

    def alive(self, key: str, timeout_s: float = 1.0) -> list[str]:
        return sorted(t for t in self._net.tokens if key_matches(key, t))

    def watch_alive(self, key: str, callback: Callable[[str, bool], None]) -> Any:
        entry = (key, callback)
        self._net.watchers.append(entry)
        for token in list(self._net.tokens):
            if key_matches(key, token):
                callback(token, True)
        return entry

    def flush(self, timeout_s: float = 2.0) -> None:
        pass  # a put here reaches its subscribers before it returns

    def close(self) -> None:
        pass


class _MemToken:
    def __init__(self, net: "_MemNet", key: str) -> None:
        self._net, self.key = net, key

    def undeclare(self) -> None:
        if self.key in self._net.tokens:
            self._net.tokens.remove(self.key)
            for pattern, cb in list(self._net.watchers):
                if key_matches(pattern, self.key):
                    cb(self.key, False)


class _MemNet:
    def __init__(self) -> None:
        self.subs: list[tuple[str, Callable[[str, bytes], None]]] = []
        self.queryables: list[tuple[str, Callable[[Request], None]]] = []
        self.tokens: list[str] = []
        self.watchers: list[tuple[str, Callable[[str, bool], None]]] = []
