"""The three-host layout (camera, mapping with the router, haptic) on one machine.

Each "host" is its own ``ame up`` process with its own profile, derived from
``deploy/three-hosts/`` (or ``secure/``), reaching the router through its own
endpoint. Variants: plain TCP on loopback; TLS + login + ACL on loopback; and, where
this process may create network namespaces, each host in its own namespace joined
to the mapping host by a veth pair (plain and secure). The services are the
real ones (lighter frame sizes and loop rates) once every module and config
exists, else (or with ``AME_DUMMY_SERVICES=1``) the stand-ins of
``tests/fixtures/dummy_service.py`` (liveliness and config only). With the real
services each test also waits until data has crossed between the hosts (odometry to
haptics, frames to the mapper, force to the device, cmd_vel to the simulator).
"""

from __future__ import annotations

import os
import uuid

import pytest

from ame.certs import generate
from ame.launcher import LAUNCHER_NAME
from common.config import read_json5
from tests.hostlayout import (
    HOSTS,
    NetnsLab,
    Up,
    expected_services,
    make_profiles,
    netns_reason,
    real_services_missing,
    wait_services,
)
from tests.kit import free_port, wait_for

READY_S = 90  # generous: two shared cores start seven Python processes


def use_real() -> bool:
    """The real services once they all exist (``AME_DUMMY_SERVICES=1``: stand-ins)."""
    if os.environ.get("AME_DUMMY_SERVICES") == "1":
        return False
    missing = real_services_missing()
    if missing:
        if os.environ.get("AME_REAL_SERVICES") == "1":
            pytest.skip(f"real services not all there yet: {missing}")
        return False
    return True


def robot_id() -> str:
    return f"hosts{uuid.uuid4().hex[:6]}"


# (service, input key): each crosses from one host to another
CROSSING = (
    ("haptics", "odom"),
    ("mapper", "camera/rgbd"),
    ("device", "haptics/force"),
    ("sim", "cmd_vel"),
    ("haptics", "map/attentiveness"),
)


def _crossed(status_args, prefix):
    """The status once every CROSSING input has received messages, else None."""
    from tests.hostlayout import ame_json

    st = ame_json("status", *status_args, prefix=prefix) or {}
    robot = status_args[status_args.index("--robot") + 1]
    for svc, key in CROSSING:
        e = st.get(svc, {}).get("counters", {}).get("inputs", {}).get(f"ame/{robot}/{key}")
        if not e or e["received"] == 0:
            return None
    return st


def run_layout(profiles, status_args, prefixes=None, status_prefix=None, real=False):
    """Start camera and haptic hosts, then mapping; check every service; stop cleanly."""
    prefixes = prefixes or {}
    ups = {}
    try:
        # clients first: they keep retrying until the router (mapping host) is up
        for host in ("mapping", "camera", "haptic"):
            ups[host] = Up(profiles[host], prefixes.get(host), READY_S)
        for host, up in ups.items():
            n = len(_names(profiles[host])) + (host == "mapping")  # the router too
            try:
                wait_for(
                    lambda up=up, n=n: up.has(f"all {n} services up"),
                    READY_S,
                    period_s=0.2,
                    what=f"{host} host ready",
                )
            except TimeoutError as exc:
                raise AssertionError(f"{exc}:\n{up}") from None
        status = wait_services(status_args, expected_services(), 30, status_prefix)
        assert set(status) >= expected_services()
        if real:
            status = wait_for(
                lambda: _crossed(status_args, status_prefix),
                90,
                period_s=1.0,
                what="data across the hosts",
            )
        codes = {h: ups[h].stop() for h in ("camera", "haptic", "mapping")}
        assert codes == {h: 0 for h in HOSTS}, "\n".join(f"{h}:\n{u}" for h, u in ups.items())
        return status
    finally:
        for up in ups.values():
            if up.proc.poll() is None:
                up.kill()


def _names(profile_path) -> set[str]:
    return {s["name"] for s in read_json5(profile_path)["services"]}


def test_three_hosts_loopback_own_endpoints(tmp_path):
    ports = {h: free_port() for h in HOSTS}
    eps = {h: f"tcp/127.0.0.1:{p}" for h, p in ports.items()}
    robot = robot_id()
    real = use_real()
    profiles = make_profiles(tmp_path, robot, list(eps.values()), eps, real=real)
    status = run_layout(profiles, ["--robot", robot, "--connect", eps["haptic"]], real=real)
    # each host's services reached the router through that host's endpoint
    for host in ("camera", "haptic"):
        for name in _names(profiles[host]):
            assert status[name]["runtime"]["connect"] == [eps[host]]


def test_three_hosts_loopback_secure(tmp_path):
    secrets = tmp_path / "secrets"
    generate(secrets, ["mapping", "camera", "haptic", "tool"])
    port = free_port()
    tls = f"tls/localhost:{port}"
    robot = robot_id()
    real = use_real()
    profiles = make_profiles(
        tmp_path,
        robot,
        [f"tls/127.0.0.1:{port}"],
        {h: tls for h in HOSTS},
        secrets=secrets,
        real=real,
    )
    tool = [
        "--robot",
        robot,
        "--connect",
        tls,
        "--mode",
        "client",
        "--zenoh-config",
        str(secrets / "tool-zenoh.json5"),
    ]
    status = run_layout(profiles, tool, real=real)
    # Every service (not the router, not the launchers' own state) runs as a client.
    services = {n: st for n, st in status.items() if n not in ("router", LAUNCHER_NAME)}
    assert services and all(st["runtime"]["mode"] == "client" for st in services.values())


@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "tls"])
def test_three_hosts_in_network_namespaces(tmp_path, secure):
    reason = netns_reason()
    if reason:
        pytest.skip(reason)
    robot = robot_id()
    with NetnsLab() as lab:
        scheme = "tls" if secure else "tcp"
        connect = {
            "mapping": f"{scheme}/localhost:7447" if secure else "tcp/127.0.0.1:7447",
            "camera": f"{scheme}/{lab.router_address('camera')}:7447",
            "haptic": f"{scheme}/{lab.router_address('haptic')}:7447",
        }
        secrets = None
        status_args = ["--robot", robot, "--connect", connect["haptic"]]
        if secure:
            secrets = tmp_path / "secrets"
            generate(
                secrets,
                ["mapping", "camera", "haptic", "tool"],
                {"mapping": [lab.router_address("camera"), lab.router_address("haptic")]},
            )
            status_args += ["--mode", "client", "--zenoh-config", str(secrets / "tool-zenoh.json5")]
        real = use_real()
        profiles = make_profiles(
            tmp_path, robot, [f"{scheme}/0.0.0.0:7447"], connect, secrets=secrets, real=real
        )
        prefixes = {h: lab.prefix(h) for h in HOSTS}
        status = run_layout(
            profiles, status_args, prefixes, status_prefix=lab.prefix("haptic"), real=real
        )
        assert status["sim"]["runtime"]["connect"] == [connect["camera"]]
