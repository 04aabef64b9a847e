"""Soak benchmark: the whole local system driven for a long time; does anything drift?

Starts the local profile (``deploy/local.json5``: router, sim, saliency, mapper, memory,
haptics, device) through the launcher, with the device service's hand driven by the
simulated operator (``ame.operator_device``, what ``ame demo`` runs) and
haptics in AMGPF. Trials run back to back, alternating E1 and E2 (the next env is loaded
as soon as the simulator reports a trial summary), for ``--minutes`` / ``--hours``
(default 30 min). Every ``--sample-s`` (10 s) it records:

- resident memory (RSS) of every service process,
- frame -> map latency: a camera frame arriving at this process to the VisibleCells of
  the same seq arriving (saliency + projection + the mapper's join),
- odometry -> force latency: an odometry message arriving here to the next HapticForce
  arriving here (the haptics loop has taken that pose by then),
- dropped frames (saliency's and mapper's dropped_stale on the camera, the sim's
  frames_skipped), map tiles (mapper) and memory tiles (memory map size),
- the haptic loop period p99 (the haptics service's own statistics, a ring of the last
  131 072 ticks, ~131 s at 1 kHz),
- restarts (the launcher's counters).

The table puts the first and the last tenth of the run side by side with the targets:
RSS growth < 10 % after warm-up (the first tenth is the warm-up: the value at its end
is the reference), latency p99 in the last tenth within 20 % of the first tenth, no
restarts. The samples go to a JSON file as well.

    python bench/bench_soak.py --minutes 2          # a quick look
    python bench/bench_soak.py                      # 30 minutes
    python bench/bench_soak.py --hours 8

The camera runs at 320x240 (``deploy/config/demo-sim.json5``, as ``ame demo``), which keeps
every service in real time on a 2-core machine; ``--full-camera`` uses the local profile's
640x480. It measures real-time behaviour: other load on the machine shows in the figures.
"""

from __future__ import annotations

import argparse
import array
import json
import os
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import psutil
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ame.demo import wait_operator_ready  # noqa: E402
from ame.launcher import Launcher, load_profile, resolve_profile_path  # noqa: E402
from ame.tools import service_status  # noqa: E402
from bench.report import Column, Report, Value  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.schema import SchemaError, SimCommand, SimEvent, VisibleCells  # noqa: E402
from tests.kit import client_config, free_port  # noqa: E402

ENVS = ("e1", "e2")
MEMORY_BYTES_PER_TILE = 32 * 32 * (4 + 8)  # memory's TileGrid: 32x32 cells, m f32 + t f64
RSS_TARGET = 0.10
LATENCY_TARGET = 0.20


# --------------------------------------------------------------------------- system


def soak_profile(endpoint: str, full_camera: bool):
    prof = load_profile(resolve_profile_path("local"), robot="soak", connect=endpoint)
    for spec in prof.services:
        cmd = spec.command
        if spec.name == "router":  # the profile's router listens on 7447: not ours
            cmd[cmd.index("--listen") + 1 :] = [endpoint]
        elif spec.name == "device":  # the device service, hand = simulated operator
            cmd[cmd.index("services.device")] = "ame.operator_device"
        elif spec.name == "haptics":
            cmd += ["--set", "mode=amgpf"]
        elif spec.name == "sim" and not full_camera:
            cmd[cmd.index("--config") + 1] = str(ROOT / "deploy/config/demo-sim.json5")
        if spec.name == "sim":
            cmd += ["--set", "max_trial_s=600"]
    return prof


