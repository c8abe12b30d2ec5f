"""gridnav nxt-info's hints: each common way of not finding a brick gets a line that says what to do."""

from __future__ import annotations

import errno

import usb.core

from services.robot.nxt_info import find_bricks, hint_for


def test_each_common_failure_gets_its_hint() -> None:
    assert "install it" in hint_for("usb", usb.core.NoBackendError("No backend available"))
    denied = usb.core.USBError("Access denied (insufficient permissions)", errno=errno.EACCES)
    assert "udev rule" in hint_for("usb", denied)
    assert "pip install pybluez" in hint_for("bluetooth", ImportError("No module named 'bluetooth'"))
    assert "paired" in hint_for("bluetooth", OSError(errno.EHOSTDOWN, "Host is down"))
    missing = FileNotFoundError(errno.ENOENT, "No such file", "/dev/rfcomm0")
    assert "/dev/rfcomm0 does not exist" in hint_for("devfile", missing)
    assert "dialout" in hint_for("devfile", PermissionError(errno.EACCES, "denied", "/dev/rfcomm0"))
    assert "nxt-server" in hint_for("socket", ConnectionRefusedError(111, "Connection refused"))


def test_a_failing_backend_does_not_hide_the_others() -> None:
    def find(find_all: bool, backends: list[str], config: None, **filters: object) -> list[str]:
        if backends == ["usb"]:
            raise usb.core.NoBackendError("No backend available")
        return ["a brick"] if backends == ["socket"] else []

    bricks, hints = find_bricks(["usb", "devfile", "socket"], find)
    assert bricks == ["a brick"]
    assert hints[0].startswith("usb: no libusb") and hints[1].startswith("devfile: no brick found")
