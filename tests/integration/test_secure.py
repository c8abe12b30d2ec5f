"""The secured mode: authentication and an access-control policy on the router.

Both ways of proving who a session is, user/password and TLS client
certificates: without credentials a session cannot join; with a role's
credentials but not the navigation role's, nav/cmd gets no answer and
nxt/cmd_vel does not move the robot; the navigation user can drive it and a
teleop user can steer it.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import stat
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import msgpack
import pytest

from common.bus import Inbox, SessionOptions, open_bus
from common.errors import BusError
from common.keys import Keys
from common.messages import CmdVel, SimTruth
from common.procs import free_port, gridnav_command, spawn, stop, wait_for
from tests.support.nav import nav_payload

REPO = Path(__file__).resolve().parents[2]


def _session(conf: Path):
    return open_bus(SessionOptions(mode="client", config_file=str(conf), connect_timeout_s=5))


def _layout(url: str) -> dict | None:
    try:
        with urllib.request.urlopen(url + "/layout", timeout=5) as r:
            return json.loads(r.read())
    except OSError:
        return None


def _post_code(url: str, body: dict) -> int:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def _secrets(creds: Path, auth: str) -> list[str]:
    if auth == "usrpwd":
        users = dict(line.split(":", 1) for line in (creds / "users.txt").read_text().split())
        assert set(users) >= {"navigation", "robot", "viewer", "teleop"}
        assert len(set(users.values())) == len(users) and all(len(p) >= 20 for p in users.values())
        return list(users.values())
    keys = re.findall(r'_private_key_base64: "([^"]+)"', "".join(
        f.read_text() for f in creds.glob("*.json5")))
    assert len(keys) == 8 and len(set(keys)) == 8  # the router's and one per user
    assert "PRIVATE KEY" in (creds / "ca.key").read_text()
    return keys + [(creds / "ca.key").read_text().splitlines()[1]]


@pytest.mark.parametrize("auth", ["usrpwd", "tls"])
def test_only_authorised_sessions_move_the_robot(ns: str, tmp_path: Path, auth: str) -> None:
    if auth == "tls" and shutil.which("openssl") is None:
        pytest.skip("needs the openssl command")
    creds = tmp_path / "secure"
    endpoint = f"{'tls' if auth == 'tls' else 'tcp'}/127.0.0.1:{free_port()}"
    res = subprocess.run(gridnav_command("secure", "init", str(creds), "--auth", auth,
                                         "--listen", endpoint),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert stat.S_IMODE(creds.stat().st_mode) == 0o700
    for f in creds.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    for secret in _secrets(creds, auth):  # no secret committed
        found = subprocess.run(["git", "grep", "-q", "-F", "-e", secret], cwd=REPO)
        assert found.returncode == 1, "a secret is in the repository"

    keys = Keys(ns)
    procs = [spawn(gridnav_command("router", "--zenoh-config", str(creds / "router.json5")),
                   tmp_path / "router.log")]
    sessions = []
    try:
        def up() -> bool:
            try:
                sessions.append(_session(creds / "monitor.json5"))
                return True
            except BusError:
                return False

        wait_for(up, 30, 0.2, what="the secured router")
        watcher = sessions[-1]
        procs.append(spawn(gridnav_command("robot", "--map", "config/mappa.yaml", "--realtime",
                                           "--ns", ns, "--zenoh-config", str(creds / "robot.json5")),
                           tmp_path / "robot.log"))
        wait_for(lambda: bool(watcher.alive(keys.alive("robot"), 0.5)), 30, what="the robot")
        truths = Inbox()
        watcher.subscribe(keys.sim_truth, lambda _k, p: truths.post("t", SimTruth.decode(p)))

        def newest() -> SimTruth:
            item = truths.get(5)
            assert item is not None, "no sim/truth"
            latest = item[1]
            for _, newer in truths.drain():
                latest = newer
            return latest

        def pose() -> tuple[float, float, float]:
            t = newest()
            return t.x_m, t.y_m, t.yaw_rad

        start = pose()
        rotate = nav_payload(op="rotate", heading="E")
        # 1. No credentials: no session at all.
        with pytest.raises(BusError):
            open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=2))
        if auth == "tls":  # trusting the router is not enough: no client certificate
            anonymous = tmp_path / "anonymous.json5"
            ca = re.search(r'root_ca_certificate_base64: "([^"]+)"',
                           (creds / "viewer.json5").read_text()).group(1)
            anonymous.write_text('{ mode: "client", connect: { endpoints: ["%s"] }, transport: '
                                 '{ link: { tls: { root_ca_certificate_base64: "%s" } } } }'
                                 % (endpoint, ca))
            with pytest.raises(BusError):
                open_bus(SessionOptions(mode="client", config_file=str(anonymous),
                                        connect_timeout_s=2))
            # nor a certificate named "navigation" from another CA
            other = tmp_path / "other"
            res = subprocess.run(gridnav_command("secure", "init", str(other), "--auth", "tls",
                                                 "--listen", endpoint),
                                 cwd=REPO, capture_output=True, text=True, timeout=60)
            assert res.returncode == 0, res.stderr
            forged = (other / "navigation.json5").read_text()
            forged = re.sub(r'root_ca_certificate_base64: "[^"]+"',
                            f'root_ca_certificate_base64: "{ca}"', forged)
            (other / "forged.json5").write_text(forged)
            with pytest.raises(BusError):
                _session(other / "forged.json5")
        # 2. A role's credentials, not navigation's: nav/cmd and cmd_vel are dropped.
        viewer = _session(creds / "viewer.json5")
        sessions.append(viewer)
        assert viewer.get(keys.nav_cmd, payload=rotate, timeout_s=3) == []
        for _ in range(10):
            viewer.put(keys.cmd_vel, CmdVel(linear_mps=0.1, angular_radps=0.0).encode())
        t_sent = newest().t_s
        later = {"truth": newest()}

        def a_second_on() -> bool:
            later["truth"] = newest()
            return later["truth"].t_s > t_sent + 1.0

        wait_for(a_second_on, 10, what="a second of robot time")
        t = later["truth"]
        assert math.dist((t.x_m, t.y_m), start[:2]) < 1e-3 and t.yaw_rad == pytest.approx(start[2])
        # 3. The navigation user drives it.
        nav = _session(creds / "navigation.json5")
        sessions.append(nav)
        reply = msgpack.unpackb(nav.get(keys.nav_cmd, payload=rotate, timeout_s=30)[0])
        assert reply["ok"] and reply["heading"] == "E"
        assert abs(pose()[2]) < 0.1  # facing east now
        # 4. A teleop user steers it.
        teleop = _session(creds / "teleop.json5")
        sessions.append(teleop)
        before = pose()
        for _ in range(10):
            teleop.put(keys.cmd_vel, CmdVel(linear_mps=0.1, angular_radps=0.0).encode())
        wait_for(lambda: pose()[0] > before[0] + 0.01, 10, what="teleop to move the robot")
        # 5. Goals: the operator (teleop) and the ROS 2 bridge may set one, a viewer may not;
        # the mapping role's goal is the navigation role's alone. (A queryable stands in for
        # the navigation and mapping roles: the router's policy is what is checked.)
        served = watcher.queryable(keys.nav_goal, lambda req: (req.reply(b"ok"), req.finish()))
        served_map = watcher.queryable(keys.map_goal, lambda req: (req.reply(b"ok"),
                                                                   req.finish()))
        ros2 = _session(creds / "ros2.json5")
        sessions.append(ros2)
        for who, may in ((teleop, True), (ros2, True), (viewer, False), (nav, False)):
            assert (who.get(keys.nav_goal, payload=b"", timeout_s=3) == [b"ok"]) == may
        served_fleet = watcher.queryable(keys.fleet_goal, lambda req: (req.reply(b"ok"),
                                                                       req.finish()))
        for who, may in ((nav, True), (ros2, False), (teleop, False)):
            assert (who.get(keys.map_goal, payload=b"", timeout_s=3) == [b"ok"]) == may
            assert (who.get(keys.fleet_goal, payload=b"", timeout_s=3) == [b"ok"]) == may
        before = pose()
        for _ in range(10):
            ros2.put(keys.cmd_vel, CmdVel(linear_mps=0.1, angular_radps=0.0).encode())
        wait_for(lambda: pose()[0] > before[0] + 0.01, 10, what="the bridge to move the robot")
        # 6. The operator's page commands only with an identity allowed to: a viewer's is
        # read-only even with --control, a teleop user's is not.
        for user, may in (("viewer", False), ("teleop", True)):
            port = free_port()
            page = spawn(gridnav_command("viewer", "--serve", str(port), "--control", "--ns", ns,
                                         "--zenoh-config", str(creds / f"{user}.json5")),
                         tmp_path / f"page-{user}.log")
            procs.append(page)
            url = f"http://127.0.0.1:{port}"
            wait_for(lambda: _layout(url) is not None, 30, 0.2, what=f"the {user}'s page")
            assert _layout(url)["control"] is may, user
            code = _post_code(url + "/api/goal", {"robot": "", "x": 0, "y": 0})
            assert (code != 403) is may, (user, code)
            stop(page)
        served.undeclare()
        served_map.undeclare()
        served_fleet.undeclare()
    finally:
        for s in sessions:
            s.close()
        for p in reversed(procs):
            stop(p)