class Probe:
    """Subscribes to the running system and keeps the latency samples (time, seconds)."""

    def __init__(self, session: zenoh.Session, keys: Keys):
        self.lock = threading.Lock()
        self.frame_at: dict[int, float] = {}
        self.frame_map = array.array("d")  # pairs: arrival time, latency
        self.odom_force = array.array("d")
        self._odom_pending: float | None = None
        self.summaries: list[dict] = []
        self.trial_done = threading.Event()
        self.subs = [
            session.declare_subscriber(keys.camera_rgbd, self._on_frame),
            session.declare_subscriber(keys.map_visible, self._on_visible),
            session.declare_subscriber(keys.odom, self._on_odom),
            session.declare_subscriber(keys.haptics_force, self._on_force),
            session.declare_subscriber(keys.sim_events, self._on_event),
        ]

    def _on_frame(self, sample) -> None:
        t = time.monotonic()
        try:
            seq = msgpack.unpackb(sample.payload.to_bytes(), raw=False)["seq"]
        except Exception:
            return
        with self.lock:
            self.frame_at[seq] = t
            if len(self.frame_at) > 200:  # frames whose map never came
                for old in sorted(self.frame_at)[:100]:
                    del self.frame_at[old]

    def _on_visible(self, sample) -> None:
        t = time.monotonic()
        try:
            seq = VisibleCells.decode(sample.payload.to_bytes()).seq
        except SchemaError:
            return
        with self.lock:
            t0 = self.frame_at.pop(seq, None)
            if t0 is not None:
                self.frame_map.extend((t, t - t0))

    def _on_odom(self, _sample) -> None:
        if self._odom_pending is None:
            self._odom_pending = time.monotonic()

    def _on_force(self, _sample) -> None:
        t0 = self._odom_pending
        if t0 is not None:
            self._odom_pending = None
            t = time.monotonic()
            self.odom_force.extend((t, t - t0))

    def _on_event(self, sample) -> None:
        try:
            e = SimEvent.decode(sample.payload.to_bytes())
        except SchemaError:
            return
        if e.kind == "trial_summary":
            with self.lock:
                self.summaries.append(dict(e.data, wall=time.monotonic()))
            self.trial_done.set()

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _in(pairs: array.array, t0: float, t1: float) -> np.ndarray:
    a = np.frombuffer(pairs, dtype=np.float64).reshape(-1, 2) if len(pairs) else np.zeros((0, 2))
    return a[(a[:, 0] >= t0) & (a[:, 0] < t1), 1]


# --------------------------------------------------------------------------- sampling


def sample(session, keys: Keys, launcher: Launcher, procs: dict, t_rel: float) -> dict:
    row: dict = {"t_s": round(t_rel, 1), "rss_mb": {}, "restarts": {}}
    ours = psutil.Process().cpu_percent()  # % of one core since the last sample
    for child in launcher.children:
        name = child.spec.name
        row["restarts"][name] = child.restarts
        if child.proc is None:
            continue
        pr = procs.get(name)
        if pr is None or pr.pid != child.proc.pid:
            pr = procs[name] = psutil.Process(child.proc.pid)
        try:
            row["rss_mb"][name] = round(pr.memory_info().rss / 2**20, 2)
            ours += pr.cpu_percent()
        except psutil.Error:
            pass
    # the machine is shared: how much CPU went to everything else since the last sample
    total = psutil.cpu_percent() * psutil.cpu_count()
    row["cpu_ours_pct"] = round(ours, 1)
    row["cpu_others_pct"] = round(max(0.0, total - ours), 1)
    row["load_1min"] = round(os.getloadavg()[0], 2)
    st = {}
    for name in ("sim", "saliency", "mapper", "memory", "haptics"):
        try:
            st[name] = service_status(session, keys, name, timeout_s=3.0)
        except RuntimeError:
            st[name] = {}
    cam = keys.camera_rgbd
    dropped = 0
    for name in ("saliency", "mapper"):
        dropped += (
            st[name].get("counters", {}).get("inputs", {}).get(cam, {}).get("dropped_stale", 0)
        )
    sim_c = st["sim"].get("counters", {})
    row["frames_sent"] = sim_c.get("outputs", {}).get(cam, 0)
    row["frames_skipped"] = sim_c.get("custom", {}).get("frames_skipped", 0)
    row["dropped_stale"] = dropped
    row["map_tiles"] = st["mapper"].get("map", {}).get("tiles")
    row["memory_tiles"] = st["memory"].get("map", {}).get("tiles")
    row["haptic_p99_ms"] = st["haptics"].get("loop", {}).get("p99_ms")
    row["haptic_ticks"] = st["haptics"].get("loop", {}).get("ticks")
    return row


def drive(session, keys: Keys, probe: Probe, stop: threading.Event, log) -> None:
    """Trials back to back: reset once, then load the other env after each summary."""
    seq = 1
    session.put(keys.sim_control, SimCommand(time.time(), seq, "reset").encode())
    k = 0
    while not stop.is_set():
        if not probe.trial_done.wait(1.0):
            continue
        probe.trial_done.clear()
        with probe.lock:
            last = probe.summaries[-1]
        k += 1
        env = ENVS[k % len(ENVS)]
        log(
            f"trial {k} ({last.get('env')}): {last.get('outcome')} "
            f"{last.get('completion_time_s') or 0:.0f} s, "
            f"{last.get('collisions')} collisions; loading {env}"
        )
        seq += 1
        session.put(keys.sim_control, SimCommand(time.time(), seq, "load", env=env).encode())


