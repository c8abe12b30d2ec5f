"""Keys under namespaces, the simulated clock, the in-memory bus."""

from __future__ import annotations

import threading

import pytest

from common import keys as K
from common.bus import Inbox
from tests.support.memory_bus import MemoryBus, key_matches
from common.clock import ClockStalled, FollowingClock, WallClock
from common.errors import ConfigError
from common.keys import Keys


def test_keys_and_namespaces() -> None:
    assert Keys().odom == "nxt/odom"
    assert Keys("lab1").odom == "lab1/nxt/odom"
    assert Keys("a/b").nav_cmd == "a/b/nav/cmd"
    assert Keys("lab1").alive("mapping") == "lab1/alive/mapping"
    assert Keys("lab1").relative("lab1/map/grid") == K.MAP_GRID
    for key in K.ALL:
        assert key == key.lower() and "*" not in key
    for bad in ("a*", "**", "a//b", "/a", "a/", "sp ace", "a$b", "a?b", "a#b"):
        with pytest.raises(ConfigError):
            Keys(bad)


def test_key_matching() -> None:
    assert key_matches("ns/**", "ns/nxt/odom")
    assert key_matches("ns/*/odom", "ns/nxt/odom")
    assert not key_matches("ns/*", "ns/nxt/odom")
    assert not key_matches("other/**", "ns/nxt/odom")


def test_sim_clock_waits_on_simulated_time() -> None:
    clock = FollowingClock(stall_timeout_s=5)
    done = threading.Event()

    def waiter() -> None:
        clock.sleep(2.0)
        done.set()

    t = threading.Thread(target=waiter)
    t.start()
    clock.advance(1.0)
    assert not done.wait(0.1)
    clock.advance(2.5)
    assert done.wait(5)
    t.join()
    clock.advance(1.0)  # never backwards
    assert clock.now() == 2.5


def test_sim_clock_stall_and_stop() -> None:
    clock = FollowingClock(stall_timeout_s=0.2)
    with pytest.raises(ClockStalled):
        clock.sleep(1.0)
    stop = threading.Event()
    stop.set()
    assert clock.sleep(1.0, stop) is False
    assert WallClock().sleep(10.0, stop) is False


def test_memory_bus_pubsub_query_liveliness() -> None:
    a = MemoryBus()
    b = a.attach()
    inbox = Inbox()
    a.subscribe("ns/**", lambda k, p: inbox.post(k, p))
    b.put("ns/x", b"1")
    assert inbox.get(0.1) == ("ns/x", b"1")

    def answer(req) -> None:
        req.reply(b"state")
        req.finish()

    a.queryable("ns/q", answer)
    assert b.get("ns/q") == [b"state"]
    a.liveliness_token("ns/alive/a")
    assert b.alive("ns/alive/**") == ["ns/alive/a"]


def test_sim_clock_follows_the_bus() -> None:
    from common.clock import follow_sim_clock
    from common.messages import SimClock as SimClockMsg

    net = MemoryBus()
    clock = FollowingClock()
    bad: list[Exception] = []
    follow_sim_clock(net.attach(), Keys("u").sim_clock, clock, bad.append)
    sender = net.attach()
    sender.put(Keys("u").sim_clock, SimClockMsg(t_s=4.5).encode())
    sender.put(Keys("u").sim_clock, b"\x00junk")
    sender.put(Keys("u").sim_clock, SimClockMsg(t_s=1.0).encode())  # late: ignored
    assert clock.now() == 4.5 and len(bad) == 1
