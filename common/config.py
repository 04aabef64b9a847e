"""Config files: the section base class, the registry of sections, the loader.

Each service declares its own section in ``services/<x>/config.py``: a dataclass
with defaults (the paper's values where it gives them) and the limits of each
field declared on the field (:mod:`common.params`). A service with a pure core
*is* its core's parameter dataclass plus the node's own fields
(``MemoryConfig(MemoryParams, Section)``), so a parameter has one name, one
default and one check from the file to the core. The section registers itself
here (:func:`register`, :data:`SECTIONS`); this module imports no service, so
reading a config file loads no MuJoCo. Here live only the sections that belong to
no service: :class:`RuntimeConfig` and :class:`EmptyConfig`.

A config file is json5 with three kinds of top-level keys:

``robot``
    the robot id every key is built from (default ``satyrr``);
``zenoh``
    a raw Zenoh configuration object, merged under the command-line flags;
``<section>``
    the service's own parameters, named by the dataclass's ``SECTION``.

Unknown keys anywhere are errors: a typo must not silently fall back to a
default. Every error the loader raises is a :class:`ConfigError` (a ``ValueError``)
whose text starts with the dotted field name, e.g. ``memory.decay_rate: must be in
[0, 1] (got 1.5)``, or, for a file that cannot be read as json5 at all (missing,
binary, malformed, nested too deeply), names the file.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import json5

from common.params import ConfigError, OneOf, Params, finite_number, param

# --------------------------------------------------------------------------- checks


def check_range(section: str, name: str, value, lo: float, hi: float) -> None:
    """For a limit that only applies in some cases (fixed limits go on the field)."""
    if not finite_number(value) or not lo <= value <= hi:
        raise ValueError(f"{section}.{name}: must be in [{lo}, {hi}] (got {value!r})")


def check_choice(section: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{section}.{name}: must be one of {list(choices)} (got {value!r})")


class Section(Params):
    """Base of config dataclasses: ``SECTION`` names it; the limits declared on its
    fields (:func:`common.params.param`) and ``validate`` check it at construction.

    A service with a pure core derives its section from the core's parameter
    dataclass, so each parameter is declared once, in the core.
    """


_S = TypeVar("_S", bound=Section)

# --------------------------------------------------------------------------- registry

SECTIONS: dict[str, type[Section]] = {}
"""Every section a config file may hold, by its ``SECTION`` name. A service's
``services/<x>/config.py`` adds its own with :func:`register` when imported; ``common``
imports none of them (``ame/sections.py`` names the modules the CLI loads)."""


def register(cls: type[_S]) -> type[_S]:
    """Class decorator: ``cls`` is the section ``cls.SECTION`` of config files.

    A second class claiming a name that another class holds is an error; the same
    class registered again (a module imported under a second name) replaces it.
    """
    name = getattr(cls, "SECTION", "")
    if not name or not isinstance(name, str):
        raise ValueError(f"{cls.__qualname__}: a section needs a SECTION name")
    old = SECTIONS.get(name)
    if old is not None and old.__qualname__ != cls.__qualname__:
        raise ValueError(
            f"config section {name!r}: {cls.__module__}.{cls.__qualname__} and "
            f"{old.__module__}.{old.__qualname__} both claim it"
        )
    SECTIONS[name] = cls
    return cls


def section(name: str) -> type[Section]:
    """The registered section class called ``name``; ``ValueError`` naming the known ones."""
    try:
        return SECTIONS[name]
    except KeyError:
        raise ValueError(
            f"{name}: unknown config section (registered: {sorted(SECTIONS)})"
        ) from None


# --------------------------------------------------------------------------- runtime


@register
@dataclass
class RuntimeConfig(Section):
    """How a service joins the Zenoh network. Flags override the file."""

    SECTION: ClassVar[str] = "runtime"
    robot: str = "satyrr"
    mode: str = param("peer", OneOf(("peer", "client", "router")))
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    zenoh: dict = field(default_factory=dict)
    log_level: str = "INFO"

    def validate(self):
        # imported here: the pure layers (cores, the lockstep study) import this module,
        # and common.keys is the transport's key registry
        from common.keys import check_robot_id

        check_robot_id(self.robot)
        check_choice(
            "runtime", "log_level", self.log_level.upper(), ("DEBUG", "INFO", "WARNING", "ERROR")
        )
        for name in ("connect", "listen"):
            eps = getattr(self, name)
            if not isinstance(eps, list) or not all(isinstance(e, str) and "/" in e for e in eps):
                raise ValueError(
                    f"runtime.{name}: must be a list of endpoints like "
                    f"'tcp/127.0.0.1:7447' (got {eps!r})"
                )


# --------------------------------------------------------------------------- tools


@dataclass
class EmptyConfig(Section):
    """For services without parameters of their own (tools, tests)."""

    SECTION: ClassVar[str] = "service"


# --------------------------------------------------------------------------- loading


def _is_bool(value) -> bool:
    return isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_str(value) -> bool:
    return isinstance(value, str)


# annotation -> (accepts the value, what the error says it must be, conversion)
_SCALARS: dict[type, tuple[Callable[[Any], bool], str, Callable[[Any], Any]]] = {
    bool: (_is_bool, "must be true or false", lambda v: v),
    int: (_is_int, "must be an integer", lambda v: v),
    float: (_is_number, "must be a number", float),
    str: (_is_str, "must be a string", lambda v: v),
}


def _coerce_list(section: str, name: str, tp, value) -> list:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{section}.{name}: must be a list (got {_short(value)})")
    (item_tp,) = typing.get_args(tp) or (Any,)
    if item_tp is Any:
        return list(value)
    return [_coerce(section, f"{name}[{k}]", item_tp, v) for k, v in enumerate(value)]


def _coerce(section: str, name: str, tp, value):
    """Check ``value`` against the annotation ``tp`` (a small, strict subset of typing)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(section, name, args[0], value)
    if dataclasses.is_dataclass(tp):
        return build_section(tp, value, prefix=f"{section}.{name}")
    if tp in _SCALARS:
        accepts, must, convert = _SCALARS[tp]
        if not accepts(value):
            raise ConfigError(f"{section}.{name}: {must} (got {_short(value)})")
        return convert(value)
    if origin is list:
        return _coerce_list(section, name, tp, value)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{section}.{name}: must be an object (got {_short(value)})")
        return dict(value)
    return value