# --------------------------------------------------------------------------- report


def pct(a: np.ndarray, q: float) -> float | None:
    return float(np.percentile(a, q) * 1e3) if len(a) else None


def tenth_rows(rows: list[dict], lo: float, hi: float) -> list[dict]:
    return [r for r in rows if lo <= r["t_s"] < hi] or []


def span(rows: list[dict], lo: float, hi: float, key: str):
    """Increase of a cumulative counter over [lo, hi): from the last sample before lo."""
    before = [r[key] for r in rows if r["t_s"] < lo and r.get(key) is not None]
    inside = [r[key] for r in rows if lo <= r["t_s"] < hi and r.get(key) is not None]
    vals = before[-1:] + inside
    return (vals[-1] - vals[0]) if len(vals) >= 2 else None


def summarise(rows: list[dict], probe: Probe, t0: float, duration_s: float) -> dict:
    tenth = duration_s / 10.0
    first = tenth_rows(rows, 0, tenth)
    last = tenth_rows(rows, duration_s - tenth, duration_s + 1e9)
    out: dict = {"duration_s": duration_s, "tenth_s": tenth, "rss": {}, "latency": {}}
    names = sorted({n for r in rows for n in r["rss_mb"]})
    for n in names:
        ref = [r["rss_mb"][n] for r in first if n in r["rss_mb"]]
        end = [r["rss_mb"][n] for r in last if n in r["rss_mb"]]
        if ref and end:
            out["rss"][n] = {
                "warm_mb": ref[-1],
                "last_mb": float(np.median(end)),
                "last_max_mb": max(end),
                "growth": float(np.median(end)) / ref[-1] - 1.0,
            }
    for which, pairs in (("frame_map", probe.frame_map), ("odom_force", probe.odom_force)):
        a = _in(pairs, t0, t0 + tenth)
        b = _in(pairs, t0 + duration_s - tenth, t0 + duration_s + 1e9)
        out["latency"][which] = {
            "first": {"n": len(a), "p50_ms": pct(a, 50), "p99_ms": pct(a, 99)},
            "last": {"n": len(b), "p50_ms": pct(b, 50), "p99_ms": pct(b, 99)},
        }

    def med(rs, key):
        vals = [r[key] for r in rs if r.get(key) is not None]
        return float(np.median(vals)) if vals else None

    def last_of(rs, key):
        vals = [r[key] for r in rs if r.get(key) is not None]
        return vals[-1] if vals else None

    for part, rs, lo, hi in (
        ("first", first, 0, tenth),
        ("last", last, duration_s - tenth, duration_s + 1e9),
    ):
        sent = span(rows, lo, hi, "frames_sent")
        out[part] = {
            "frames_sent": sent,
            "dropped": None
            if sent is None
            else (span(rows, lo, hi, "dropped_stale") or 0)
            + (span(rows, lo, hi, "frames_skipped") or 0),
            "cpu_others_pct": med(rs[1:] if part == "first" else rs, "cpu_others_pct"),
            "cpu_ours_pct": med(rs[1:] if part == "first" else rs, "cpu_ours_pct"),
            "load_1min": med(rs, "load_1min"),
            "map_tiles": last_of(rs, "map_tiles"),
            "memory_tiles": last_of(rs, "memory_tiles"),
            "haptic_p99_ms": med(rs, "haptic_p99_ms"),
        }
    # every tenth, to tell a trend from noise: latency p99 and the summed RSS
    out["tenths"] = []
    for k in range(10):
        lo, hi = k * tenth, (k + 1) * tenth if k < 9 else duration_s + 1e9
        rs = tenth_rows(rows, lo, hi)
        out["tenths"].append(
            {
                "frame_map_p99_ms": pct(_in(probe.frame_map, t0 + lo, t0 + hi), 99),
                "odom_force_p99_ms": pct(_in(probe.odom_force, t0 + lo, t0 + hi), 99),
                "rss_total_mb": float(np.median([sum(r["rss_mb"].values()) for r in rs]))
                if rs
                else None,
            }
        )
    out["restarts"] = (
        {n: rows[-1]["restarts"].get(n, 0) for n in rows[-1]["restarts"]} if rows else {}
    )
    return out


