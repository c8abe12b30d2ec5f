"""The viewer role: the live map, as images, a video and a web page.

Inputs: ``map/grid`` (queried at start so it can join late, then the deltas),
``nav/status``, ``nxt/odom``, ``sim/truth`` and ``sim/clock`` when present.
For a fleet (``robots``: their names) the same keys under each robot's name,
and ``fleet/status`` for the cells each robot holds.

Outputs, with ``--out DIR``: ``map.png`` (the last frame, written at the end
and whenever the mission ends), ``run.mp4`` (a frame every
``1 / video_rate`` simulated seconds, played at ``video_fps``), and with
``--snapshots`` a PNG in ``snapshots/`` whenever the map changes. With
``--serve PORT``, a page on 127.0.0.1 (``/``) that refreshes the picture
(``/frame.jpg``) and the status (``/status``); ``/stream`` is the same
picture as an MJPEG stream.

It never slows the mission: it only listens, keeps the newest state, and
renders at most ``max_fps`` frames a wall second; when simulated time runs
ahead of it, the video repeats the newest frame for the slots it skipped
instead of rendering each one.
"""

from __future__ import annotations

import logging
import threading
import time
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from common.bus import Bus, Inbox
from common.clock import FollowingClock, follow_sim_clock
from common.errors import MessageError
from common.grid_replica import GridReplica
from common.keys import VIEWER_READY, Keys
from common.logs import RateLimitedWarning
from common.rates import Latest
from common.messages import FleetStatus, NavStatus, Odom, RobotStatus, SimTruth
from services.viewer.controls import Controls
from services.viewer.live_page import serve_live_page
from services.viewer.render import ROBOT_COLOURS, RobotView, Scene, cell_px, render

logger = logging.getLogger(__name__)

