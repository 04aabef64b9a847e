"""The benchmarks' table printer: prints a markdown table and keeps it as JSON.

A benchmark makes one :class:`Report`, prints each table through it and saves it at the end::

    rep = Report("bench_mapper")
    t = rep.table("per frame, 640x480", ["variant", Column("median", "ms", ".2f")])
    t.row("core", 4.21)                       # printed at once, kept with its raw value
    rep.save()                                # reports/bench/bench_mapper-<UTC time>.json

The JSON holds every table (columns with their units, rows with unformatted values), the
notes, the command line and the machine (CPU count, load average at the start and the end,
Python/numpy/MuJoCo/OpenCV/Zenoh versions, git commit). ``reports/bench/README.md`` says
which reports are committed and how to compare two of them::

    python -m bench.report compare OLD.json NEW.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = "ame.bench/v1"
# distributions whose version goes into every report (a missing one is recorded as null)
VERSIONS = {
    "numpy": "numpy",
    "mujoco": "mujoco",
    "opencv": "opencv-python-headless",
    "zenoh": "eclipse-zenoh",
}


@dataclass(frozen=True)
class Column:
    """One column: its name, its unit ("" for none), the format of its numbers (a column
    with a format is right-aligned) and the least width it is printed in."""

    name: str
    unit: str = ""
    fmt: str = ""
    width: int = 0

    @property
    def header(self) -> str:
        return f"{self.name} {self.unit}" if self.unit else self.name


@dataclass(frozen=True)
class Value:
    """A number printed in its own format (a table whose rows are different metrics): the
    table shows ``format(value, fmt) + suffix``, the JSON keeps ``value``."""

    value: float | int | None
    fmt: str = ""
    suffix: str = ""

    def __str__(self) -> str:
        return "-" if self.value is None else format(self.value, self.fmt) + self.suffix

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


def _column(spec: Column | str | tuple) -> Column:
    if isinstance(spec, Column):
        return spec
    if isinstance(spec, str):
        return Column(spec)
    return Column(*spec)


def _cell(value: Any, col: Column) -> str:
    if isinstance(value, Value):
        return str(value)
    if value is None:
        return "-"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    return format(value, col.fmt)


def _plain(value: Any) -> Any:
    """A JSON value for a cell: numpy scalars and arrays as Python numbers and lists, NaN
    and inf as null."""
    if isinstance(value, Value):
        value = value.value
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return str(value)


class Table:
    """A markdown table printed row by row (a long benchmark shows each result as it comes)."""

    def __init__(self, title: str, columns: Sequence[Column | str | tuple], out=None):
        self.title = title
        self.columns = [_column(c) for c in columns]
        self.rows: list[list[Any]] = []
        self._out = out
        self._widths = [max(len(c.header), c.width) for c in self.columns]
        self._print(self._line([c.header for c in self.columns]))
        self._print(
            "|"
            + "|".join(
                "-" * (w + 1) + (":" if c.fmt else "-")
                for c, w in zip(self.columns, self._widths, strict=True)
            )
            + "|"
        )

    def _print(self, line: str) -> None:
        print(line, file=self._out or sys.stdout, flush=True)

    def _line(self, cells: Sequence[str]) -> str:
        parts = [
            text.rjust(w) if c.fmt else text.ljust(w)
            for text, c, w in zip(cells, self.columns, self._widths, strict=True)
        ]
        return "| " + " | ".join(parts) + " |"

    def row(self, *values: Any) -> None:
        """Prints one row (numbers in their column's format) and keeps its raw values."""
        if len(values) != len(self.columns):
            raise ValueError(
                f"table {self.title!r}: {len(values)} values for {len(self.columns)} columns"
            )
        self.rows.append([_plain(v) for v in values])
        shown = [
            v if isinstance(v, Value) else p for v, p in zip(values, self.rows[-1], strict=True)
        ]
        self._print(self._line([_cell(v, c) for v, c in zip(shown, self.columns, strict=True)]))

    def as_dict(self) -> dict:
        return {
            "title": self.title,
            "columns": [{"name": c.name, "unit": c.unit} for c in self.columns],
            "rows": self.rows,
        }


def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine() -> dict:
    """What a result depends on besides the code: the machine, its load, the versions."""
    versions: dict[str, str | None] = {}
    for key, dist in VERSIONS.items():
        try:
            versions[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[key] = None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu_count": os.cpu_count(),
        "load_average": _load(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        **versions,
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
    }


def _dumps(data: dict) -> str:
    """JSON with one top-level field, table header and table row per line (readable diffs)."""

    def one(v: Any) -> str:
        return json.dumps(v, allow_nan=False, ensure_ascii=False)

    fields = []
    for key, value in data.items():
        if key != "tables":
            fields.append(f" {one(key)}: {one(value)}")
            continue
        tables = []
        for t in value:
            rows = ",\n".join(f"   {one(r)}" for r in t["rows"])
            tables.append(
                f'  {{"title": {one(t["title"])}, "columns": {one(t["columns"])},\n'
                f'   "rows": [\n{rows}]}}'
            )
        fields.append(' "tables": [\n' + ",\n".join(tables) + "]")
    return "{\n" + ",\n".join(fields) + "\n}\n"


class Report:
    """The tables and notes of one benchmark run; :meth:`save` writes them as JSON."""

    def __init__(self, bench: str, args: argparse.Namespace | dict | None = None, out=None):
        self.bench = bench
        self.args = vars(args) if isinstance(args, argparse.Namespace) else (args or {})
        self.tables: list[Table] = []
        self.notes: list[str] = []
        self._out = out
        self._start_load = _load()
        self._t0 = time.time()

    def table(self, title: str, columns: Sequence[Column | str | tuple]) -> Table:
        """A new table; its header is printed now, each row when :meth:`Table.row` is called."""
        t = Table(title, columns, self._out)
        self.tables.append(t)
        return t

    def note(self, text: str) -> None:
        """A line of the result that is not a table (a verdict, a ratio): printed and kept."""
        self.notes.append(text)
        print(text, file=self._out or sys.stdout, flush=True)

    def as_dict(self) -> dict:
        m = machine()
        m["load_average_start"] = self._start_load
        return {
            "schema": SCHEMA,
            "bench": self.bench,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "wall_s": round(time.time() - self._t0, 3),
            "argv": sys.argv[1:],
            "args": {k: _plain(v) for k, v in self.args.items()},
            "machine": m,
            "tables": [t.as_dict() for t in self.tables],
            "notes": self.notes,
        }

    def save(self, out_dir: Path | str | None = None) -> Path:
        """Writes ``<out_dir>/<bench>-<UTC time>.json`` (default ``reports/bench/``, or
        ``$AME_BENCH_REPORTS``) and says where; returns the path."""
        folder = Path(out_dir or os.environ.get("AME_BENCH_REPORTS") or ROOT / "reports" / "bench")
        folder.mkdir(parents=True, exist_ok=True)
        data = self.as_dict()
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        text = _dumps(data)
        for n in range(1, 100):
            path = folder / f"{self.bench}-{stamp}{'' if n == 1 else f'-{n}'}.json"
            try:
                with open(path, "x", encoding="utf-8") as f:
                    f.write(text)
                break
            except FileExistsError:
                continue
        else:
            raise FileExistsError(f"{folder}: 99 reports of {self.bench} at {stamp}")
        print(f"\nreport: {path}", file=self._out or sys.stdout, flush=True)
        return path


# ---------------------------------------------------------------------- comparing two reports


def _key(row: list) -> tuple:
    """A row's identity: its text cells (the variant, the size ...), numbers left out."""
    return tuple(v for v in row if isinstance(v, str)) or (row[0],)


def compare(old: dict, new: dict) -> list[tuple]:
    """(table, row, column, unit, old, new, change %) for every number present in both."""
    out = []
    new_tables = {t["title"]: t for t in new["tables"]}
    for t_old in old["tables"]:
        t_new = new_tables.get(t_old["title"])
        if t_new is None:
            continue
        names = [c["name"] for c in t_new["columns"]]
        new_rows = {_key(r): r for r in t_new["rows"]}
        for r_old in t_old["rows"]:
            r_new = new_rows.get(_key(r_old))
            if r_new is None:
                continue
            for col, a in zip(t_old["columns"], r_old, strict=True):
                if col["name"] not in names:
                    continue
                b = r_new[names.index(col["name"])]
                if (
                    not (isinstance(a, int | float) and isinstance(b, int | float))
                    or isinstance(a, bool)
                    or isinstance(b, bool)
                ):
                    continue
                change = 100.0 * (b - a) / abs(a) if a else None
                out.append(
                    (
                        t_old["title"],
                        " / ".join(map(str, _key(r_old))),
                        col["name"],
                        col["unit"],
                        a,
                        b,
                        change,
                    )
                )
    return out


def _print_compare(old_path: Path, new_path: Path, out=None) -> int:
    old, new = (json.loads(Path(p).read_text(encoding="utf-8")) for p in (old_path, new_path))
    out = out or sys.stdout
    for label, rep, path in (("old", old, old_path), ("new", new, new_path)):
        m = rep["machine"]
        commit = (m.get("git_commit") or "?")[:10] + (" (dirty)" if m.get("git_dirty") else "")
        print(
            f"{label}: {path}: {rep['bench']} at {rep['created_utc']}, commit {commit}, "
            f"{m.get('cpu_count')} CPUs, load {m.get('load_average_start')} -> "
            f"{m.get('load_average')}",
            file=out,
        )
    rows = compare(old, new)
    if not rows:
        print("no table row in common", file=out)
        return 1
    print("\n| table | row | column | old | new | change |\n|---|---|---|---:|---:|---:|", file=out)
    for title, key, name, unit, a, b, change in rows:
        ch = "-" if change is None else f"{change:+.1f} %"
        print(
            f"| {title} | {key} | {name}{' ' + unit if unit else ''} | {a:g} | {b:g} | {ch} |",
            file=out,
        )
    return 0


def main(argv: Iterable[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.report", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compare", help="every number two reports share, old -> new, change in %")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    args = ap.parse_args(None if argv is None else list(argv))
    return _print_compare(args.old, args.new)


if __name__ == "__main__":
    raise SystemExit(main())
