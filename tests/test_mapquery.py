"""common.mapquery.answer_map_query on a tiny hand-made map (no Zenoh)."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from common.mapquery import JSON_ENCODING, MapQueryError, answer_map_query
from common.schema import ENCODING, AttentivenessMap, OccupancyGrid

DATA = np.arange(12, dtype=np.float32).reshape(3, 4) / 20.0  # rows along y, 4 x 3 cells


def bounds(q):
    if q.kind == "whole":
        return 0, 0, 4, 3
    if q.kind == "point":
        return int(q.point[0]), int(q.point[1]), int(q.point[0]) + 1, int(q.point[1]) + 1
    x0, y0, x1, y1 = (int(v) for v in q.window)
    return x0, y0, x1, y1


def render_at(stamp):
    return lambda i0, j0, i1, j1: (DATA[j0:j1, i0:i1], stamp)


def ask(params, stamp=2.5, cls=AttentivenessMap, max_cells=100, lock=None):
    return answer_map_query(params, cls, 1.0, max_cells, bounds, render_at(stamp), lock)


def test_whole_map_as_the_message_with_seq_0():
    payload, enc = ask("", lock=threading.Lock())
    msg = AttentivenessMap.decode(payload)
    assert enc == ENCODING and msg.seq == 0 and msg.stamp == 2.5 and msg.origin == (0.0, 0.0)
    np.testing.assert_array_equal(msg.data, DATA)


def test_point_as_json_and_no_stamp_yet():
    text, enc = ask("x=2;y=1;format=json", stamp=None)
    body = json.loads(text)
    assert enc == JSON_ENCODING and body["type"] == "AttentivenessMap"
    assert body["stamp"] is None and body["value"] == pytest.approx(float(DATA[1, 2]))
    assert body["origin"] == [2.0, 1.0] and body["width"] == body["height"] == 1
    payload, _ = ask("x=2;y=1", stamp=None)
    assert AttentivenessMap.decode(payload).stamp == 0.0  # msgpack: 0.0 before any


def test_occupancy_point_value_is_an_int():
    occ = np.full((3, 4), 100, np.int8)
    text, _ = answer_map_query(
        "x=0;y=0;format=json", OccupancyGrid, 1.0, 10, bounds, lambda *_b: (occ[:1, :1], 1.0)
    )
    value = json.loads(text)["value"]
    assert value == 100 and isinstance(value, int)


@pytest.mark.parametrize(
    "params, match",
    [
        ("x0=1;y0=1", "bad parameters: a window needs"),
        ("nope=1", "bad parameters: unknown parameter"),
        ("x=1;y=nan", "bad parameters"),
    ],
)
def test_malformed_queries_are_errors(params, match):
    with pytest.raises(MapQueryError, match=match):
        ask(params)


def test_too_many_cells_is_an_error_naming_the_limit():
    with pytest.raises(MapQueryError, match="12 cells, more than max_query_cells 11"):
        ask("", max_cells=11)