class ViewerRole:
    """Draws what the other roles publish; see the module's docstring for what and where."""

    def __init__(self, bus: Bus, keys: Keys, out: Path | None = None, serve_port: int | None = None,
                 serve_host: str = "127.0.0.1", video_rate: float = 2.0, video_fps: int = 20,
                 snapshots: bool = False, max_fps: float = 15.0,
                 cell_size_m: float = 0.30, robots: tuple[str, ...] = (),
                 control: bool = False, teleop: tuple[float, float] = (0.15, 1.5)) -> None:
        self.bus, self.keys = bus, keys
        self.teleop = teleop  # the page's drive speeds: m/s, rad/s
        self.out = out
        self.video_rate, self.video_fps = video_rate, video_fps
        self.snapshots = snapshots
        self.min_frame_wall_s = 1.0 / max_fps
        self.cell_size_m = cell_size_m
        self.inbox = Inbox(maxsize=100_000)
        self.warn = RateLimitedWarning(logger)
        self.grid = GridReplica(bus, keys)
        self.status: NavStatus | None = None
        self.odom: Odom | None = None
        self.truth: SimTruth | None = None
        self._truths: dict[str, Latest] = {}  # each robot's newest truth, decoded when drawn
        # The robot's clock: sim/clock with the simulator, and the stamps of
        # odometry and truth (a real robot publishes no sim/clock).
        self.clock = FollowingClock()
        self._trail: list[tuple[int, int]] = []  # cells seen in nav/status, in order
        self.frames_rendered = 0
        self.video_frames = 0
        self._dirty = True
        self._map_changed = False
        self._frame: np.ndarray | None = None
        self._jpeg = b""
        self._frame_lock = threading.Lock()
        self._writer: cv2.VideoWriter | None = None
        self._next_video_t = 0.0
        self._snap = 0
        self._serve = (serve_host, serve_port) if serve_port is not None else None
        self.http: ThreadingHTTPServer | None = None
        # A fleet: each robot's own state, by name (the single robot's fields stay empty).
        self.robots = robots
        self.fleet_status: dict[str, NavStatus] = {}
        self.fleet_odom: dict[str, Odom] = {}
        self.fleet_truth: dict[str, SimTruth] = {}
        self.fleet_trail: dict[str, list[tuple[int, int]]] = {name: [] for name in robots}
        self.held: FleetStatus | None = None
        self.robot_status: dict[str, RobotStatus] = {}  # each robot's nxt/status (link health)
        own = [keys.of(name) for name in robots] if robots else [keys]
        bus.subscribe(keys.map_grid, lambda _k, p: self.inbox.post("grid", p))
        for k, name in zip(own, robots or ("",)):
            bus.subscribe(k.robot_status, lambda _k, p, n=name: self._keep_robot_status(n, p))
            for key, kind in ((k.nav_status, "status"), (k.odom, "odom"), (k.sim_truth, "truth")):
                bus.subscribe(key, lambda _k, p, kind=f"{kind}:{name}": self.inbox.post(kind, p))
            follow_sim_clock(bus, k.sim_clock, self.clock,
                             lambda exc: self.warn.warn("clock", "dropped a bad clock message: %s",
                                                        exc))
        if robots:
            bus.subscribe(keys.fleet_status, lambda _k, p: self.inbox.post("held", p))
        self._token: object | None = None  # alive/viewer, once it runs
        # Ready once its first frame is out: `gridnav run` has navigation wait for
        # this, so the video and the live page start with the mission.
        self._ready: object | None = None
        self._last_fetch = -float("inf")
        self.controls = Controls(bus, keys, robots, lambda: self.grid.model, self._truth_cells,
                                 self._true_cones) if control else None

    # --- state ----------------------------------------------------------------------

    def _try_fetch(self, timeout_s: float) -> None:
        """Ask for the full grid (a late joiner's way in); no answer is not an error."""
        self._last_fetch = time.monotonic()
        if self.grid.fetch(timeout_s):
            self._dirty = True

    def handle(self, kind: str, payload: bytes) -> None:
        kind, _, name = kind.partition(":")
        try:
            if name:
                self._handle_robot(kind, name, payload)
            elif kind == "held":
                self.held = FleetStatus.decode(payload)
            elif kind == "grid":
                self.grid.feed(payload)  # a gap drops the grid: the loop fetches it again
                self._map_changed = True
            elif kind == "status":
                # Mission time, shown in the panel; the video follows the robot's clock.
                self.status = NavStatus.decode(payload)
                if not self._trail or self._trail[-1] != tuple(self.status.cell):
                    self._trail.append(tuple(self.status.cell))
            elif kind == "odom":
                self.odom = Odom.decode(payload)
                self.clock.advance(self.odom.t_s)
            elif kind == "truth":
                self._truths.setdefault("", Latest(SimTruth.decode)).post(payload)
            self._dirty = True
        except (MessageError, ValueError) as exc:
            self.warn.warn(kind, "dropped a bad %s message: %s", kind, exc)

    def _handle_robot(self, kind: str, name: str, payload: bytes) -> None:
        """A fleet robot's status, odometry or truth."""
        if kind == "status":
            st = NavStatus.decode(payload)
            self.fleet_status[name] = st
            trail = self.fleet_trail[name]
            if not trail or trail[-1] != tuple(st.cell):
                trail.append(tuple(st.cell))
        elif kind == "odom":
            self.fleet_odom[name] = odom = Odom.decode(payload)
            self.clock.advance(odom.t_s)
        else:
            self._truths.setdefault(name, Latest(SimTruth.decode)).post(payload)

    @property
    def finished(self) -> bool:
        """Has the mission (every robot's, in a fleet) an outcome?"""
        if self.robots:
            return all(n in self.fleet_status and self.fleet_status[n].outcome
                       for n in self.robots)
        return self.status is not None and self.status.outcome is not None

    def _fleet_views(self) -> list[RobotView]:
        views = []
        held = self.held.held if self.held is not None else {}
        for k, name in enumerate(self.robots):
            st, odom, truth = (self.fleet_status.get(name), self.fleet_odom.get(name),
                               self.fleet_truth.get(name))
            views.append(RobotView(
                name=name, colour=ROBOT_COLOURS[k % len(ROBOT_COLOURS)],
                goal=tuple(st.goal) if st else (0, 0),
                travelled=list(st.visited) if st and st.visited else list(self.fleet_trail[name]),
                held=tuple(held.get(name, ())),
                odom=(odom.x_m, odom.y_m, odom.yaw_rad) if odom else None,
                truth=(truth.x_m, truth.y_m, truth.yaw_rad) if truth else None,
                state=(st.outcome or st.state) if st else "waiting", moves=st.moves if st else 0))
        return views

    def scene(self) -> Scene:
        m = self.grid.model
        assert m is not None
        st = self.status
        travelled = list(st.visited) if st and st.visited else list(self._trail)
        if self.robots:
            truths = list(self.fleet_truth.values())
            return Scene(rows=m.rows, cols=m.cols, cell_size_m=self.cell_size_m,
                         blocked=m.wavefront.blocked, counters=m.counters(),
                         forget_after=m.forget_after_moves,
                         true_cones=set(truths[0].cones) if truths else set(),
                         t_s=max((s.t_s for s in self.fleet_status.values()), default=0.0),
                         robots=self._fleet_views())
        return Scene(rows=m.rows, cols=m.cols, cell_size_m=self.cell_size_m, start=m.start,
                     goal=m.goal, blocked=m.wavefront.blocked, counters=m.counters(),
                     forget_after=m.forget_after_moves,
                     true_cones=set(self.truth.cones) if self.truth else set(),
                     planned=list(st.path) if st else [], travelled=travelled,
                     odom=(self.odom.x_m, self.odom.y_m, self.odom.yaw_rad) if self.odom else None,
                     truth=(self.truth.x_m, self.truth.y_m, self.truth.yaw_rad)
                     if self.truth else None,
                     moves=st.moves if st else 0, scans=st.scans if st else 0,
                     replans=m.replans, t_s=st.t_s if st else 0.0,
                     state=st.state if st else "waiting", outcome=st.outcome if st else None)

    # --- frames ---------------------------------------------------------------------------

    def _take_truths(self) -> None:
        """The newest truths, decoded once a frame (not each one as it came)."""
        for name, latest in list(self._truths.items()):
            truth = latest.value
            if truth is None:
                continue
            if name:
                self.fleet_truth[name] = truth
            else:
                self.truth = truth
            self.clock.advance(truth.t_s)

    def _render(self) -> np.ndarray:
        self._take_truths()
        frame = render(self.scene())
        self.frames_rendered += 1
        ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 80])
        with self._frame_lock:
            self._frame = frame
            if ok:
                self._jpeg = jpeg.tobytes()
        self._dirty = False
        return frame

    def _video(self, frame: np.ndarray) -> None:
        if self.out is None:
            return
        if self._writer is None:
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(str(self.out / "run.mp4"),
                                           cv2.VideoWriter_fourcc(*"mp4v"), self.video_fps, (w, h))
            self._next_video_t = self.clock.now()
        # One frame per slot of simulated time; slots we were too slow for get the newest frame.
        while self._next_video_t <= self.clock.now():
            self._writer.write(frame)
            self.video_frames += 1
            self._next_video_t += 1.0 / self.video_rate

    def _snapshot(self, frame: np.ndarray) -> None:
        if self.out is not None and self.snapshots:
            self._snap += 1
            cv2.imwrite(str(self.out / "snapshots" / f"{self._snap:05d}.png"), frame)

    def run(self, stop: threading.Event) -> int:
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            if self.snapshots:
                (self.out / "snapshots").mkdir(exist_ok=True)
        if self._serve is not None:
            self.http = serve_live_page(self, *self._serve, controls=self.controls)
            logger.info("live page on http://%s:%d/", self._serve[0], self.http.server_address[1])
        self._token = self.bus.liveliness_token(self.keys.alive("viewer"))
        last_frame = 0.0
        while not stop.is_set():
            item = self.inbox.get(0.05)
            if item is not None:
                self.handle(*item)
                for kind, payload in self.inbox.drain():
                    self.handle(kind, payload)
            now = time.monotonic()
            if self.grid.model is None and now - self._last_fetch > 0.2:
                self._try_fetch(0.5)
            if self._dirty and self.grid.model is not None and \
                    now - last_frame >= self.min_frame_wall_s:
                frame = self._render()
                last_frame = now
                self._video(frame)
                if self._map_changed:
                    self._snapshot(frame)
                    self._map_changed = False
                if self.finished and self.out is not None:
                    cv2.imwrite(str(self.out / "map.png"), frame)
            elif self._frame is not None:
                self._video(self._frame)  # time went on, the picture did not change
            if self._frame is not None and self._ready is None:
                self._ready = self.bus.liveliness_token(self.keys.alive(VIEWER_READY))
        return 0

    def close(self) -> None:
        try:
            for kind, payload in self.inbox.drain():  # what arrived before the stop
                self.handle(kind, payload)
            if self.grid.model is not None:
                frame = self._render()
                self._video(frame)
                if self.out is not None:
                    cv2.imwrite(str(self.out / "map.png"), frame)
        finally:
            if self._writer is not None:
                self._writer.release()
            if self.http is not None:
                self.http.shutdown()
                self.http.server_close()
            self.bus.close()

    def _keep_robot_status(self, name: str, payload: bytes) -> None:
        try:
            self.robot_status[name] = RobotStatus.decode(payload)
        except MessageError as exc:
            self.warn.warn("rstatus", "dropped a bad nxt/status: %s", exc)

    def _truth_cells(self) -> dict[str, tuple[int, int]]:
        """Where each robot's body is, by the simulated world's truth."""
        m = self.grid.model
        c = m.cell_size_m if m is not None else self.cell_size_m
        truths = self.fleet_truth if self.robots else ({"": self.truth} if self.truth else {})
        return {n: (int(t.x_m // c), int(t.y_m // c)) for n, t in truths.items()}

    def _true_cones(self) -> set[tuple[int, int]] | None:
        """The simulated arena's cones; None without a simulator (a real arena)."""
        truths = list(self.fleet_truth.values()) if self.robots else \
            ([self.truth] if self.truth else [])
        return {tuple(c) for c in truths[0].cones} if truths else None

    def _robot_json(self, name: str, st: NavStatus | None) -> dict[str, Any]:
        rs = self.robot_status.get(name)
        link = rs.link if rs is not None else "-"
        if st is None:
            return {"t_s": 0.0, "cell": [], "moves": 0, "scans": 0, "replans": 0,
                    "state": "waiting", "outcome": None, "heading": "", "goal": [],
                    "distance": -1, "link": link}
        return {"t_s": st.t_s, "cell": list(st.cell), "moves": st.moves, "scans": st.scans,
                "replans": st.replans, "state": st.state, "outcome": st.outcome,
                "heading": st.heading, "goal": list(st.goal), "distance": st.distance,
                "link": link, "path": [list(c) for c in st.path]}

    def status_json(self) -> dict[str, Any]:
        if self.robots:
            held = self.held.held if self.held is not None else {}
            return {"robots": {n: {**self._robot_json(n, self.fleet_status.get(n)),
                                   "held": [list(c) for c in held.get(n, ())]}
                               for n in self.robots}}
        return self._robot_json("", self.status)

    def layout_json(self) -> dict[str, Any]:
        """The grid's geometry in the frame, for the page's clicks."""
        m = self.grid.model
        rows, cols = (m.rows, m.cols) if m is not None else (1, 1)
        return {"rows": rows, "cols": cols, "px": cell_px(rows, cols),
                "robots": list(self.robots) or [""], "linear": self.teleop[0],
                "angular": self.teleop[1]}

    def jpeg(self) -> bytes:
        with self._frame_lock:
            return self._jpeg