def fmt(v, spec=".1f", unit="") -> Value:
    """A number to print as ``spec`` (``-`` for None) that the JSON report keeps as a number."""
    return Value(v, spec, unit)


def print_table(s: dict, summaries: list[dict], note: str, rep: Report) -> None:
    minutes = s["duration_s"] / 60
    tenth_min = s["tenth_s"] / 60
    print(f"\nSoak: {minutes:.1f} min, first and last tenth ({tenth_min:.1f} min each). {note}")
    table = rep.table(
        "first and last tenth",
        [
            Column("metric", width=44),
            Column("first tenth", width=12),
            Column("last tenth", width=12),
            Column("change", width=9),
            Column("target", width=22),
            "ok",
        ],
    )

    def line(name, a, b, change, target, ok):
        table.row(name, a, b, change, target, "-" if ok is None else ("yes" if ok else "NO"))

    for n, r in s["rss"].items():
        g = r["growth"]
        line(
            f"RSS {n} MB (end of warm-up / median)",
            fmt(r["warm_mb"]),
            fmt(r["last_mb"]),
            fmt(100 * g, "+.1f", " %"),
            "< +10 %",
            g < RSS_TARGET,
        )
    for which, label in (
        ("frame_map", "frame -> map/visible"),
        ("odom_force", "odometry -> force"),
    ):
        lat = s["latency"][which]
        for q in ("p50_ms", "p99_ms"):
            a, b = lat["first"][q], lat["last"][q]
            ch = None if a is None or b is None or a == 0 else b / a - 1.0
            target = "within 20 % of first" if q == "p99_ms" else ""
            ok = (None if ch is None else ch <= LATENCY_TARGET) if q == "p99_ms" else None
            line(
                f"{label} {q[:3]} ms (n {lat['first']['n']}/{lat['last']['n']})",
                fmt(a, ".2f"),
                fmt(b, ".2f"),
                fmt(None if ch is None else 100 * ch, "+.0f", " %"),
                target,
                ok,
            )
    f, la = s["first"], s["last"]
    line(
        "haptic loop period p99 ms",
        fmt(f["haptic_p99_ms"], ".3f"),
        fmt(la["haptic_p99_ms"], ".3f"),
        "",
        "(reported)",
        None,
    )
    line(
        "frames published in the tenth",
        fmt(f["frames_sent"], "d"),
        fmt(la["frames_sent"], "d"),
        "",
        "",
        None,
    )
    line(
        "dropped frames in the tenth",
        fmt(f["dropped"], "d"),
        fmt(la["dropped"], "d"),
        "",
        "(reported)",
        None,
    )
    line(
        "map tiles (mapper)",
        fmt(f["map_tiles"], "d"),
        fmt(la["map_tiles"], "d"),
        "",
        "bounded by the envs",
        None,
    )
    mt = [x["memory_tiles"] for x in (f, la)]
    line(
        "memory tiles (MB)",
        *(
            fmt(t, "d", "" if t is None else f" ({t * MEMORY_BYTES_PER_TILE / 2**20:.1f})")
            for t in mt
        ),
        "",
        "bounded by the envs",
        None,
    )
    line(
        "CPU % of a core: these services + bench",
        fmt(f["cpu_ours_pct"], ".0f"),
        fmt(la["cpu_ours_pct"], ".0f"),
        "",
        "(machine is shared)",
        None,
    )
    line(
        "CPU % of a core: everything else",
        fmt(f["cpu_others_pct"], ".0f"),
        fmt(la["cpu_others_pct"], ".0f"),
        "",
        f"({psutil.cpu_count()} cores)",
        None,
    )
    line(
        "load average (1 min)",
        fmt(f["load_1min"], ".2f"),
        fmt(la["load_1min"], ".2f"),
        "",
        "",
        None,
    )
    total = sum(s["restarts"].values())
    line("restarts (all services)", "", fmt(total, "d"), "", "0", total == 0)
    print("\nper tenth (trend or noise?):")
    tenths = rep.table(
        "per tenth",
        [Column("series", width=26)]
        + [Column(f"{k + 1}", width=6) for k in range(len(s["tenths"]))],
    )
    for key, label, spec in (
        ("frame_map_p99_ms", "frame -> map p99 ms", ".0f"),
        ("odom_force_p99_ms", "odometry -> force p99 ms", ".1f"),
        ("rss_total_mb", "RSS all services MB", ".0f"),
    ):
        tenths.row(label, *(fmt(t[key], spec) for t in s["tenths"]))
    outcomes: dict[str, int] = {}
    for x in summaries:
        outcomes[x.get("outcome", "?")] = outcomes.get(x.get("outcome", "?"), 0) + 1
    print()
    rep.note(
        f"trials finished: {len(summaries)} "
        f"({', '.join(f'{k} {v}' for k, v in sorted(outcomes.items())) or 'none'})"
    )
    rep.save()


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--minutes", type=float, help="run this long (default 30)")
    g.add_argument("--hours", type=float, help="run this long")
    ap.add_argument("--sample-s", type=float, default=10.0, help="sampling period (10 s)")
    ap.add_argument(
        "--full-camera",
        action="store_true",
        help="640x480 camera as in the local profile (default 320x240, as ame demo)",
    )
    ap.add_argument("--out", help="samples as JSON (default reports/soak-<time>.json)")
    ap.add_argument("--note", default="", help="a line printed with the table (load, machine)")
    args = ap.parse_args(argv)
    duration_s = 60.0 * (
        args.minutes
        if args.minutes is not None
        else 60.0 * args.hours
        if args.hours is not None
        else 30.0
    )
    if duration_s <= 0 or args.sample_s <= 0:
        ap.error("--minutes/--hours and --sample-s must be > 0")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out or ROOT / f"reports/soak-{stamp}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prof = soak_profile(endpoint, args.full_camera)
    keys = Keys(prof.robot)
    log_path = out.with_suffix(".log")
    logf = open(log_path, "w")  # noqa: SIM115 - closed in finally
    launcher = Launcher(prof, ready_timeout_s=120.0, out=logf)
    runner = threading.Thread(target=launcher.run, daemon=True, name="launcher")

    def say(msg):
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

    say(f"starting {len(prof.services)} services on {endpoint} (log: {log_path})")
    session = probe = None
    stop = threading.Event()
    rows: list[dict] = []
    try:
        runner.start()
        deadline = time.monotonic() + 180
        if not launcher.wait_started(deadline, runner):
            say("not every service came up; see the log")
            return 1
        session = zenoh.open(client_config(endpoint))
        wait_operator_ready(session, keys, deadline)
        probe = Probe(session, keys)
        driver = threading.Thread(
            target=drive, args=(session, keys, probe, stop, say), daemon=True, name="driver"
        )
        driver.start()
        say(f"all up; soaking for {duration_s / 60:.1f} min, a sample every {args.sample_s:g} s")
        procs: dict = {}
        t0 = time.monotonic()
        next_t, next_line = t0, t0 + 60
        while True:
            now = time.monotonic()
            if now - t0 >= duration_s:
                break
            if now >= next_t:
                rows.append(sample(session, keys, launcher, procs, now - t0))
                next_t += args.sample_s
            if now >= next_line:
                r = rows[-1]
                fm = _in(probe.frame_map, now - 60, now)
                say(
                    f"t={r['t_s']:.0f} s  RSS {sum(r['rss_mb'].values()):.0f} MB  "
                    f"frame->map p99 {fmt(pct(fm, 99))} ms  tiles {r['map_tiles']}/"
                    f"{r['memory_tiles']}  trials {len(probe.summaries)}  "
                    f"restarts {sum(r['restarts'].values())}"
                )
                next_line += 60
            time.sleep(max(0.0, min(next_t, t0 + duration_s) - time.monotonic()))
        rows.append(sample(session, keys, launcher, procs, time.monotonic() - t0))
        stop.set()
        s = summarise(rows, probe, t0, duration_s)
        out.write_text(
            json.dumps(
                {"args": vars(args), "summary": s, "samples": rows, "trials": probe.summaries},
                indent=1,
                default=float,
            )
        )
        print_table(s, probe.summaries, args.note, Report("bench_soak", args))
        print(f"\nsamples: {out}")
        return 0
    except KeyboardInterrupt:
        say("interrupted")
        return 130
    finally:
        stop.set()
        if probe is not None:
            probe.close()
        if session is not None:
            session.close()
        launcher.stop.set()
        runner.join(timeout=60)
        logf.close()


if __name__ == "__main__":
    raise SystemExit(main())
