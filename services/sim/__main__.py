"""``python -m services.sim``: the live simulator node (argument parsing only).

``--describe ENV`` prints an environment's geometry (working areas, obstacles) as
JSON and exits; ``--list-envs`` lists the bundled environments.
"""

from __future__ import annotations

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: headless rendering


def _extra(parser) -> None:
    parser.add_argument("--describe", metavar="ENV", help="print ENV's geometry as JSON")
    parser.add_argument("--list-envs", action="store_true", help="list bundled environments")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--list-envs" in argv or "--describe" in argv:
        import argparse

        from services.sim import envs
        from services.sim.core import SimCore

        p = argparse.ArgumentParser(prog="python -m services.sim")
        _extra(p)
        args, _ = p.parse_known_args(argv)
        if args.list_envs:
            print("\n".join(envs.list_envs()))
            return 0
        core = SimCore(args.describe)
        print(json.dumps(core.describe(), indent=1))
        return 0

    from common.runtime import run_service
    from services.sim.config import SimConfig
    from services.sim.node import SimNode

    return run_service(SimNode, SimConfig, argv, extra_args=_extra)


if __name__ == "__main__":
    sys.exit(main())
