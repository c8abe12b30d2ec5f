"""Give freed heap memory back to the operating system."""

from __future__ import annotations

import ctypes
import ctypes.util


def trim_heap() -> None:
    """``malloc_trim(0)``: return free pages at the heap's top and in its holes (glibc only).

    Python frees a large parse or a big message's buffers back to malloc, but
    malloc keeps the pages; a long-running role then looks as large as its
    worst moment. Elsewhere than glibc this does nothing.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        libc.malloc_trim(0)
    except (OSError, AttributeError):
        pass
