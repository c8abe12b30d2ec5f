"""Bad input on the wire during a mission: no role crashes, each warns (rate-limited), same path.

The fuzz is never valid input: random bytes, wrong schemas, wrong types,
newer versions, a huge payload, and out-of-range values (cells outside the
map, NaN and absurd speeds, impossible angles and tick counts), on every key
the roles listen to, nav/cmd included.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import threading
from pathlib import Path

import msgpack

from common.bus import Inbox, SessionOptions, open_bus
from common.keys import Keys
from common.procs import gridnav_command, wait_for

REPO = Path(__file__).resolve().parents[2]
MAP = "config/maps/field.yaml"


def payloads(rng: random.Random) -> list[bytes]:
    pack = msgpack.packb
    out = [b"", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))),
           pack([1, 2, 3]), pack("hello"), pack(12), pack(None),
           pack({"_s": "gridnav.Nope", "_v": 1}), pack({"_v": 1}),
           pack({"_s": "gridnav.Odom", "_v": 99, "t_s": 0.0}),
           pack({"_s": "gridnav.Observation", "_v": 1, "cells": [[99, 99, True]]}),
           pack({"_s": "gridnav.Observation", "_v": 1, "cells": [[-1, 0, False]]}),
           pack({"_s": "gridnav.Observation", "_v": 1, "cells": "everything"}),
           pack({"_s": "gridnav.ForgetTick", "_v": 1, "count": rng.choice([0, -5, 10**9])}),
           pack({"_s": "gridnav.ForgetTick", "_v": 1, "count": "lots"}),
           pack({"_s": "gridnav.CmdVel", "_v": 1, "linear_mps": math.nan, "angular_radps": 0.0}),
           pack({"_s": "gridnav.CmdVel", "_v": 1, "linear_mps": 1e9, "angular_radps": 0.0}),
           pack({"_s": "gridnav.CmdVel", "_v": 1, "linear_mps": "fast", "angular_radps": 0}),
           pack({"_s": "gridnav.Angle", "_v": 1, "target_rad": 100.0}),
           pack({"_s": "gridnav.Angle", "_v": 1, "target_rad": math.inf}),
           pack({"_s": "gridnav.GridDelta", "_v": 1, "rev": -3, "base_rev": -4,
                 "cells": [[500, 500, True, 3]]}),
           pack({"_s": "gridnav.GridState", "_v": 1, "rev": 1, "rows": 0, "cols": 5}),
           pack({"_s": "gridnav.NavStatus", "_v": 1, "state": 5, "cell": "here"}),
           pack({"_s": "gridnav.SimClock", "_v": 1, "t_s": math.nan})]
    return out


_BAD_REQUESTS = (
    {"op": "fly"}, {"op": "rotate", "heading": "Q"}, {"op": "rotate"}, {"op": None},
    {"op": "scan", "directions": "NESW"}, {"op": "scan", "directions": []},
    {"op": "scan", "settle_s": -1}, {"op": "advance", "guard": "yes"}, {"op": "stop", "id": [1]})
# Each bad request bare and with the schema tag (so the checks past the tag run too).
COMMANDS = [msgpack.packb(c) for c in _BAD_REQUESTS] + [
    msgpack.packb({"_s": "gridnav.NavRequest", "_v": 1, **c}) for c in _BAD_REQUESTS] + [
    msgpack.packb({"_s": "gridnav.NavRequest", "_v": 9, "op": "stop"}), msgpack.packb([1, 2]),
    msgpack.packb("stop"), b"", b"\xc1\xc1", os.urandom(64)]


def fuzz(router: str, keys: Keys, stop: threading.Event, sent: list[int]) -> None:
    bus = open_bus(SessionOptions(connect=(router,)))
    rng = random.Random(7)
    listened = [keys.map_observe, keys.map_tick, keys.map_grid, keys.cmd_vel, keys.angle,
                keys.nav_status, keys.odom, keys.sim_truth, keys.sim_clock, keys.robot_status]
    huge = os.urandom(2 << 20)

    def spray() -> None:  # every listened key, every payload: a few ms
        for key in listened:
            for p in payloads(rng):
                bus.put(key, p)
                sent[0] += 1

    try:
        while not stop.is_set() and sent[0] < 6000:
            spray()
            bus.put(rng.choice(listened), huge)
            # Queries wait for their answers: spray between them, so the puts
            # keep coming all through the mission.
            for key in (keys.map_observe, keys.map_tick, keys.map_grid):
                bus.get(key, payload=rng.choice(payloads(rng)), timeout_s=1.0)
                spray()
            for c in COMMANDS:
                replies = bus.get(keys.nav_cmd, payload=c, timeout_s=2.0)
                for r in replies:
                    assert msgpack.unpackb(r)["error"] == "bad_request"
                sent[0] += 1
                spray()
    finally:
        bus.close()


def _run(router: str, ns: str, out: Path) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(gridnav_command("run", MAP, "--connect", router, "--ns", ns, "--draw",
                                            "--seed", "3", "--out", str(out), "--report",
                                            str(out / "report.json")),
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


def test_fuzz_during_a_mission(router: str, ns: str, tmp_path: Path) -> None:
    clean = _run(router, ns + "a", tmp_path / "clean")
    assert clean.wait(180) == 0
    baseline = json.loads((tmp_path / "clean" / "report.json").read_text())

    keys = Keys(ns + "b")
    proc = _run(router, ns + "b", tmp_path / "fuzzed")
    stop, sent = threading.Event(), [0]
    watcher = open_bus(SessionOptions(connect=(router,)))
    status = Inbox()
    watcher.subscribe(keys.nav_status, lambda _k, p: status.post("s", p))
    try:
        # nav/status comes once navigation has the grid and follows map/grid:
        # from then on every role listens to what the fuzzer sends.
        wait_for(lambda: status.get(0.5) is not None, 60, what="the fuzzed mission to start")
        fuzzer = threading.Thread(target=fuzz, args=(router, keys, stop, sent), daemon=True)
        fuzzer.start()
        code = proc.wait(300)
    finally:
        stop.set()
        watcher.close()
        if proc.poll() is None:
            proc.kill()
    fuzzer.join(30)
    assert code == 0
    assert sent[0] > 300, "the fuzzer barely ran during the mission"
    report = json.loads((tmp_path / "fuzzed" / "report.json").read_text())
    assert report["path"] == baseline["path"] and report["collisions"] == 0
    logs = tmp_path / "fuzzed" / "logs"
    for role in ("mapping", "robot", "navigation", "viewer"):
        text = (logs / f"{role}.log").read_text()
        assert "Traceback" not in text, role
        warnings = [line for line in text.splitlines()
                    if "dropped a bad" in line or "refused a bad" in line]
        assert warnings, f"{role} did not warn"
        assert len(warnings) < 60, f"{role} warned {len(warnings)} times: not rate-limited"
