"""bench/report.py: the benchmarks' table printer writes what it prints as JSON, and two
reports compare row by row."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from bench import report
from bench.report import Column, Report, Value


def test_a_report_prints_its_table_and_writes_it_with_units_and_the_machine(tmp_path):
    out = io.StringIO()
    rep = Report("bench_demo", {"frames": 40}, out=out)
    t = rep.table("per frame", ["variant", Column("median", "ms", ".2f"), ("n", "", "d")])
    t.row("core", np.float64(4.2149), np.int64(40))
    t.row("naive", float("nan"), 8)
    t2 = rep.table("arrays", ["what", "values"])
    t2.row("xy", np.array([1.5, np.inf]))
    rep.note("core vs naive: 3.1x")
    path = rep.save(tmp_path)

    text = out.getvalue()
    lines = text.splitlines()
    assert lines[:4] == [
        "| variant | median ms | n |",
        "|---------|----------:|--:|",
        "| core    |      4.21 | 40 |",  # in the column's format
        "| naive   |         - | 8 |",
    ]
    assert "core vs naive: 3.1x" in text and f"report: {path}" in text
    assert path.parent == tmp_path
    assert path.name.startswith("bench_demo-") and path.name.endswith("Z.json")

    data = json.loads(path.read_text())
    assert data["schema"] == "ame.bench/v1" and data["bench"] == "bench_demo"
    assert data["args"] == {"frames": 40}
    assert data["tables"][1:] == [
        {
            "title": "arrays",
            "columns": [{"name": "what", "unit": ""}, {"name": "values", "unit": ""}],
            "rows": [["xy", [1.5, None]]],
        }
    ]
    assert data["tables"][:1] == [
        {
            "title": "per frame",
            "columns": [
                {"name": "variant", "unit": ""},
                {"name": "median", "unit": "ms"},
                {"name": "n", "unit": ""},
            ],
            "rows": [["core", 4.2149, 40], ["naive", None, 8]],
        }
    ]  # raw values; NaN as null
    assert data["notes"] == ["core vs naive: 3.1x"]
    m = data["machine"]
    for key in (
        "cpu_count",
        "load_average",
        "load_average_start",
        "python",
        "numpy",
        "mujoco",
        "git_commit",
        "git_dirty",
    ):
        assert key in m, key
    assert m["cpu_count"] >= 1 and len(m["load_average"]) == 3
    assert m["numpy"] == np.__version__
    assert data["created_utc"].endswith("Z")


def test_a_value_keeps_its_number_and_prints_in_its_own_format(tmp_path):
    out = io.StringIO()
    rep = Report("bench_demo", out=out)
    t = rep.table("metrics", ["metric", "first", "change"])
    t.row("RSS", Value(101.25, ".1f"), Value(12.34, "+.1f", " %"))
    t.row("tiles", Value(7, "d"), Value(None))
    assert "| RSS    | 101.2 | +12.3 % |" in out.getvalue().splitlines()
    assert "| tiles  | 7     | -      |" in out.getvalue().splitlines()
    assert f"{Value(3.14159, '.2f'):>6}" == "  3.14"
    data = json.loads(rep.save(tmp_path).read_text())
    assert data["tables"][0]["rows"] == [["RSS", 101.25, 12.34], ["tiles", 7, None]]


def test_two_saves_in_one_second_do_not_overwrite_each_other(tmp_path):
    rep = Report("bench_demo", out=io.StringIO())
    rep.table("t", [Column("x", "s", ".1f")]).row(1.0)
    a, b = rep.save(tmp_path), rep.save(tmp_path)
    assert a != b and a.exists() and b.exists()


def test_a_row_of_the_wrong_length_is_refused():
    t = Report("bench_demo", out=io.StringIO()).table("t", ["a", "b"])
    with pytest.raises(ValueError, match="1 values for 2 columns"):
        t.row("only one")


def test_compare_matches_rows_by_their_text_cells(tmp_path, capsys):
    paths = []
    for med, extra in ((4.0, "gone"), (5.0, "new")):
        rep = Report("bench_demo", out=io.StringIO())
        t = rep.table("per frame", ["variant", Column("median", "ms", ".2f")])
        t.row("core", med)
        t.row(extra, 1.0)
        paths.append(rep.save(tmp_path / extra))
    old, new = (json.loads(p.read_text()) for p in paths)
    assert report.compare(old, new) == [("per frame", "core", "median", "ms", 4.0, 5.0, 25.0)]

    assert report.main(["compare", str(paths[0]), str(paths[1])]) == 0
    printed = capsys.readouterr().out
    assert "| per frame | core | median ms | 4 | 5 | +25.0 % |" in printed
