"""``gridnav run``'s progress: one live line on a terminal, a plain line per move elsewhere."""

from __future__ import annotations

from typing import TextIO

from common.messages import NavStatus


class Progress:
    """One live line on a terminal; a plain line per move elsewhere."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.tty = out.isatty()
        self._last_moves = -1
        self._shown = False

    def show(self, st: NavStatus) -> None:
        line = (f"sim {st.t_s:7.1f} s  cell ({st.cell[0]}, {st.cell[1]})  moves {st.moves}  "
                f"scans {st.scans}  replans {st.replans}  {st.state}")
        if self.tty:
            self.out.write("\r" + line.ljust(78)[:78])
            self.out.flush()
            self._shown = True
        elif st.moves != self._last_moves:
            self.out.write(line + "\n")
            self.out.flush()
        self._last_moves = st.moves

    def note(self, text: str) -> None:
        """A line of its own, between progress updates."""
        if self.tty and self._shown:
            self.out.write("\n")
            self._shown = False
        self.out.write(text + "\n")
        self.out.flush()

    def done(self) -> None:
        if self.tty and self._shown:
            self.out.write("\n")
            self.out.flush()
