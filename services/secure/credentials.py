"""``gridnav secure init DIR``: credentials and configs for a secured network.

Every session must prove who it is, and an access-control policy on the
router decides what it may do: only the ``navigation`` user may put or query
``nav/cmd`` and ``map/goal``; only ``teleop`` users (``gridnav teleop``) and
the ROS 2 bridge's ``ros2`` user may put ``nxt/cmd_vel`` or set a goal
(``nav/goal``). Two ways to prove
it (``--auth``):

- ``usrpwd``: zenoh's user/password authentication. DIR gets ``users.txt``,
  the router's dictionary (``user:password`` per line, random passwords from
  ``secrets``).
- ``tls``: mutual TLS. DIR gets its own certificate authority (``ca.pem``,
  and ``ca.key`` to sign more certificates later), a server certificate for
  the router (valid for the hosts of ``--listen``, ``--connect`` and
  ``--host``) and a client certificate per user whose common name is the
  user, all made by the ``openssl`` command. The link is encrypted, and a
  session without a certificate from that CA cannot join.

Both write ``router.json5`` and a client config per user (``<user>.json5``,
for ``--zenoh-config``) from the templates in ``config/secure/``. With TLS
each config carries its certificate and key inline (base64), so one file is
all a machine needs. DIR is mode 0700 and every file in it 0600; nothing
secret is written anywhere else.
"""

from __future__ import annotations

import base64
import ipaddress
import os
import secrets
import shutil
import subprocess
from pathlib import Path

from common.errors import ConfigError, GridnavError

USERS = ("navigation", "robot", "mapping", "viewer", "teleop", "monitor", "ros2")
SCHEMES = {"usrpwd": "tcp", "tls": "tls"}  # --auth -> the endpoints' scheme
TEMPLATES = Path(__file__).resolve().parents[2] / "config" / "secure"
CA_DAYS, CERT_DAYS = 3650, 825


def default_endpoint(auth: str) -> str:
    return f"{SCHEMES.get(auth, 'tcp')}/127.0.0.1:7447"


def init(out: Path, listen: str, connect: str, auth: str = "usrpwd",
         hosts: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Write the files above; return the users."""
    if auth not in SCHEMES:
        raise ConfigError(f"--auth: {auth!r} is not one of {', '.join(SCHEMES)}")
    scheme = SCHEMES[auth]
    for flag, endpoint in (("--listen", listen), ("--connect", connect)):
        if not endpoint.startswith(f"{scheme}/"):
            raise ConfigError(f"{flag}: {endpoint!r}: --auth {auth} needs a "
                              f"{scheme}/HOST:PORT endpoint")
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out}: exists and is not empty; pick a new directory")
    out.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(out, 0o700)
    if auth == "tls":
        ca, pems = _make_certificates(out, _hosts(listen, connect, hosts))
        router_auth = _tls_block("listen", ca, *pems["router"])
        client_auth = {u: _tls_block("connect", ca, *pems[u]) for u in USERS}
        identity = "cert_common_names"
    else:
        passwords = {user: secrets.token_urlsafe(18) for user in USERS}
        _write(out / "users.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()))
        # Absolute, so the router finds it from any working directory.
        router_auth = f'auth: {{ usrpwd: {{ dictionary_file: "{out.resolve() / "users.txt"}" }} }},'
        client_auth = {u: f'auth: {{ usrpwd: {{ user: "{u}", password: "{p}" }} }},'
                       for u, p in passwords.items()}
        identity = "usernames"
    router = (TEMPLATES / "router.json5.template").read_text()
    _write(out / "router.json5", router.replace("@LISTEN@", listen)
           .replace("@AUTH@", router_auth).replace("@IDENTITY@", identity))
    client = (TEMPLATES / "client.json5.template").read_text().replace("@CONNECT@", connect)
    for user, block in client_auth.items():
        _write(out / f"{user}.json5", client.replace("@AUTH@", block))
    return USERS


def _tls_block(side: str, ca_pem: bytes, cert_pem: bytes, key_pem: bytes) -> str:
    """The ``transport/link/tls`` settings of the router (``listen``) or a client, inline."""
    def b64(pem: bytes) -> str:
        return base64.b64encode(pem).decode()

    return (f'link: {{ tls: {{ enable_mtls: true,\n'
            f'      root_ca_certificate_base64: "{b64(ca_pem)}",\n'
            f'      {side}_certificate_base64: "{b64(cert_pem)}",\n'
            f'      {side}_private_key_base64: "{b64(key_pem)}" }} }},')


def _hosts(listen: str, connect: str, extra: tuple[str, ...]) -> list[str]:
    """The names the router's certificate must be valid for."""
    names = ["localhost", "127.0.0.1"]
    for endpoint in (listen, connect):
        host = endpoint.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
        names.append(host)
    names.extend(extra)
    return [h for i, h in enumerate(names) if h and h not in names[:i]
            and h not in ("0.0.0.0", "::")]


def _san(host: str) -> str:
    try:
        ipaddress.ip_address(host)
        return f"IP:{host}"
    except ValueError:
        return f"DNS:{host}"


def _make_certificates(out: Path,
                       hosts: list[str]) -> tuple[bytes, dict[str, tuple[bytes, bytes]]]:
    """Make DIR's CA (kept in DIR) and the router's and users' certificates.

    Returns the CA's certificate and ``{name: (certificate, key)}``, all PEM;
    only the CA's files stay in DIR, the others go inline into the configs.
    """
    if shutil.which("openssl") is None:
        raise GridnavError("--auth tls: the openssl command is needed "
                           "(Debian: apt-get install openssl)")
    _openssl(out, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", str(CA_DAYS),
             "-subj", "/CN=nxt-gridnav CA", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    for f in out.iterdir():
        os.chmod(f, 0o600)
    pems = {name: _leaf(out, name, usage, names)
            for name, usage, names in (("router", "serverAuth", hosts),
                                       *((user, "clientAuth", []) for user in USERS))}
    return (out / "ca.pem").read_bytes(), pems


def _leaf(out: Path, name: str, usage: str, hosts: list[str]) -> tuple[bytes, bytes]:
    """A certificate signed by DIR's CA with common name ``name``, and its key (PEM)."""
    files = {kind: out / f"{name}.{kind}" for kind in ("csr", "ext", "key", "pem")}
    lines = ["basicConstraints=critical,CA:FALSE", "keyUsage=critical,digitalSignature",
             f"extendedKeyUsage={usage}"]
    if hosts:
        lines.append("subjectAltName=" + ",".join(_san(h) for h in hosts))
    _write(files["ext"], "\n".join(lines) + "\n")
    try:
        _openssl(out, "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                 "-nodes", "-keyout", files["key"].name, "-out", files["csr"].name,
                 "-subj", f"/CN={name}")
        _openssl(out, "x509", "-req", "-in", files["csr"].name, "-CA", "ca.pem",
                 "-CAkey", "ca.key", "-set_serial", str(secrets.randbits(63)),
                 "-days", str(CERT_DAYS), "-extfile", files["ext"].name,
                 "-out", files["pem"].name)
        return files["pem"].read_bytes(), files["key"].read_bytes()
    finally:
        for f in files.values():
            f.unlink(missing_ok=True)


def _openssl(cwd: Path, *args: str) -> None:
    res = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True,
                         timeout=60, env={**os.environ, "OPENSSL_CONF": os.devnull})
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["no output"])[-1]
        raise GridnavError(f"openssl {args[0]} failed: {last}")


def _write(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
