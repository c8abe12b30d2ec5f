"""Record a mission into MCAP, replay it into a fresh viewer: the same final map."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import cv2
import numpy as np

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.procs import gridnav_command, spawn, stop, wait_for
from services.recording.record import channels_of

REPO = Path(__file__).resolve().parents[2]


def test_record_then_replay_into_a_fresh_viewer(router: str, ns: str, tmp_path: Path) -> None:
    live, replayed = Keys(ns + "live"), Keys(ns + "again")
    mcap_file = tmp_path / "run.mcap"
    bus = open_bus(SessionOptions(connect=(router,)))
    recorder = spawn(gridnav_command("record", "--out", str(mcap_file), "--connect", router,
                                     "--ns", live.ns), tmp_path / "record.log")
    viewer = None
    try:
        wait_for(lambda: bool(bus.alive(live.alive("recorder"), 0.5)), 30, what="the recorder")
        res = subprocess.run(gridnav_command("run", "config/mappa.yaml", "--connect", router,
                                             "--ns", live.ns, "--out", str(tmp_path / "live")),
                             cwd=REPO, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(15) == 0
        channels = channels_of(mcap_file)
        assert {"nxt/odom", "map/grid", "nav/status", "sim/truth"} <= set(channels)
        assert set(channels["map/grid"]["schemas"]) == {"gridnav.GridState", "gridnav.GridDelta"}
        assert channels["nxt/odom"]["schemas"] == ["gridnav.Odom"]

        viewer = spawn(gridnav_command("viewer", "--out", str(tmp_path / "replayed"), "--connect",
                                       router, "--ns", replayed.ns), tmp_path / "viewer.log")
        rep = subprocess.run(gridnav_command("replay", str(mcap_file), "--speed", "0",
                                             "--wait-for", "viewer", "--connect", router,
                                             "--ns", replayed.ns),
                             cwd=REPO, capture_output=True, text=True, timeout=120)
        assert rep.returncode == 0, rep.stderr
        # The outcome reached the viewer (it draws map.png then), so the run is in.
        wait_for(lambda: (tmp_path / "replayed" / "map.png").exists(), 30,
                 what="the replayed outcome to reach the viewer")
        viewer.send_signal(signal.SIGTERM)
        assert viewer.wait(30) == 0
    finally:
        bus.close()
        stop(recorder)
        if viewer is not None:
            stop(viewer)
    a = cv2.imread(str(tmp_path / "live" / "map.png"))
    b = cv2.imread(str(tmp_path / "replayed" / "map.png"))
    assert a is not None and b is not None and a.shape == b.shape
    assert np.array_equal(a, b), f"{int((a != b).any(axis=2).sum())} pixels differ"
