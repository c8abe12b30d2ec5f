"""The virtual brick: a :class:`BrickWorld` served over nxt-python's socket (nxt-server) protocol.

``gridnav virtual-brick --map MAP.yaml --port P`` listens on 127.0.0.1:P by
default. Like a real brick it serves one connection at a time, and like a
real brick it keeps its motors running if the connection drops. It has the
shape of every role: the constructor only keeps what it is given, ``run``
listens and serves until stopped, ``close`` shuts the socket and the world.
"""

from __future__ import annotations

import logging
import socket
import threading

from common.errors import ConfigError
from services.virtual_brick.brick_world import BrickWorld
from services.virtual_brick.telegrams import STATUS_UNKNOWN, Frame, next_frame, wants_reply

logger = logging.getLogger(__name__)


class VirtualBrick:
    """The TCP server: one connection at a time, telegrams in, replies out."""

    def __init__(self, world: BrickWorld, host: str = "127.0.0.1", port: int = 2727) -> None:
        self.world = world
        self.host, self.port = host, port
        self.sock: socket.socket | None = None
        self.address: tuple[str, int] | None = None
        self.listening = threading.Event()  # set once ``address`` is bound

    def run(self, stop: threading.Event) -> int:
        self._listen()
        self.world.start()
        assert self.sock is not None and self.address is not None
        logger.info("virtual brick on %s:%d", *self.address)
        while not stop.is_set():
            try:
                conn, peer = self.sock.accept()
            except socket.timeout:
                continue
            logger.info("client %s:%d connected", *peer)
            try:
                self._session(conn, stop)
            except OSError as exc:
                logger.info("client %s:%d dropped: %s", peer[0], peer[1], exc)
            finally:
                conn.close()
            logger.info("client %s:%d gone", *peer)
        return 0

    def _listen(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise ConfigError(f"--port {self.port}: cannot listen on {self.host}: "
                              f"{exc.strerror}") from None
        sock.listen(1)
        sock.settimeout(0.2)
        self.sock = sock
        self.address = sock.getsockname()
        self.listening.set()

    def _session(self, conn: socket.socket, stop: threading.Event) -> None:
        # Small telegrams would wait ~40 ms for delayed ACKs without these.
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        quickack = getattr(socket, "TCP_QUICKACK", None)
        conn.settimeout(0.2)
        buf = b""
        while not stop.is_set():
            try:
                chunk = conn.recv(4096)
            except socket.timeout:
                continue
            if quickack is not None:
                conn.setsockopt(socket.IPPROTO_TCP, quickack, 1)
            if not chunk:
                return
            buf += chunk
            while buf:
                kind, frame, buf = next_frame(buf)
                if kind is Frame.INCOMPLETE:
                    break  # wait for the rest
                if kind is Frame.HANDSHAKE:
                    conn.sendall(b"usb")
                elif kind is Frame.CLOSE:
                    return
                elif kind is Frame.UNKNOWN:  # its length is unknown too: the rest is lost
                    if wants_reply(frame):
                        conn.sendall(bytes((0x02, frame[1], STATUS_UNKNOWN)))
                else:
                    reply = self.world.execute(frame)
                    if wants_reply(frame):
                        conn.sendall(reply)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.world.stop()