def build_section(cls, values: dict | None, prefix: str | None = None):
    """A validated ``cls`` from a plain dict; unknown keys are errors."""
    section = prefix or cls.SECTION
    if not isinstance(values, (dict, type(None))):
        raise ConfigError(f"{section}: must be an object (got {_short(values)})")
    values = dict(values or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{section}.{unknown[0]}: unknown field (known: {sorted(names)})")
    kwargs = {k: _coerce(section, k, hints[k], v) for k, v in values.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:  # a field's limit or a cross-field check: it names the field
        raise ConfigError(str(exc)) from None
    except TypeError as exc:
        raise ConfigError(f"{section}: {exc}") from None


def _short(value, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a value may be a whole file's worth)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_json5(path: str | Path) -> dict:
    """A json5 file holding an object. Every way it can fail is a :class:`ConfigError`
    naming the file: unreadable, not UTF-8 text, not json5, nested too deeply."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config: cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config: {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
            f"a config file is json5"
        ) from None
    try:
        data = json5.loads(text)
    except RecursionError:
        raise ConfigError(f"config: {path} is nested too deeply to read") from None
    except ValueError as exc:
        raise ConfigError(f"config: {path} is not valid json5: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config: {path} must hold an object at the top level")
    return data


def _file_section(data: dict, key: str, path) -> dict:
    """A top-level section of a config file: an object, or absent."""
    value = data.get(key)
    if value is not None and not isinstance(value, dict):
        raise ConfigError(f"{key}: must be an object (got {_short(value)}) in {path}")
    return dict(value or {})


def load_service_config(
    cls,
    path: str | Path | None = None,
    overrides: dict | None = None,
    runtime_overrides: dict | None = None,
):
    """Read a service config file; returns ``(service_cfg, runtime_cfg)``.

    ``overrides`` replace fields of the service section, ``runtime_overrides``
    fields of :class:`RuntimeConfig` (the command-line flags).
    """
    data = read_json5(path) if path else {}
    allowed = {"robot", "zenoh", "runtime", cls.SECTION}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"{unknown[0]}: unknown top-level key in {path} (allowed: {sorted(allowed)})"
        )
    section = _file_section(data, cls.SECTION, path)
    section.update(overrides or {})
    service_cfg = build_section(cls, section)

    runtime = _file_section(data, "runtime", path)
    if "robot" in data:
        runtime["robot"] = data["robot"]
    if "zenoh" in data:
        runtime["zenoh"] = _file_section(data, "zenoh", path)
    runtime.update({k: v for k, v in (runtime_overrides or {}).items() if v is not None})
    return service_cfg, build_section(RuntimeConfig, runtime)
