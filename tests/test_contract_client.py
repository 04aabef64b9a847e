"""A client written from docs/contract.md alone (zenoh + msgpack, no numpy, nothing
from this repository) decodes every payload type and publishes one a service accepts."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import numpy as np

from common.config import EmptyConfig
from common.keys import Keys
from common.runtime import Service
from common.schema import VelocityCommand
from tests.kit import start_service_thread, wait_for
from tests.test_schema import samples

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / "examples" / "contract_client.py"


def load_client():
    spec = importlib.util.spec_from_file_location("contract_client", CLIENT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_client_imports_only_zenoh_and_msgpack_and_stdlib():
    tree = ast.parse(CLIENT.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module.split(".")[0])
    assert names <= {"argparse", "json", "struct", "sys", "time", "zenoh", "msgpack"}, names


def test_client_decodes_every_payload_over_zenoh(zsession):
    client = load_client()
    pub, sub = zsession(), zsession()
    got = {}
    s = sub.declare_subscriber(
        "ame/satyrr/test/**", lambda smp: got.setdefault(str(smp.key_expr), smp.payload.to_bytes())
    )
    msgs = samples()
    for k, m in enumerate(msgs):
        key = f"ame/satyrr/test/{k}"
        wait_for(
            lambda key=key, m=m: pub.put(key, m.encode()) or key in got,
            timeout_s=5,
            what=f"{type(m).__name__} delivered",
        )
    s.undeclare()
    for k, m in enumerate(msgs):
        d = client.decode(got[f"ame/satyrr/test/{k}"], type(m).__name__)
        assert d["seq"] == m.seq and d["stamp"] == m.stamp
        for name, value in vars(m).items():
            if isinstance(value, np.ndarray):
                dtype, shape, flat = d[name]
                assert shape == list(value.shape)
                np.testing.assert_allclose(np.array(flat, dtype=value.dtype).reshape(shape), value)


class CmdSink(Service):
    name = "sink"

    def setup(self):
        self.got = []
        self.subscribe(self.keys.cmd_vel, VelocityCommand, lambda m, _s: self.got.append(m))


def test_service_accepts_what_the_client_publishes(zenoh_router, zsession):
    client = load_client()
    h = start_service_thread(CmdSink, EmptyConfig(), zenoh_router)
    try:
        s = zsession()
        key = Keys().cmd_vel

        def sent_and_accepted():
            s.put(key, client.velocity_command(1, 0.25, -0.1))
            return h.node.got

        got = wait_for(sent_and_accepted, timeout_s=5, what="accepted command")
        assert got[0].linear == 0.25 and got[0].angular == -0.1
        assert h.node.counters.snapshot()["inputs"][key]["decode_errors"] == 0
    finally:
        h.stop()
