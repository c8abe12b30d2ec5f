"""The virtual brick: a :class:`BrickWorld` served over nxt-python's socket (nxt-server) protocol.

``gridnav virtual-brick --map MAP.yaml --port P`` listens on 127.0.0.1:P by
default. Like a real brick it serves one connection at a time, and like a
real brick it keeps its motors running if the connection drops. It has the
shape of every role: the constructor only keeps what it is given, ``run``
listens and serves until stopped, ``close`` shuts the socket and the world.

``--link usb|bluetooth`` puts an emulated link between the client and the
brick (``services/virtual_brick/links.py``): each telegram is run when it
would arrive, and each reply is sent when it would get back.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import random
import socket
import threading
import time
from typing import Callable

from common.bus import Bus
from common.errors import ConfigError
from common.keys import Keys
from services.virtual_brick.brick_world import BrickWorld
from services.virtual_brick.links import LINKS, Link, LinkProfile
from services.virtual_brick.telegrams import STATUS_UNKNOWN, Frame, next_frame, wants_reply

logger = logging.getLogger(__name__)

# The firmware's main loop runs its modules every millisecond and takes a remote command in
# one pass: a brick answers at most one telegram a tick, however quick the link (a
# client polling an I2C transaction asks once a tick, not once a loopback round trip).
FIRMWARE_TICK_S = 0.001
DRAIN_S = 1.0  # a closed session's telegrams still on the link are run within this


class VirtualBrick:
    """The TCP server: one connection at a time, telegrams in, replies out."""

    def __init__(self, world: BrickWorld, host: str = "127.0.0.1", port: int = 2727,
                 link: LinkProfile = LINKS["ideal"], seed: int = 0, bus: Bus | None = None,
                 keys: Keys = Keys()) -> None:
        self.world = world
        self.bus, self.keys = bus, keys
        self.host, self.port = host, port
        self.link = link
        self._rng = random.Random(seed)
        self.sock: socket.socket | None = None
        self.address: tuple[str, int] | None = None
        self.listening = threading.Event()  # set once ``address`` is bound

    def run(self, stop: threading.Event) -> int:
        self._listen()
        if self.bus is not None:
            from services.virtual_brick.truth import TruthPublisher

            self.world.on_step = TruthPublisher(self.bus, self.keys)
        self.world.start()
        assert self.sock is not None and self.address is not None
        fastest, slowest = self.link.round_trip_s()
        logger.info("virtual brick on %s:%d, %s link (a round trip %.0f-%.0f ms)", *self.address,
                    self.link.name, 1e3 * fastest, 1e3 * slowest)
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
        conn.settimeout(0.2)
        if self.link.name == "ideal":
            last = [-FIRMWARE_TICK_S]

            def at_once(frame: bytes) -> None:
                wait = last[0] + FIRMWARE_TICK_S - time.monotonic()
                if wait > 0:
                    time.sleep(wait)  # the brick's own pace, not a test's wait
                last[0] = time.monotonic()
                reply = self._reply_to(frame)
                if reply is not None:
                    conn.sendall(reply)

            self._serve(conn, stop, at_once)
            return
        schedule = _Schedule()
        up = Link(self.link, self._rng)
        down = Link(self.link, self._rng, replies=True)

        def on_telegram(frame: bytes) -> None:
            at_s = up.arrival(time.monotonic())

            def execute() -> None:
                reply = self._reply_to(frame, at_s)
                if reply is not None:
                    # Sent when the brick made it, not when a loaded host's thread got to it.
                    schedule.add(down.arrival(at_s), lambda: conn.sendall(reply))
            self.world.expect(at_s)
            schedule.add(at_s, execute)

        worker = threading.Thread(target=schedule.run, args=(stop,), name="link", daemon=True)
        worker.start()
        try:
            self._serve(conn, stop, on_telegram)
            # The client closed: what it sent before is still on the link, and the brick runs
            # it (a stop sent last, behind a batch of reads, stops the motors).
            schedule.drain(DRAIN_S)
        finally:
            schedule.close()
            worker.join(5)
            self.world.release()

    def _reply_to(self, frame: bytes, at_s: float | None = None) -> bytes | None:
        """Run one telegram (or refuse an unknown opcode); the reply, if it wants one."""
        if next_frame(frame)[0] is Frame.UNKNOWN:
            if at_s is not None:
                self.world.arrived(at_s)
            return bytes((0x02, frame[1], STATUS_UNKNOWN)) if wants_reply(frame) else None
        reply = self.world.execute(frame, at_s)
        return reply if wants_reply(frame) else None

    def _serve(self, conn: socket.socket, stop: threading.Event,
               on_telegram: Callable[[bytes], None]) -> None:
        """Split the stream into frames; answer the handshake; hand each telegram on."""
        quickack = getattr(socket, "TCP_QUICKACK", None)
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
                else:  # a telegram, or an unknown opcode (its length unknown too: the rest is lost)
                    on_telegram(frame)

    def close(self, close_bus: bool = True) -> None:
        if self.sock is not None:
            self.sock.close()
        self.world.stop()
        if self.bus is not None and close_bus:
            self.bus.close()


class _Schedule:
    """Actions to run at given monotonic times, in time order, on one thread."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._running = False  # an action taken off the heap is running

    def add(self, at_s: float, action: Callable[[], None]) -> None:
        with self._cond:
            heapq.heappush(self._heap, (at_s, next(self._seq), action))
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()

    def drain(self, timeout_s: float) -> None:
        """Until every action added has run (at most ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (self._heap or self._running) and time.monotonic() < deadline:
                self._cond.wait(0.01)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            with self._cond:
                while not self._closed and not self._heap:
                    self._cond.wait(0.2)
                if self._closed:
                    return
                at_s, _, action = self._heap[0]
                wait_s = at_s - time.monotonic()
                if wait_s > 0:
                    self._cond.wait(min(wait_s, 0.2))  # an earlier action may come meanwhile
                    continue
                heapq.heappop(self._heap)
                self._running = True
            try:
                action()
            except OSError:  # the client went away: this reply is for nobody
                pass
            finally:
                with self._cond:
                    self._running = False
                    self._cond.notify_all()


class BrickArena:
    """Several virtual bricks, one per robot of an arena, each served from its own thread."""

    def __init__(self, bricks: list[VirtualBrick], bus: Bus | None = None) -> None:
        self.bricks, self.bus = bricks, bus

    def run(self, stop: threading.Event) -> int:
        threads = [threading.Thread(target=brick.run, args=(stop,), name=f"brick-{k}", daemon=True)
                   for k, brick in enumerate(self.bricks)]
        for thread in threads:
            thread.start()
        for brick, thread in zip(self.bricks, threads):
            while not brick.listening.wait(0.1):
                if not thread.is_alive():
                    raise ConfigError(f"--ports: the brick on port {brick.port} did not listen")
        stop.wait()
        for thread in threads:
            thread.join(5)
        return 0

    def close(self) -> None:
        for brick in self.bricks:
            brick.close(close_bus=False)
        if self.bus is not None:
            self.bus.close()
