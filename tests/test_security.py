"""Security: `ame certs`, TLS with client certificates, user/password login and the ACL.

A router opened with the generated ``router-zenoh.json5`` listens on free loopback
ports (TLS, and plain TCP to check the password on its own); clients log in with the
generated per-host configs. Checks: the certificates verify, a session without
credentials (or with a wrong password, or without a client certificate) is refused,
a host whose user may not command the robot cannot: its put on ``cmd_vel`` never
reaches a subscriber while the haptic host's does; and one host's password with
another host's certificate matches no ACL subject, so it can do nothing.
"""

from __future__ import annotations

import json
import shutil
import stat
import subprocess
import threading
import time

import pytest
import zenoh

from ame.certs import generate, read_users
from common.config import read_json5
from tests.kit import free_port, wait_for

HOSTS = ["mapping", "camera", "haptic", "tool", "guest"]  # guest: a valid login the ACL omits
ROBOT = "ame/satyrr"


def session_config(raw: dict, mode: str, connect=(), listen=()) -> zenoh.Config:
    conf = zenoh.Config.from_json5(json.dumps(raw))
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


@pytest.fixture(scope="module")
def secrets_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("secrets")
    generate(out, HOSTS)
    return out


@pytest.fixture(scope="module")
def secure_router(secrets_dir):
    """A router with the generated config; yields (tls endpoint, tcp endpoint)."""
    tls_ep = f"tls/localhost:{free_port()}"
    tcp_ep = f"tcp/127.0.0.1:{free_port()}"
    raw = read_json5(secrets_dir / "router-zenoh.json5")
    router = zenoh.open(session_config(raw, "router", listen=[tls_ep, tcp_ep]))
    try:
        yield tls_ep, tcp_ep
    finally:
        router.close()


class Clients:
    def __init__(self, secrets_dir, endpoint):
        self.dir, self.endpoint, self.opened = secrets_dir, endpoint, []

    def raw(self, host: str | None) -> dict:
        return read_json5(self.dir / f"{host}-zenoh.json5") if host else {}

    def open(self, host: str | None, raw: dict | None = None, endpoint: str | None = None):
        raw = self.raw(host) if raw is None else raw
        conf = session_config(raw, "client", connect=[endpoint or self.endpoint])
        conf.insert_json5("connect/timeout_ms", "1000")  # a refused login fails within 1 s
        s = zenoh.open(conf)
        self.opened.append(s)
        return s

    def close(self):
        for s in reversed(self.opened):
            s.close()


@pytest.fixture
def clients(secrets_dir, secure_router):
    c = Clients(secrets_dir, secure_router[0])
    yield c
    c.close()


class Inbox:
    """Collects payloads by key; ``wait`` polls until one arrives."""

    def __init__(self, session: zenoh.Session, key: str):
        self.items: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self._lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self, key: str | None = None) -> list[bytes]:
        with self._lock:
            return [p for k, p in self.items if key is None or k == key]

    def wait(self, key: str, payload: bytes, timeout_s: float = 5.0):
        wait_for(lambda: payload in self.payloads(key), timeout_s, what=f"{payload!r} on {key}")


def put_then_sentinel(session, key: str, payload: bytes, inbox: Inbox, tag: str) -> None:
    """Put ``payload`` on ``key``, then an allowed sentinel from the same session.

    Both travel the same link in order, so once the sentinel has arrived, the first
    put would have arrived too had the router let it through.
    """
    session.put(key, payload)
    sentinel = f"sentinel-{tag}".encode()
    session.put(f"{ROBOT}/sim/control", sentinel)
    inbox.wait(f"{ROBOT}/sim/control", sentinel)


# --------------------------------------------------------------------------- certs


def test_certs_verify_and_keys_are_private(secrets_dir):
    for h in HOSTS:
        cert = secrets_dir / f"{h}.pem"
        assert stat.S_IMODE((secrets_dir / f"{h}.key").stat().st_mode) == 0o600
        if shutil.which("openssl"):
            r = subprocess.run(
                ["openssl", "verify", "-CAfile", str(secrets_dir / "ca.pem"), str(cert)],
                capture_output=True,
                text=True,
                timeout=30,
            )
            assert r.returncode == 0, r.stdout + r.stderr
    users = read_users(secrets_dir / "users.txt")
    assert sorted(users) == sorted(HOSTS)
    assert len(set(users.values())) == len(HOSTS) and all(len(p) >= 16 for p in users.values())
    router = read_json5(secrets_dir / "router-zenoh.json5")
    assert router["access_control"]["enabled"] is True
    assert router["transport"]["link"]["tls"]["enable_mtls"] is True


