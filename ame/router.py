"""``ame router``: a Zenoh session in router mode, for hosts without ``zenohd``.

zenoh-python 1.10 routes pub/sub, queries and liveliness between clients and
peers when opened with ``mode: "router"`` (checked on these machines, see
ZENOH-NOTES). It declares ``ame/{robot}/alive/router`` like every service.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from common.config import Section, register
from common.runtime import Service, run_service

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


@register
@dataclass
class RouterConfig(Section):
    """The router has no fields of its own (``runtime`` says where it listens)."""

    SECTION: ClassVar[str] = "router"


class RouterNode(Service):
    """Zenoh router for AME."""

    name = "router"


def _force_router(rt):
    rt.mode = "router"
    if rt.connect == ["tcp/127.0.0.1:7447"]:
        rt.connect = []
    if rt.listen == ["tcp/127.0.0.1:0"]:
        rt.listen = [DEFAULT_LISTEN]
    return rt


def main(argv=None) -> int:
    def make(cfg, rt, _args):
        return RouterNode(cfg, _force_router(rt))

    return run_service(
        RouterNode,
        RouterConfig,
        argv,
        description="Zenoh router for AME (listens on tcp/127.0.0.1:7447 "
        "unless --listen says otherwise)",
        make_node=make,
    )


if __name__ == "__main__":
    raise SystemExit(main())
