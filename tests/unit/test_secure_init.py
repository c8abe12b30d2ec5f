"""`gridnav secure init`: what it writes, for whom the router's certificate is valid, bad flags."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from common.errors import ConfigError
from services.secure.credentials import USERS, init


def _inline(config: Path, field: str) -> bytes:
    match = re.search(field + r'_base64: "([^"]+)"', config.read_text())
    assert match, field
    return base64.b64decode(match.group(1))


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_tls_certificates_name_the_users_and_the_router_hosts(tmp_path: Path) -> None:
    out = tmp_path / "s"
    init(out, "tls/0.0.0.0:7447", "tls/lab.example:7447", "tls", ("10.0.0.5",))
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["ca.key", "ca.pem", "router.json5", *(f"{u}.json5" for u in USERS)])
    router_cert = tmp_path / "router.pem"
    router_cert.write_bytes(_inline(out / "router.json5", "listen_certificate"))
    text = subprocess.run(["openssl", "x509", "-in", str(router_cert), "-noout", "-text"],
                          capture_output=True, text=True, check=True).stdout
    assert "DNS:lab.example" in text and "IP Address:10.0.0.5" in text
    assert "IP Address:127.0.0.1" in text and "0.0.0.0" not in text
    assert "TLS Web Server Authentication" in text
    user_cert = tmp_path / "teleop.pem"
    user_cert.write_bytes(_inline(out / "teleop.json5", "connect_certificate"))
    subject = subprocess.run(["openssl", "x509", "-in", str(user_cert), "-noout", "-subject"],
                             capture_output=True, text=True, check=True).stdout
    assert subject.strip().endswith("CN = teleop")
    verify = subprocess.run(["openssl", "verify", "-CAfile", str(out / "ca.pem"), str(user_cert)],
                            capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "cert_common_names" in (out / "router.json5").read_text()


def test_bad_flags_and_a_used_directory(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--listen.*tls/HOST:PORT"):
        init(tmp_path / "a", "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447", "tls")
    with pytest.raises(ConfigError, match="--connect.*tcp/HOST:PORT"):
        init(tmp_path / "b", "tcp/127.0.0.1:7447", "tls/127.0.0.1:7447", "usrpwd")
    with pytest.raises(ConfigError, match="--auth"):
        init(tmp_path / "c", "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447", "kerberos")
    used = tmp_path / "used"
    used.mkdir()
    (used / "x").write_text("")
    with pytest.raises(ConfigError, match="not empty"):
        init(used, "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447")


def test_usrpwd_router_finds_its_dictionary_from_anywhere(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    init(Path("d"), "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447")
    router = (tmp_path / "d" / "router.json5").read_text()
    assert f'dictionary_file: "{tmp_path / "d" / "users.txt"}"' in router
    assert "usernames" in router
