"""``gridnav router`` and ``gridnav mapping`` as real processes on loopback."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Iterator

import msgpack
import numpy as np
import pytest

from common.bus import Inbox, SessionOptions, ZenohBus, open_bus
from common.keys import Keys
from common.messages import GridDelta, GridState, Observation, decode_any
from common.procs import gridnav_command, spawn, stop, wait_for
from common.grid_model import GridModel
from common.wavefront import reference_distance_field

REPO = Path(__file__).resolve().parents[2]
PROBE = b"probe"  # on map/grid from the test itself: not the role's


@pytest.fixture
def client(router: str) -> Iterator[ZenohBus]:
    bus = open_bus(SessionOptions(connect=(router,)))
    yield bus
    bus.close()


def _start_mapping(router: str, ns: str, tmp_path: Path, map_path: str = "config/mappa.yaml",
                   module: bool = False) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / "mapping.log"
    args = ["--map", map_path, "--connect", router, "--ns", ns]
    cmd = [sys.executable, "-m", "services.mapping", *args] if module else \
        gridnav_command("mapping", *args)
    return spawn(cmd, log), log


def _wait_alive(bus: ZenohBus, keys: Keys, proc: subprocess.Popen, log: Path) -> None:
    def alive() -> bool:
        assert proc.poll() is None, log.read_text()
        return bus.alive(keys.alive("mapping"), timeout_s=0.5) == [keys.alive("mapping")]

    wait_for(alive, 30, what="the mapping role's liveliness token")


def test_observations_from_one_session_seen_by_a_query_from_another(router, ns, tmp_path):
    keys = Keys(ns)
    proc, log = _start_mapping(router, ns, tmp_path)
    sender = open_bus(SessionOptions(connect=(router,)))
    reader = open_bus(SessionOptions(connect=(router,)))
    try:
        _wait_alive(reader, keys, proc, log)
        deltas = Inbox()
        probed = threading.Event()
        reader.subscribe(keys.map_grid, lambda _k, p: probed.set() if p == PROBE
                         else deltas.post("grid", p))

        def probe() -> bool:
            sender.put(keys.map_grid, PROBE)
            return probed.wait(0.2)

        # The reader's subscription through the router before the delta is published once:
        # on a loaded machine it came after it.
        wait_for(probe, 20, what="the reader's subscription through the router")
        cones = [(6, 1, True), (7, 2, True), (6, 3, True)]
        sender.put(keys.map_observe, Observation(cells=tuple(cones), source="test").encode())

        def state() -> GridState:
            return GridState.decode(reader.get(keys.map_grid, timeout_s=2)[0])

        wait_for(lambda: len(GridModel.from_state(state()).blocked_cells()) == 3, 20,
                 what="the observations to reach the map")
        model = GridModel.from_state(state())
        blocked = np.zeros((5, 10), dtype=bool)
        for x, y, _ in cones:
            blocked[y, x] = True
        np.testing.assert_array_equal(model.field, reference_distance_field(blocked, (8, 2)))
        np.testing.assert_array_equal(state().distance_field(), model.field)
        assert model.replans == 1 and model.counter((7, 2)) == 20
        # The change was also published as a compact delta.
        # (A GridState announced at start may come first, depending on timing.)
        while True:
            item = deltas.get(10)
            assert item is not None, "no delta published"
            delta = decode_any(item[1], GridState, GridDelta)
            if isinstance(delta, GridDelta):
                break
        assert len(item[1]) < 1024
        assert sorted(delta.cells) == sorted((x, y, True, 20) for x, y, _ in cones)
    finally:
        sender.close()
        reader.close()
        code = stop(proc)
    assert code == 0, log.read_text()


def test_namespaces_keep_runs_apart(router, ns, tmp_path, client):
    proc, log = _start_mapping(router, ns, tmp_path)
    other = Keys(ns + "x")
    try:
        _wait_alive(client, Keys(ns), proc, log)
        client.put(other.map_observe, Observation(cells=((1, 1, True),)).encode())
        assert client.get(other.map_grid, timeout_s=0.5) == []
        state = GridState.decode(client.get(Keys(ns).map_grid)[0])
        assert GridModel.from_state(state).blocked_cells() == []
        # --ns is zenoh's session namespace: a session under it sees the role's keys, token
        # and queryable without the prefix, and one under another namespace none of them.
        for name, sees in ((ns, True), (ns + "x", False)):
            inside = open_bus(SessionOptions(connect=(router,), namespace=name))
            try:
                assert (inside.alive(Keys().alive("mapping"), 0.5) != []) == sees, name
                assert bool(inside.get(Keys().map_grid, timeout_s=0.5)) == sees, name
            finally:
                inside.close()
    finally:
        stop(proc)


def test_garbage_on_every_key_then_still_serving(router, ns, tmp_path, client):
    keys = Keys(ns)
    proc, log = _start_mapping(router, ns, tmp_path, module=True)
    try:
        _wait_alive(client, keys, proc, log)
        junk = [b"", b"\xff\xfe", b"\x00" * 200_000, msgpack.packb([1, 2, 3]),
                msgpack.packb({"_s": "gridnav.Observation", "_v": 1, "cells": [[50, 50, True]]}),
                msgpack.packb({"_s": "gridnav.ForgetTick", "_v": 1, "count": "many"})]
        for payload in junk * 20:
            client.put(keys.map_observe, payload)
            client.put(keys.map_tick, payload)
            client.put(keys.map_grid, payload)
        client.get(keys.map_grid, payload=b"\xde\xad")
        client.put(keys.map_observe, Observation(cells=((4, 4, True),)).encode())
        wait_for(lambda: GridModel.from_state(GridState.decode(
            client.get(keys.map_grid)[0])).blocked_cells() == [(4, 4)], 20,
            what="a good observation after the garbage")
        assert proc.poll() is None
        text = log.read_text()
        assert "dropped a bad observe message" in text and "dropped a bad tick message" in text
        assert text.count("dropped a bad") <= 6  # rate-limited
        assert "Traceback" not in text
    finally:
        code = stop(proc)
    assert code == 0


def test_sigint_exits_zero_and_drops_the_token(router, ns, tmp_path, client):
    keys = Keys(ns)
    proc, log = _start_mapping(router, ns, tmp_path)
    try:
        _wait_alive(client, keys, proc, log)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
        wait_for(lambda: client.alive(keys.alive("mapping"), 0.5) == [], 10,
                 what="the token to go")
    finally:
        stop(proc)


def test_bad_map_exits_2_before_connecting(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("Dimensione: {altezza: 0, lunghezza: 3}\nInizio: [0, 0]\nArrivo: [1, 0]\n")
    res = subprocess.run(gridnav_command("mapping", "--map", str(bad), "--connect",
                                         "tcp/127.0.0.1:1"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"gridnav mapping: {bad}: Dimensione.altezza: must be at least 1, got 0"]


def test_zenoh_config_file_and_its_errors(router, ns, tmp_path, client):
    conf = tmp_path / "client.json5"
    conf.write_text('{ mode: "client", connect: { endpoints: ["%s"] },\n'
                    '  scouting: { multicast: { enabled: false } } }\n' % router)
    log = tmp_path / "mapping.log"
    proc = spawn(gridnav_command("mapping", "--map", "config/mappa.yaml", "--ns", ns,
                                 "--zenoh-config", str(conf)), log)
    try:
        _wait_alive(client, Keys(ns), proc, log)
    finally:
        assert stop(proc) == 0
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    res = subprocess.run(gridnav_command("mapping", "--map", "config/mappa.yaml",
                                         "--zenoh-config", str(broken)),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and str(broken) in res.stderr
