"""Child processes for ``gridnav run`` and the tests: start, wait for, stop by PID."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

REPO_ROOT = Path(__file__).resolve().parent.parent


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


PARENT_ENV = "GRIDNAV_PARENT_PID"  # set by spawn: the process that started this one


def gridnav_command(*args: str) -> list[str]:
    """The command line that runs ``gridnav ARGS`` with this interpreter."""
    return [sys.executable, "-m", "services.cli", *args]


def spawn(cmd: Sequence[str], log_path: Path | None = None,
          env: dict[str, str] | None = None) -> subprocess.Popen:
    """Start ``cmd`` in its own process group, output to ``log_path`` (or inherited). A
    gridnav process so started stops when this one dies (common.lifecycle)."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + full_env.get("PYTHONPATH", "")
    full_env.setdefault("PYTHONUNBUFFERED", "1")
    if env:
        full_env.update(env)
    full_env[PARENT_ENV] = str(os.getpid())  # it stops when this process dies (lifecycle)
    out = open(log_path, "ab") if log_path is not None else None
    try:
        return subprocess.Popen(list(cmd), stdout=out, stderr=subprocess.STDOUT if out else None,
                                stdin=subprocess.DEVNULL, env=full_env, cwd=str(REPO_ROOT),
                                start_new_session=True)
    finally:
        if out is not None:
            out.close()


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> int | None:
    """SIGTERM ``proc`` by its PID, then SIGKILL after ``timeout_s``; return its exit code."""
    if proc.poll() is None:
        try:
            proc.send_signal(signal.SIGTERM)
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(timeout_s)
        except ProcessLookupError:
            pass
    return proc.poll()


def reap(proc: subprocess.Popen) -> tuple[int, float | None] | None:
    """If ``proc`` has exited, collect it: its exit code and its peak RSS [MB]; None while it runs.

    The peak comes from the kernel's accounting of the child (``wait4``), so it
    is known although the process is gone (None if it was collected before).
    ``proc.returncode`` is set too.
    """
    if proc.returncode is not None:
        return proc.returncode, None
    try:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
    except ChildProcessError:  # collected elsewhere: no accounting left
        return (proc.poll() or 0), None
    if pid == 0:
        return None
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss / 1024  # ru_maxrss is in KiB on Linux


def memory_mb(pid: int, field: str = "VmRSS") -> float | None:
    """A process's resident memory [MB]: ``VmRSS`` now, or ``VmHWM`` its peak (Linux)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def wait_for(condition: Callable[[], bool], timeout_s: float, interval_s: float = 0.02,
             what: str = "condition") -> None:
    """Poll ``condition`` until it holds; TimeoutError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(interval_s)
