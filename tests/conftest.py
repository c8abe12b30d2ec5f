"""Shared fixtures: a Zenoh router on a free loopback port, a unique namespace."""

from __future__ import annotations

import contextlib

import uuid
from pathlib import Path
from typing import Iterator

import pytest

from common.procs import free_port, gridnav_command, spawn, stop, wait_for

REPO = Path(__file__).resolve().parent.parent


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hardware", action="store_true", help="run tests that need a real NXT")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs a real NXT brick: run with --hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def ns() -> str:
    """A key namespace no other test uses."""
    return "t" + uuid.uuid4().hex[:12]


@contextlib.contextmanager
def running_router(log_dir: Path) -> Iterator[str]:
    """A ``gridnav router`` process on a free 127.0.0.1 port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = log_dir / "router.log"
    proc = spawn(gridnav_command("router", "--listen", endpoint), log)
    try:
        from common.bus import SessionOptions, open_bus

        def up() -> bool:
            try:
                open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=0.2)).close()
                return True
            except Exception:
                return proc.poll() is not None  # exited: fail below, not by timeout

        wait_for(up, 20, what="the router")
        assert proc.poll() is None, log.read_text()
        yield endpoint
    finally:
        stop(proc)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[str]:
    """A router for one test."""
    with running_router(tmp_path) as endpoint:
        yield endpoint


@pytest.fixture(scope="module")
def module_router(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A router shared by the tests of one module (each still under its own namespace)."""
    with running_router(tmp_path_factory.mktemp("router")) as endpoint:
        yield endpoint
