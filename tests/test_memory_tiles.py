"""The sparse tile grid both maps live on, and the map-query parameter parser."""

from __future__ import annotations

import numpy as np
import pytest

from common.mapquery import parse_map_query
from common.tilegrid import TileGrid, window_to_cells


def grid():
    return TileGrid({"v": (np.float32, 0.0)}, tile_shift=2)  # 4 x 4 cell tiles


def test_lookup_creates_tiles_for_any_sign_and_reads_back():
    g = grid()
    i = np.array([0, 3, 4, -1, -5, 1000])
    j = np.array([0, 3, -4, -1, 7, -1000])
    flat = g.lookup(i, j, create=True)
    assert len(set(flat.tolist())) == 6
    assert g.n_tiles == 5  # (0,0) holds the first two cells
    g.flat("v")[flat] = np.arange(6)
    assert g.flat("v")[g.lookup(i, j, create=False)] == pytest.approx(np.arange(6))
    assert (g.lookup(np.array([50]), np.array([50]), create=False) == -1).all()


def test_dense_window_layout_rows_along_y():
    g = grid()
    flat = g.lookup(np.array([-3, 5]), np.array([2, -6]), create=True)
    g.flat("v")[flat] = [1.0, 2.0]
    d = g.dense(-4, -7, 7, 4, 0.0, np.float32, lambda tids: g.pool("v")[tids])
    assert d.shape == (11, 11)
    assert d[2 - (-7), -3 - (-4)] == 1.0 and d[-6 - (-7), 5 - (-4)] == 2.0
    assert d.sum() == 3.0


def test_directory_grows_and_keeps_content():
    g = grid()
    cells = []
    for k in range(200):
        i, j = (k * 37) % 500 - 250, (k * 91) % 300 - 150
        idx = g.lookup(np.array([i]), np.array([j]), create=True)  # may grow the pools
        g.flat("v")[idx] = k + 1
        cells.append((i, j, k + 1))
    for i, j, v in cells:
        assert g.flat("v")[g.lookup(np.array([i]), np.array([j]), create=False)][0] == v


def test_export_load_round_trip_and_validation():
    g = grid()
    flat = g.lookup(np.array([1, 100]), np.array([1, -100]), create=True)
    g.flat("v")[flat] = [0.5, 0.25]
    state = g.export()
    h = grid()
    h.load(state["tile_keys"], {"v": state["field_v"]})
    assert h.flat("v")[h.lookup(np.array([1, 100]), np.array([1, -100]), False)] == pytest.approx(
        [0.5, 0.25]
    )
    with pytest.raises(ValueError, match="shape"):
        h.load(state["tile_keys"], {"v": state["field_v"][:1]})
    with pytest.raises(ValueError, match="duplicate"):
        h.load(np.zeros((2, 2), np.int64), {"v": np.zeros((2, 4, 4), np.float32)})


def test_window_to_cells():
    assert window_to_cells(0.0, 0.0, 1.0, 1.0, 0.5) == (0, 0, 2, 2)
    assert window_to_cells(-0.1, 0.26, 0.1, 0.74, 0.5) == (-1, 0, 1, 2)
    assert window_to_cells(0.3, 0.3, 0.3, 0.3, 0.5) == (0, 0, 1, 1)
    with pytest.raises(ValueError):
        window_to_cells(1.0, 0.0, 0.0, 1.0, 0.5)


@pytest.mark.parametrize(
    "text,kind",
    [
        ("", "whole"),
        ("format=json", "whole"),
        ("x=1;y=-2", "point"),
        ("x0=0;y0=0;x1=1.5;y1=2", "window"),
        ("_time=[now(-1s)..];x=0;y=0", "point"),
    ],
)
def test_query_parameters_accepted(text, kind):
    assert parse_map_query(text).kind == kind


def test_query_parameter_values():
    q = parse_map_query("x0=-1;y0=-2;x1=3;y1=4;format=json")
    assert q.window == (-1.0, -2.0, 3.0, 4.0) and q.fmt == "json"


@pytest.mark.parametrize(
    "text,match",
    [
        ("x=1", "both x and y"),
        ("x0=1;y0=1;x1=2", "missing"),
        ("x0=2;y0=0;x1=1;y1=1", "x0 < x1"),
        ("x=one;y=2", "not a number"),
        ("x=nan;y=0", "finite"),
        ("x=1e300;y=0", "finite"),
        ("x=1;y=1;x0=0;y0=0;x1=1;y1=1", "not both"),
        ("z=1", "unknown"),
        ("x=1;x=2;y=0", "twice"),
        ("format=xml", "format"),
        ("x;y=1", "needs a value"),
    ],
)
def test_malformed_query_parameters_have_clear_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse_map_query(text)
