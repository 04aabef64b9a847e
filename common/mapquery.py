"""The map-query protocol: ``get`` on ``map/occupancy`` and ``map/attentiveness``.

Selector parameters (docs/contract.md): none -> the whole map; ``x0;y0;x1;y1`` -> a
window (metres); ``x;y`` -> one cell; ``format=json`` -> JSON text instead of the
message in msgpack. Malformed parameters get an error reply. :func:`answer_map_query`
turns the parameters and a map into the reply; the runtime's ``Service.map_queryable``
serves it on the key, so the mapper and the memory answer the same way. No Zenoh here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass

import numpy as np

from common.schema import ENCODING, AttentivenessMap, OccupancyGrid

JSON_ENCODING = "application/json"


class MapQueryError(ValueError):
    """A query that gets an error reply (the message is for the caller)."""


@dataclass(frozen=True)
class MapQuery:
    """A parsed map query: ``kind`` is "whole", "window" or "point"."""

    kind: str
    fmt: str = "msgpack"
    window: tuple[float, float, float, float] | None = None
    point: tuple[float, float] | None = None


_QUERY_KEYS = {"x0", "y0", "x1", "y1", "x", "y", "format"}
_MAX_ABS_COORD_M = 1e7


def parse_map_query(params: str) -> MapQuery:
    """Parse Zenoh selector parameters such as ``x0=1;y0=2;x1=3;y1=4;format=json``.

    ``ValueError`` (with a message meant for the caller) for unknown names,
    repeated names, non-numeric or non-finite values, a partial window, a point
    mixed with a window, or an inverted window. Names starting with ``_`` are
    Zenoh's own and ignored.
    """
    values = _split_params(params)
    fmt = _parse_format(values.pop("format", "msgpack"))
    nums = {name: _parse_coord(name, text) for name, text in values.items()}
    win = {"x0", "y0", "x1", "y1"} & nums.keys()
    pt = {"x", "y"} & nums.keys()
    if win and pt:
        raise ValueError("give either a window (x0,y0,x1,y1) or a point (x,y), not both")
    if win:
        return MapQuery("window", fmt, window=_parse_window(nums, win))
    if pt:
        if len(pt) != 2:
            raise ValueError("a point needs both x and y")
        return MapQuery("point", fmt, point=(nums["x"], nums["y"]))
    return MapQuery("whole", fmt)


def _split_params(params: str) -> dict[str, str]:
    """``name=value`` pairs of the selector, Zenoh's own ``_`` names left out."""
    values: dict[str, str] = {}
    for part in (params or "").split(";"):
        if not part.strip():
            continue
        name, sep, value = part.partition("=")
        name = name.strip()
        if name.startswith("_"):
            continue
        if name not in _QUERY_KEYS:
            raise ValueError(
                f"unknown parameter {name!r}; use x0,y0,x1,y1 or x,y and optionally format=json"
            )
        if name in values:
            raise ValueError(f"parameter {name!r} given twice")
        if not sep and name != "format":
            raise ValueError(f"parameter {name!r} needs a value")
        values[name] = value.strip()
    return values


def _parse_format(text: str) -> str:
    fmt = text or "msgpack"
    if fmt not in ("msgpack", "json"):
        raise ValueError(f"format must be 'json' or 'msgpack' (got {fmt!r})")
    return fmt


def _parse_coord(name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"parameter {name}={text!r} is not a number") from None
    if not math.isfinite(v) or abs(v) > _MAX_ABS_COORD_M:
        raise ValueError(
            f"parameter {name}={text!r} must be a finite coordinate within {_MAX_ABS_COORD_M:g} m"
        )
    return v


def _parse_window(nums: dict[str, float], win: set[str]) -> tuple[float, float, float, float]:
    if len(win) != 4:
        raise ValueError(
            f"a window needs x0, y0, x1 and y1 (missing {sorted({'x0', 'y0', 'x1', 'y1'} - win)})"
        )
    x0, y0, x1, y1 = nums["x0"], nums["y0"], nums["x1"], nums["y1"]
    if x1 <= x0 or y1 <= y0:
        raise ValueError(
            f"a window needs x0 < x1 and y0 < y1 (got x0={x0:g}, x1={x1:g}, y0={y0:g}, y1={y1:g})"
        )
    return x0, y0, x1, y1


def grid_to_json(
    kind: str, stamp: float | None, seq: int, resolution_m: float, origin, data, **extra
) -> str:
    """A map reply as JSON text (for ``format=json``, e.g. zenoh-cli).

    ``stamp`` None (nothing mapped yet) is JSON null.
    """
    body = {
        "type": kind,
        "stamp": stamp,
        "seq": seq,
        "resolution_m": resolution_m,
        "origin": [float(origin[0]), float(origin[1])],
        "width": int(data.shape[1]),
        "height": int(data.shape[0]),
        "layout": "rows along y, columns along x",
        **extra,
        "data": _json_rows(data),
    }
    return json.dumps(body)


def _json_rows(data: np.ndarray) -> list:
    if data.dtype.kind == "f":  # 6 decimals: short text, far below any use of the value
        return np.round(data.astype(np.float64), 6).tolist()
    return data.tolist()


Bounds = tuple[int, int, int, int]


def answer_map_query(
    params: str,
    cls: type[OccupancyGrid] | type[AttentivenessMap],
    resolution_m: float,
    max_cells: int,
    bounds: Callable[[MapQuery], Bounds],
    render: Callable[[int, int, int, int], tuple[np.ndarray, float | None]],
    lock: AbstractContextManager | None = None,
) -> tuple[bytes | str, str]:
    """The reply to a map query: ``(payload, encoding)``, or :class:`MapQueryError`.

    ``bounds(q)`` gives the cells ``[i0,i1) x [j0,j1)`` a query asks for, ``render`` their
    data and the map's stamp (None: nothing mapped yet; 0.0 in msgpack, null in JSON).
    A reply of more than ``max_cells`` cells is refused. ``lock`` (the map's) is held
    around ``bounds`` and ``render`` only, not while the reply is encoded. The msgpack
    reply is the key's message with seq 0.
    """
    try:
        q = parse_map_query(params)
    except ValueError as exc:
        raise MapQueryError(f"bad parameters: {exc}") from None
    with lock if lock is not None else nullcontext():
        i0, j0, i1, j1 = bounds(q)
        n = (i1 - i0) * (j1 - j0)
        if n > max_cells:
            raise MapQueryError(
                f"the reply would hold {n} cells, more than max_query_cells "
                f"{max_cells}; ask for a window x0,y0,x1,y1"
            )
        data, stamp = render(i0, j0, i1, j1)
    origin = (i0 * resolution_m, j0 * resolution_m)
    if q.fmt == "json":
        extra = {"value": data[0, 0].item()} if q.kind == "point" else {}
        return grid_to_json(
            cls.__name__, stamp, 0, resolution_m, origin, data, **extra
        ), JSON_ENCODING
    msg = cls(
        stamp=0.0 if stamp is None else stamp,
        seq=0,
        resolution_m=resolution_m,
        origin=origin,
        data=data,
    )
    return msg.encode(), ENCODING