def test_certs_rerun_keeps_ca_and_passwords_and_adds_sans(tmp_path):
    generate(tmp_path, ["mapping", "camera"], acl_path=None)
    ca, users = (tmp_path / "ca.pem").read_bytes(), read_users(tmp_path / "users.txt")
    generate(
        tmp_path, ["mapping", "camera"], {"mapping": ["10.0.0.1", "mapper.lan"]}, acl_path=None
    )
    assert (tmp_path / "ca.pem").read_bytes() == ca
    assert read_users(tmp_path / "users.txt") == users
    x509 = pytest.importorskip("cryptography.x509")
    cert = x509.load_pem_x509_certificate((tmp_path / "mapping.pem").read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "mapper.lan" in san.get_values_for_type(x509.DNSName)
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1", "10.0.0.1"]


@pytest.mark.skipif(not shutil.which("openssl"), reason="no openssl command")
def test_certs_openssl_backend_gives_working_tls(tmp_path):
    generate(tmp_path, ["mapping", "haptic"], backend="openssl")
    ep = f"tls/localhost:{free_port()}"
    router = zenoh.open(
        session_config(read_json5(tmp_path / "router-zenoh.json5"), "router", listen=[ep])
    )
    try:
        s = zenoh.open(
            session_config(read_json5(tmp_path / "haptic-zenoh.json5"), "client", connect=[ep])
        )
        try:
            assert list(s.info.routers_zid())
        finally:
            s.close()
    finally:
        router.close()


def test_ame_certs_command(tmp_path):
    from ame.cli import main

    assert (
        main(
            [
                "certs",
                "--out",
                str(tmp_path),
                "--hosts",
                "mapping,camera",
                "--san",
                "camera=10.1.2.3",
            ]
        )
        == 0
    )
    assert (tmp_path / "camera-zenoh.json5").is_file()
    with pytest.raises(SystemExit) as exc:
        main(["certs", "--out", str(tmp_path), "--san", "nohost=1.2.3.4"])
    assert exc.value.code == 2


# --------------------------------------------------------------------------- login


def test_tls_session_with_host_certificate_and_password_works(clients):
    hap = clients.open("haptic")
    assert list(hap.info.routers_zid()), "logged-in client sees no router"
    cam = clients.open("camera")
    inbox = Inbox(hap, f"{ROBOT}/**")
    t0 = time.monotonic()
    wait_for(
        lambda: (cam.put(f"{ROBOT}/odom", b"o1"), b"o1" in inbox.payloads())[1],
        5.0,
        period_s=0.05,
        what="odom over TLS",
    )
    assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize(
    "how", ["no-credentials", "wrong-password", "no-client-cert", "no-ca", "plain-tcp-no-password"]
)
def test_unauthenticated_session_is_refused(clients, secure_router, how):
    raw = clients.raw("camera")
    tls, auth = raw["transport"]["link"]["tls"], raw["transport"]["auth"]["usrpwd"]
    endpoint = None
    if how == "no-credentials":
        raw = {}
    elif how == "wrong-password":
        auth["password"] = "not-the-password"
    elif how == "no-client-cert":
        for k in ("connect_certificate", "connect_private_key"):
            tls.pop(k)
        tls["enable_mtls"] = False
    elif how == "no-ca":
        tls.pop("root_ca_certificate")
    else:  # the TCP listener needs the password just the same
        raw = {}
        endpoint = secure_router[1]
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError):
        clients.open(None, raw=raw, endpoint=endpoint)
    assert time.monotonic() - t0 < 15.0


def test_password_alone_works_on_tcp_listener(clients, secure_router):
    raw = clients.raw("camera")
    raw["transport"].pop("link")
    s = clients.open(None, raw=raw, endpoint=secure_router[1])
    assert list(s.info.routers_zid())


# --------------------------------------------------------------------------- ACL


