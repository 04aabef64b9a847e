"""``ame config``: the config sections, found through ``common.config``'s registry.

``common/config.py`` holds the registry (:data:`common.config.SECTIONS`) and imports no
service; each ``services/<x>/config.py`` registers its section when it is imported.
:data:`SERVICE_CONFIGS` below is the one list of those modules, kept here in the
application layer: a section is looked up by its name and only its own module is
imported (the simulator's loads MuJoCo; nothing else needs to).

::

    ame config                               # every section and where it is declared
    ame config memory                        # its fields, defaults as JSON
    ame config memory -c deploy/config/memory.json5 --set decay_rate=0.1
    ame config --check deploy/config/*.json5 # every section of each file, validated
    ame config --profile robot-ros2          # each config file an `ame up` profile names
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from ame.launcher import load_profile, resolve_profile_path
from common import config as C
from common.args import field_overrides

# section name -> the module that declares (and registers) it
SERVICE_CONFIGS: dict[str, str] = {
    "camera": "services.camera.config",
    "console": "services.console.config",
    "device": "services.device.config",
    "eyetracker": "services.eyetracker.config",
    "foxglove": "services.foxglove.config",
    "haptics": "services.haptics.config",
    "mapper": "services.mapper.config",
    "memory": "services.memory.config",
    "ros2": "services.ros2.config",
    "router": "ame.router",
    "saliency": "services.saliency.config",
    "sim": "services.sim.config",
}
FILE_KEYS = ("robot", "zenoh")  # top-level keys of a config file that are not sections


def section(name: str) -> type[C.Section]:
    """The section class called ``name``, importing only the module that declares it."""
    if name not in C.SECTIONS and name in SERVICE_CONFIGS:
        importlib.import_module(SERVICE_CONFIGS[name])
    return C.section(name)


def all_sections() -> dict[str, type[C.Section]]:
    """Every section, each module imported (this loads MuJoCo, for the simulator's)."""
    for module in SERVICE_CONFIGS.values():
        importlib.import_module(module)
    return dict(sorted(C.SECTIONS.items()))


def check_file(path: str | Path) -> list[str]:
    """The errors of every section in one config file (empty: it loads)."""
    try:
        data = C.read_json5(path)
    except ValueError as exc:
        return [str(exc)]
    errors = []
    for name, values in data.items():
        if name in FILE_KEYS:
            continue
        try:
            C.build_section(section(name), values)
        except ValueError as exc:
            errors.append(f"{path}: {exc}")
    return errors


def profile_config_files(profile: str) -> list[str]:
    """The ``--config`` files of the services an ``ame up`` profile starts."""
    files = []
    for spec in load_profile(resolve_profile_path(profile)).services:
        cmd = spec.command
        files += [cmd[k + 1] for k, arg in enumerate(cmd[:-1]) if arg == "--config"]
    return files


def _describe(name: str, cls: type[C.Section]) -> str:
    doc = (cls.__doc__ or "").strip().splitlines()
    return f"{name:<11} {cls.__module__:<28} {doc[0] if doc else ''}"


def _check(files: list[str]) -> int:
    errors = [e for f in files for e in check_file(f)]
    for e in errors:
        print(f"ame config: {e}", file=sys.stderr)
    if not errors:
        print(f"ame config: {len(files)} file(s) load: {', '.join(files)}")
    return 1 if errors else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="ame config", description=__doc__.split("\n\n")[0])
    p.add_argument("section", nargs="?", help="a section's name: print its effective fields")
    p.add_argument("--config", "-c", help="with SECTION: the json5 file to read it from")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=JSON")
    p.add_argument("--check", nargs="+", metavar="FILE", help="validate these config files")
    p.add_argument("--profile", help="validate the config files of this `ame up` profile")
    args = p.parse_args(argv)
    try:
        if args.check or args.profile:
            files = list(args.check or [])
            return _check(files + (profile_config_files(args.profile) if args.profile else []))
        if not args.section:
            for name, cls in all_sections().items():
                print(_describe(name, cls))
            return 0
        try:
            over = field_overrides(args.set)
        except ValueError as exc:
            p.error(str(exc))
        cfg, _rt = C.load_service_config(section(args.section), args.config, over)
    except ValueError as exc:
        print(f"ame config: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({args.section: cfg.to_dict()}, indent=2, default=str))
    return 0
