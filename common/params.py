"""Parameters declared once: each field of a parameter dataclass carries its limits.

A core's parameter dataclass derives from :class:`Params` and declares each field
with :func:`param`, the limits beside the default, the way ``common/schema.py``
declares ``Num(lo, hi)`` for message fields::

    @dataclass(frozen=True)
    class MemoryParams(Params):
        SECTION: ClassVar[str] = "memory"
        decay_rate: float = param(0.04, Num(0.0, 1.0))     # D, per step_s
        step_s: float = param(0.1, POSITIVE)

Construction checks every limit (a ``float`` field declared without one must still be
finite: no NaN or inf) and then each class's own :meth:`Params.validate`
(the checks that involve several fields), and raises ``ValueError`` whose text starts with the
dotted field name, e.g. ``memory.decay_rate: must be in [0.0, 1.0] (got 1.5)``.
The service's config section in ``common/config.py`` *is* this dataclass (it
derives from it and adds the node's own fields), so a parameter has one name,
one default and one check from the config file to the equation.

Pure Python: cores import this module; it imports nothing of the middleware.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

# The haptic modes (the paper's three systems): the haptics core's mode field, the wire's
# mode messages and the study all take them from here.
HAPTIC_MODES: tuple[str, ...] = ("amgpf", "gpf", "lh")


class ConfigError(ValueError):
    """A value the user gave (a config file, a profile, a flag) is wrong; the text says
    which value and why. Command lines print it as one line and exit with code 2."""


def finite_number(value: Any) -> bool:
    """A real, finite int or float (bool is not a number here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class Limit:
    """What a field's value must be; :meth:`why` says what is wrong, or None."""

    def why(self, value: Any) -> str | None:  # pragma: no cover - overridden
        raise NotImplementedError


@dataclass(frozen=True)
class Num(Limit):
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``); ints allowed."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    integer: bool = False

    def why(self, value: Any) -> str | None:
        if self.integer and (isinstance(value, bool) or not isinstance(value, int)):
            return "must be an integer"
        if (
            finite_number(value)
            and (self.lo < value if self.lo_open else self.lo <= value)
            and value <= self.hi
        ):
            return None
        if self.lo == -math.inf and self.hi == math.inf:
            return "must be a finite number"
        if self.lo == 0 and self.hi == math.inf:
            return (
                "must be a finite " + ("positive" if self.lo_open else "non-negative") + " number"
            )
        lo, hi = _fmt(self.lo), _fmt(self.hi)
        if self.hi == math.inf:
            return f"must be a finite number {'>' if self.lo_open else '>='} {lo}"
        return f"must be in {'(' if self.lo_open else '['}{lo}, {hi}]"


def _fmt(x: float) -> str:
    """1.0 -> '1', 0.002 -> '0.002', 16000000 -> '16000000'."""
    return str(int(x)) if math.isfinite(x) and float(x).is_integer() else repr(x)


def Int(lo: float = -math.inf, hi: float = math.inf) -> Num:  # noqa: N802 - a limit, like Num
    """An integer in ``[lo, hi]``."""
    return Num(lo, hi, integer=True)


@dataclass(frozen=True)
class OneOf(Limit):
    """One of a fixed set of values."""

    choices: tuple

    def why(self, value: Any) -> str | None:
        return None if value in self.choices else f"must be one of {list(self.choices)}"


POSITIVE = Num(0.0, lo_open=True)
NON_NEGATIVE = Num(0.0)
UNIT = Num(0.0, 1.0)
FINITE = Num()  # what a float field without a limit of its own must still be


def param(
    default: Any = dataclasses.MISSING,
    limit: Limit | None = None,
    *,
    factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with its limit in the metadata (checked by :class:`Params`)."""
    meta = {"limit": limit} if limit is not None else {}
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


class Params:
    """Base of parameter dataclasses: limits per field, then :meth:`validate`.

    ``SECTION`` names the config section; error messages start with
    ``SECTION.field``. A subclass that adds fields (a service's config section)
    keeps every check of its bases.
    """

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        self.check_limits()
        # every class's own cross-field checks, bases first (no super() chain to forget)
        for cls in reversed(type(self).__mro__):
            own = cls.__dict__.get("validate")
            if own is not None:
                own(self)

    def check_limits(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            limit = f.metadata.get("limit")
            if limit is None and f.type in (float, "float"):
                limit = FINITE  # no NaN or inf slips in where a field declares no range
            if limit is None:
                continue
            value = getattr(self, f.name)
            why = limit.why(value)
            if why is not None:
                self.fail(f.name, why)

    def validate(self) -> None:
        """Checks that involve several fields of this class. Each class in the hierarchy
        has its own ``validate`` run at construction; do not call ``super().validate()``."""

    def fail(self, name: str, why: str, value: Any = dataclasses.MISSING) -> None:
        """Raise the ``SECTION.name: why (got value)`` error."""
        got = getattr(self, name) if value is dataclasses.MISSING else value
        prefix = f"{self.SECTION}." if self.SECTION else ""
        raise ValueError(f"{prefix}{name}: {why} (got {got!r})")

    def require(self, ok: bool, name: str, why: str) -> None:
        """``fail(name, why)`` unless ``ok``."""
        if not ok:
            self.fail(name, why)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


def check_sum_to_one(p: Params, names: Sequence[str] = ("k_m", "k_d")) -> None:
    """The fusion weights: each >= 0 (their limits) and summing to 1."""
    a, b = (getattr(p, n) for n in names)
    if abs(a + b - 1.0) > 1e-9:
        raise ValueError(
            f"{p.SECTION}.{names[0]}: {names[0]} + {names[1]} must be 1 (got {a} + {b})"
        )