@pytest.mark.parametrize("intruder", ["camera", "mapping", "tool"])
def test_wrong_role_cannot_command_robot(clients, intruder):
    robot = clients.open("camera")  # stands for whatever drives the robot base
    inbox = Inbox(robot, f"{ROBOT}/**")
    bad = clients.open(intruder)
    for key in ("cmd_vel", "haptics/force", "device/state"):
        put_then_sentinel(
            bad, f"{ROBOT}/{key}", f"{intruder}-{key}".encode(), inbox, f"{intruder}-{key}"
        )
        assert inbox.payloads(f"{ROBOT}/{key}") == [], f"{intruder} put on {key} got through"
    hap = clients.open("haptic")
    put_then_sentinel(hap, f"{ROBOT}/cmd_vel", b"haptic-cmd", inbox, "haptic")
    assert inbox.payloads(f"{ROBOT}/cmd_vel") == [b"haptic-cmd"]


def test_only_camera_host_puts_sensor_keys(clients):
    hap = clients.open("haptic")
    inbox = Inbox(hap, f"{ROBOT}/**")
    for intruder in ("haptic", "mapping", "tool"):
        s = clients.open(intruder)  # its own session: a local put would skip the router
        for key in ("odom", "camera/rgbd"):
            put_then_sentinel(s, f"{ROBOT}/{key}", b"fake", inbox, f"{intruder}-{key}")
    assert inbox.payloads(f"{ROBOT}/odom") == [] and inbox.payloads(f"{ROBOT}/camera/rgbd") == []
    cam = clients.open("camera")
    put_then_sentinel(cam, f"{ROBOT}/odom", b"real-odom", inbox, "camera")
    assert inbox.payloads(f"{ROBOT}/odom") == [b"real-odom"]


def test_user_missing_from_acl_can_do_nothing(clients):
    hap = clients.open("haptic")
    inbox = Inbox(hap, f"{ROBOT}/**")
    guest = clients.open("guest")  # logs in (valid password and certificate) ...
    guest.put(f"{ROBOT}/haptics/mode", b"lh")
    guest.put(f"{ROBOT}/sim/control", b"guest")
    cam = clients.open("camera")
    put_then_sentinel(cam, f"{ROBOT}/haptics/mode", b"amgpf", inbox, "after-guest")
    assert b"lh" not in inbox.payloads() and b"guest" not in inbox.payloads()
    # ... and cannot read either: its subscriber sees none of the traffic
    seen = Inbox(guest, f"{ROBOT}/**")
    put_then_sentinel(cam, f"{ROBOT}/odom", b"o-guest", inbox, "guest-read")
    assert seen.payloads() == []


def test_queries_and_liveliness_pass_for_listed_hosts(clients):
    mapping = clients.open("mapping")
    token = mapping.liveliness().declare_token(f"{ROBOT}/alive/memory")

    def on_query(q):
        q.reply(q.key_expr, b"status")

    qbl = mapping.declare_queryable(f"{ROBOT}/config/memory", on_query)
    tool = clients.open("tool")

    def alive():
        return [
            str(r.ok.key_expr)
            for r in tool.liveliness().get(f"{ROBOT}/alive/**", timeout=1.0)
            if r.ok
        ]

    wait_for(lambda: f"{ROBOT}/alive/memory" in alive(), 5.0, what="liveliness via ACL")
    replies = [
        r.ok.payload.to_bytes() for r in tool.get(f"{ROBOT}/config/memory", timeout=2.0) if r.ok
    ]
    assert replies == [b"status"]
    del token, qbl


def test_password_of_one_host_with_certificate_of_another_gets_nothing(clients, secrets_dir):
    hap = clients.open("haptic")
    inbox = Inbox(hap, f"{ROBOT}/**")
    raw = clients.raw("camera")  # camera's user and password ...
    tls = raw["transport"]["link"]["tls"]
    tls["connect_certificate"] = str(secrets_dir / "haptic.pem")  # ... haptic's certificate
    tls["connect_private_key"] = str(secrets_dir / "haptic.key")
    mixed = clients.open(None, raw=raw)
    mixed.put(f"{ROBOT}/cmd_vel", b"mixed-cmd")
    mixed.put(f"{ROBOT}/odom", b"mixed-odom")
    mixed.put(f"{ROBOT}/sim/control", b"mixed-control")
    cam = clients.open("camera")
    put_then_sentinel(cam, f"{ROBOT}/haptics/mode", b"gpf", inbox, "after-mixed")
    assert not {b"mixed-cmd", b"mixed-odom", b"mixed-control"} & set(inbox.payloads())
