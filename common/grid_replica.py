"""A copy of the mapping role's grid, kept up to date from ``map/grid``.

The mapping role owns the grid; every other role that needs it (navigation,
the viewer, a replay, ``gridnav run``'s report) holds a replica: the full
state once (a ``GridState``, from a query on ``map/grid`` or from the stream),
then the ``GridDelta`` published on every change. A delta that does not
follow the replica's revision means one was missed: the replica drops its
copy and asks for the full state again.
"""

from __future__ import annotations

import logging
import time
from typing import Callable

from common.bus import Bus, Inbox
from common.errors import BusError, MessageError
from common.grid_model import GridModel
from common.keys import Keys
from common.messages import GridDelta, GridState, decode_any

logger = logging.getLogger(__name__)


def fetch_state(bus: Bus, keys: Keys, timeout_s: float) -> GridState | None:
    """The mapping role's full grid, asked once; None if it did not answer (or answered badly)."""
    for payload in bus.get(keys.map_grid, timeout_s=timeout_s):
        try:
            return GridState.decode(payload)
        except MessageError as exc:
            logger.warning("dropped a bad map/grid reply: %s", exc)
    return None


class GridReplica:
    """The grid as the mapping role last told it; ``model`` is None until the first state.

    Two ways to feed it: :meth:`feed` each ``map/grid`` payload from the
    role's own inbox (the viewer does, to keep the grid in order with what
    else it follows), or :meth:`follow` the key and call :meth:`update`
    before each use (the navigation role does).
    """

    def __init__(self, bus: Bus, keys: Keys, backend: str = "auto") -> None:
        self.bus, self.keys, self.backend = bus, keys, backend
        self.model: GridModel | None = None
        self.resyncs = 0  # gaps seen: full states fetched again
        self._pending: Inbox | None = None

    def follow(self) -> None:
        """Subscribe to ``map/grid``; :meth:`update` applies what arrived."""
        self._pending = Inbox()
        pending = self._pending
        self.bus.subscribe(self.keys.map_grid, lambda _k, p: pending.post("grid", p))

    def fetch(self, timeout_s: float) -> bool:
        """Ask once for the full state; True when the replica has a grid afterwards."""
        state = fetch_state(self.bus, self.keys, timeout_s)
        if state is not None:
            self.apply(state, replace=True)
            return True
        return self.model is not None

    def sync(self, timeout_s: float) -> GridModel:
        """The grid, fetching the full state until the mapping role answers; BusError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self.model is None:
            if self.fetch(min(2.0, timeout_s)):
                break
            if time.monotonic() > deadline:
                raise BusError(f"the mapping role did not answer map/grid within {timeout_s:g} s")
        assert self.model is not None
        return self.model

    def feed(self, payload: bytes) -> bool:
        """Apply one ``map/grid`` payload; True if the grid changed. MessageError if it is bad."""
        return self.apply(decode_any(payload, GridDelta, GridState))

    def apply(self, msg: GridState | GridDelta, replace: bool = False) -> bool:
        """Apply a full state or a delta; True if the grid changed.

        A state replaces the copy unless the copy is newer (a late copy of the
        owner's start-up announcement must not undo the deltas since); with
        ``replace`` (the answer to our own query) it always does. A delta
        that does not follow the copy drops it (:attr:`model` is None again).
        """
        if isinstance(msg, GridState):
            if replace or self.model is None or msg.rev >= self.model.rev:
                self.model = GridModel.from_state(msg, backend=self.backend)
                return True
            return False
        if self.model is None:
            return False
        before = self.model.rev
        if not self.model.apply_delta(msg):
            logger.info("map/grid revision %d does not follow ours (%d): fetching the grid again",
                        msg.base_rev, self.model.rev)
            self.model = None
            self.resyncs += 1
            return False
        return self.model.rev != before

    def update(self, on_bad: Callable[[MessageError], None]) -> bool:
        """Apply what arrived since the last call (see :meth:`follow`); True if the grid changed."""
        changed = False
        if self._pending is not None:
            for _, payload in self._pending.drain():
                try:
                    changed |= self.feed(payload)
                except MessageError as exc:
                    on_bad(exc)
        return changed
