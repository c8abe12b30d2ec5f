"""The link between a computer and an NXT, as the virtual brick emulates it: USB, Bluetooth, or ideal.

A real link costs time twice: each telegram occupies it for a while (the
Bluetooth module sends one about every 30 ms), and then travels for a
latency with some jitter. A request and its reply each pay both, in order,
so a round trip over USB takes 10-20 ms and over Bluetooth 100-150 ms
(``shared/NXT-FACTS.md``), and a no-reply telegram (SET_OUTPUT_STATE) still
holds the link up for the requests behind it. Bluetooth also answers late
now and then. The brick acts on a telegram when it arrives: a motor starts
then, a sensor is read then.

:class:`Link` schedules one direction: given when a telegram was handed to
it, when it arrives at the other end. Pure code with an injected random
generator; the server sleeps until the times it returns.
"""

from __future__ import annotations

import random
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkProfile:
    """One kind of link; every time in seconds, each way."""

    name: str
    per_telegram_s: float = 0.0   # the link is busy this long sending one telegram
    latency_s: float = 0.0        # then it travels this long
    jitter_s: float = 0.0         # plus up to this much more, uniformly
    late_p: float = 0.0           # the chance that a reply comes late
    late_s: float = 0.0           # by this much more

    def round_trip_s(self) -> tuple[float, float]:
        """The shortest and longest round trip of one request and its reply (not late)."""
        one_way = self.per_telegram_s + self.latency_s
        return 2 * one_way, 2 * (one_way + self.jitter_s)


LINKS: dict[str, LinkProfile] = {
    "ideal": LinkProfile("ideal"),
    # A round trip of 10-20 ms.
    "usb": LinkProfile("usb", per_telegram_s=0.002, latency_s=0.003, jitter_s=0.005),
    # A round trip of 100-140 ms, one reply in fifty 0.25 s late.
    "bluetooth": LinkProfile("bluetooth", per_telegram_s=0.030, latency_s=0.020, jitter_s=0.020,
                             late_p=0.02, late_s=0.25),
}


class Link:
    """One direction of a link: telegrams go out in order, each arrives when the profile says."""

    def __init__(self, profile: LinkProfile, rng: random.Random, replies: bool = False) -> None:
        self.profile = profile
        self.rng = rng
        self.replies = replies  # the brick-to-computer direction: late replies happen here
        self._free_at = 0.0     # when the link has sent what it was given
        self._last_arrival = 0.0

    def arrival(self, handed_at_s: float) -> float:
        """When a telegram handed to the link at ``handed_at_s`` arrives at the other end."""
        p = self.profile
        sent = max(handed_at_s, self._free_at) + p.per_telegram_s
        self._free_at = sent
        delay = p.latency_s + (self.rng.uniform(0.0, p.jitter_s) if p.jitter_s else 0.0)
        if self.replies and p.late_p and self.rng.random() < p.late_p:
            delay += p.late_s
        # A link keeps its order: jitter delays a telegram, it never overtakes.
        arrive = max(sent + delay, self._last_arrival)
        self._last_arrival = arrive
        return arrive
