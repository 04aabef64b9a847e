"""Shared fixtures: a real Zenoh router on a free loopback port, and sessions joined to it."""

from __future__ import annotations

import os

import pytest
import zenoh

from tests.kit import client_config, free_port, router_config, wait_for  # noqa: F401

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def zenoh_router():
    """A router session on tcp/127.0.0.1:<free port>; yields the endpoint string."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config(endpoint))
    try:
        yield endpoint
    finally:
        router.close()


@pytest.fixture
def zsession(zenoh_router):
    """A factory of client sessions joined to the test router, closed at teardown."""
    opened = []

    def make(mode: str = "client") -> zenoh.Session:
        s = zenoh.open(client_config(zenoh_router, mode))
        opened.append(s)
        return s

    yield make
    for s in reversed(opened):
        s.close()
