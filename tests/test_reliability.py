"""Reliability of the real pipeline: kill -9, malformed payloads, overload, partition.

Every test runs the real services (``deploy/local.json5``, lighter frame sizes and
loop rates so they fit a shared 2-core machine) through ``ame up`` on a free
loopback port, or, for the partition, the three-host layout in network namespaces
this test creates. Each phase waits on a deadline; nothing is sent anywhere but
loopback and the namespaces' own 10.77.x addresses.

Figures (faults survived, payloads tried, latency percentiles, peak RSS) are
printed with ``-s``; ``bench/bench_overload.py`` runs the full 60 s overload.
"""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path

import msgpack
import numpy as np
import psutil
import pytest
import zenoh

from tests.hostlayout import Up, ame_json, pipeline_profile
from tests.kit import client_config, free_port, wait_for
from tests.malformed import INPUT_KEYS, KINDS, payloads, valid
from tests.overload import percentiles, run_overload
from tests.watch import Watch, is_moving_cmd, is_zero_cmd

READY_S = 120
ALL = ("sim", "saliency", "mapper", "memory", "haptics", "device")


def robot_id(tag: str) -> str:
    return f"{tag}{uuid.uuid4().hex[:6]}"


class Pipeline:
    """``ame up`` of the real services plus an observer session and status helpers."""

    def __init__(self, tmp_path, tag: str, services=ALL, extra=None, light=True):
        self.robot = robot_id(tag)
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.snapshot = tmp_path / "memory.snapshot"
        profile = pipeline_profile(
            tmp_path, self.robot, self.port, self.snapshot, services, light, extra
        )
        self.services = tuple(services)
        self.up = Up(profile, ready_timeout_s=READY_S)
        self.session = None
        self.watch = None

    def start(self) -> "Pipeline":
        n = len(self.services) + 1
        try:
            wait_for(
                lambda: self.up.has(f"all {n} services up"),
                READY_S,
                period_s=0.2,
                what="pipeline ready",
            )
        except TimeoutError as exc:
            raise AssertionError(f"{exc}\n{self.up}") from None
        self.session = zenoh.open(client_config(self.endpoint, mode="peer"))
        self.watch = Watch(self.session, self.robot)
        return self

    def status(self, timeout_s: float = 3.0) -> dict:
        return (
            ame_json(
                "status",
                "--robot",
                self.robot,
                "--connect",
                self.endpoint,
                "--timeout",
                str(timeout_s),
            )
            or {}
        )

    def alive(self) -> set[str]:
        keys = f"ame/{self.robot}/alive/*"
        names = set()
        for r in self.session.liveliness().get(keys, timeout=1.0):
            if r.ok is not None:
                names.add(str(r.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def pids(self) -> dict[str, int]:
        return {n: self.up.child(n).pid for n in (*self.services, "router")}

    def close(self):
        if self.session is not None:
            del self.watch
            self.session.close()
        code = self.up.stop()
        return code


@pytest.fixture
def pipeline_factory(tmp_path):
    made = []

    def make(tag, **kw):
        p = Pipeline(tmp_path, tag, **kw)
        made.append(p)
        return p.start()

    yield make
    for p in made:
        if p.up.proc.poll() is None:
            p.close()


def report(title: str, rows: list[tuple]) -> None:
    print(f"\n{title}")
    for row in rows:
        print("  " + "  ".join(str(c) for c in row))


# --------------------------------------------------------------------------- kill -9


def _others_survive(p: Pipeline, victim: str, before: dict[str, int]) -> None:
    now = {}
    for name, pid in before.items():
        if name == victim:
            continue
        now[name] = pid
        assert psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE, (
            f"{name} died when {victim} was killed\n{p.up}"
        )


def _kill(p: Pipeline, victim: str) -> float:
    pid = p.up.child(victim).pid
    n_exit = p.up.count(f"{victim} exited with code -9")
    os.kill(pid, 9)
    t_kill = time.monotonic()
    wait_for(
        lambda: p.up.count(f"{victim} exited with code -9") > n_exit,
        10,
        what=f"launcher reports {victim} killed",
    )
    wait_for(lambda: p.up.has(f"restarting {victim} ("), 10, what=f"{victim} restarted")
    return t_kill


def _sim_stale_steps(p: Pipeline) -> int:
    return p.status().get("sim", {}).get("counters", {}).get("custom", {}).get("cmd_stale_steps", 0)


def test_kill_each_service_in_turn(pipeline_factory):
    # a wide obstacle radius, so that the force (and its GPF fallback) is not zero
    p = pipeline_factory("kill", extra={"haptics": ["obstacle_radius_m=4.0"]})
    try:
        _kill_each(p)
    except (AssertionError, TimeoutError, LookupError) as exc:
        raise AssertionError(
            f"{exc}\nlast force: {p.watch.last('haptics/force')}\n"
            f"last cmd_vel: {p.watch.last('cmd_vel')}\n{p.up}"
        ) from None
    assert p.close() == 0


def _kill_each(p: Pipeline) -> None:
    w = p.watch
    # the live pipeline: a moving robot, AMGPF with a fresh attentiveness map
    w.wait("cmd_vel", is_moving_cmd, 60, what="cmd_vel moving")
    w.wait(
        "haptics/force",
        lambda m: m.get("attentiveness_ok") is True,
        60,
        what="force using attentiveness",
    )
    wait_for(lambda: p.snapshot.exists(), 20, what="memory snapshot")
    survived = []

    for victim in ("memory", "saliency", "mapper", "sim", "haptics", "device", "router"):
        before = p.pids()
        if victim == "memory":
            # a restarted memory is back within the 0.5 s attentiveness threshold, so
            # freeze it first: attentiveness goes missing for as long as we like
            t_stop = time.monotonic()
            os.kill(before["memory"], signal.SIGSTOP)
            t = w.wait(
                "haptics/force",
                lambda m: m.get("attentiveness_ok") is False,
                10,
                t_stop,
                "GPF fallback without attentiveness",
            )
            w.wait("haptics/force", lambda m: True, 5, t + 0.5, "forces during the outage")
        if victim == "device":
            # a warm restart can be back within the sim's 0.3 s cmd_vel threshold, so
            # freeze the device first: cmd_vel falls silent for as long as we like
            stale0 = _sim_stale_steps(p)
            os.kill(before["device"], signal.SIGSTOP)
            wait_for(
                lambda s0=stale0: _sim_stale_steps(p) > s0,
                20,
                what="sim zeroes its target without cmd_vel",
            )
        t0 = _kill(p, victim)
        _others_survive(p, victim, before)
        detail = ""
        if victim == "memory":
            fallback = [
                m for m in w.since("haptics/force", t) if m.get("attentiveness_ok") is False
            ]
            assert fallback and all("force_gpf" in m for m in fallback)
            for m in fallback:  # m = 0 everywhere: AMGPF is plain GPF
                assert m["force"] == pytest.approx(m["force_gpf"], abs=1e-9), m
            tiles = wait_for(
                lambda: (
                    (p.status().get("memory") or {})
                    .get("counters", {})
                    .get("custom", {})
                    .get("snapshot_restored_tiles")
                ),
                60,
                what="memory restored its snapshot",
            )
            assert tiles > 0
            w.wait(
                "haptics/force",
                lambda m: m.get("attentiveness_ok") is True,
                60,
                t,
                "attentiveness back",
            )
            n_obs = max(m.get("n_obstacles", 0) for m in fallback)
            detail = (
                f"frozen: GPF after {t - t_stop:.2f} s ({len(fallback)} forces = GPF, up "
                f"to {n_obs} obstacle cells); killed: restored {tiles} tiles"
            )
        elif victim == "sim":
            t = w.wait(
                "haptics/force",
                lambda m: m.get("status") == "stale_odom",
                10,
                t0,
                "stale_odom force",
            )
            tz = w.wait("cmd_vel", is_zero_cmd, 10, t0, "cmd_vel zero without odometry")
            assert w.since("haptics/force", t)[0]["force"] == [0.0, 0.0]
            w.wait("cmd_vel", is_moving_cmd, 90, tz, "cmd_vel moving again")
            detail = f"stale_odom after {t - t0:.2f} s, cmd_vel 0 after {tz - t0:.2f} s"
        elif victim in ("saliency", "mapper"):
            t = w.wait("map/attentiveness", lambda m: True, 10, t0 + 0.2, "memory keeps publishing")
            detail = "memory kept publishing (decaying) meanwhile"
        elif victim == "haptics":
            tz = w.wait("cmd_vel", is_zero_cmd, 10, t0, "cmd_vel zero without force")
            w.wait("cmd_vel", is_moving_cmd, 60, tz, "cmd_vel moving again")
            detail = f"cmd_vel 0 after {tz - t0:.2f} s"
        elif victim == "device":
            w.wait("cmd_vel", is_moving_cmd, 60, t0, "cmd_vel back")
            detail = "cmd_vel silent; sim zeroed its target (cmd_stale_steps)"
        elif victim == "router":
            # the peers keep talking directly meanwhile; the new router serves tools again
            w.wait("cmd_vel", is_moving_cmd, 30, t0, "cmd_vel without the router")
            wait_for(lambda: set(ALL) <= set(p.status()), 60, what="status via the new router")
            detail = "peers kept talking directly; ame status answers via the new router"
        wait_for(lambda: set(ALL) <= p.alive(), 90, what=f"all alive after {victim} restart")
        survived.append((victim, "restarted", detail))

    # the pipeline recovered: moving again with attentiveness
    t_end = time.monotonic()
    w.wait("cmd_vel", is_moving_cmd, 60, t_end - 1.0, what="final cmd_vel moving")
    w.wait(
        "haptics/force",
        lambda m: m.get("attentiveness_ok") is True,
        60,
        t_end - 1.0,
        what="final attentiveness",
    )
    report(f"kill -9: {len(survived)} faults survived", survived)


# --------------------------------------------------------------------------- fuzz


def test_every_malformed_payload_is_invalid_by_the_schema():
    """The fuzz corpus itself: the decoder rejects every payload with SchemaError only."""
    from common import schema as S

    cls = {
        "camera/rgbd": S.RgbdFrame,
        "odom": S.Odometry,
        "saliency": S.SaliencyMap,
        "map/visible": S.VisibleCells,
        "map/occupancy": S.OccupancyGrid,
        "map/attentiveness": S.AttentivenessMap,
        "haptics/mode": S.HapticModeCommand,
        "haptics/force": S.HapticForce,
        "cmd_vel": S.VelocityCommand,
        "sim/control": S.SimCommand,
    }
    for key in INPUT_KEYS:
        cls[key].decode(msgpack.packb(valid(key), use_bin_type=True))  # the base is valid
        for kind, payload in payloads(key, 600, seed=8):
            with pytest.raises(S.SchemaError):
                cls[key].decode(payload)
            assert kind in KINDS


def _rejections(st: dict, key: str) -> tuple[int, int]:
    """(received, rejected) on ``key`` in one service's status (0, 0 if not an input)."""
    c = st.get("counters", {})
    e = c.get("inputs", {}).get(key)
    if e is None:
        return 0, 0
    rejected = e["decode_errors"] + e["handler_errors"] + e["dropped_stale"]
    # counters spell a key one way: the full key (common.keys.Keys.counter_name)
    rejected += c.get("custom", {}).get(f"rejected:{key}", 0)
    return e["received"], rejected


def test_fuzz_every_input_key(pipeline_factory):
    n = max(1000, int(os.environ.get("AME_FUZZ_PER_KEY", "1000")))
    p = pipeline_factory("fuzz")
    w = p.watch
    w.wait("cmd_vel", is_moving_cmd, 60, what="cmd_vel moving")
    w.wait(
        "haptics/force",
        lambda m: m.get("attentiveness_ok") is True,
        60,
        what="force using attentiveness",
    )
    pids = p.pids()
    st0 = wait_for(
        lambda: (lambda s: s if set(ALL) <= set(s) else None)(p.status()),
        30,
        what="status of every service",
    )
    pubs = {
        k: p.session.declare_publisher(
            f"ame/{p.robot}/{k}", congestion_control=zenoh.CongestionControl.BLOCK
        )
        for k in INPUT_KEYS
    }
    t_fuzz = time.monotonic()
    sent = {}
    for key in INPUT_KEYS:
        for i, (_kind, payload) in enumerate(payloads(key, n, seed=8)):
            pubs[key].put(payload)
            if i % 200 == 199:
                time.sleep(0.05)  # let the receivers breathe on two shared cores
        sent[key] = n
    # and a few frames that really are oversized: one array of ~69 MB (the contract's
    # limit is 64 MiB), consistent dtype and shape, so only the size check stops it
    for key, field, dtype, shape in (
        ("camera/rgbd", "rgb", "|u1", [4096, 5600, 3]),
        ("saliency", "saliency", "<f4", [4096, 4200]),
    ):
        msg = valid(key)
        msg[field] = {
            "dtype": dtype,
            "shape": shape,
            "data": bytes(int(np.prod(shape)) * (1 if dtype == "|u1" else 4)),
        }
        big = msgpack.packb(msg, use_bin_type=True)
        del msg
        for _ in range(2):
            pubs[key].put(big)
        sent[key] += 2
        del big
    t_sent = time.monotonic()

    rows, short = [], []

    def counted():
        st = p.status()
        rows.clear()
        short.clear()
        for key in INPUT_KEYS:
            full = f"ame/{p.robot}/{key}"
            for svc in ALL:
                rx0, rej0 = _rejections(st0.get(svc, {}), full)
                rx1, rej1 = _rejections(st.get(svc, {}), full)
                if full not in st.get(svc, {}).get("counters", {}).get("inputs", {}):
                    continue
                rows.append((key, svc, f"received +{rx1 - rx0}", f"rejected +{rej1 - rej0}"))
                if rej1 - rej0 < sent[key]:
                    short.append((key, svc, rej1 - rej0))
        return not short and {r[0] for r in rows} == set(INPUT_KEYS)

    try:
        wait_for(counted, 30, period_s=1.0, what="rejections counted")
    except TimeoutError:
        pytest.fail(
            f"fewer than {n} rejections counted: {short}; "
            f"keys seen {sorted({r[0] for r in rows})}\n{p.up}"
        )
    # no service died or restarted
    assert not p.up.has("exited with code"), str(p.up)
    assert p.pids() == pids
    # outputs stayed correct: finite, the commanded mode, within the device limits
    for m in w.since("haptics/force", t_fuzz):
        assert m["mode"] == "amgpf" and all(abs(f) < 1e3 for f in m["force"]), m
    for m in w.since("cmd_vel", t_fuzz):
        assert abs(m["linear"]) <= 0.6 + 1e-9 and abs(m["angular"]) <= 1.0 + 1e-9, m
    w.wait("cmd_vel", is_moving_cmd, 30, t_sent, "cmd_vel moving after the fuzz")
    w.wait(
        "haptics/force",
        lambda m: m.get("attentiveness_ok") is True,
        30,
        t_sent,
        "attentiveness after the fuzz",
    )
    report(
        f"fuzz: {sum(sent.values())} malformed payloads ({n} per key, kinds "
        f"{', '.join(KINDS)}; plus 2 arrays of ~69 MB on each frame key), "
        f"{len(rows)} key/service pairs",
        rows,
    )
    assert p.close() == 0


# --------------------------------------------------------------------------- overload


def test_overload_frames_at_three_times_nominal(tmp_path):
    """Frames at 3x nominal: stale frames are dropped, latency does not grow, RSS is flat.

    ``AME_OVERLOAD_S`` sets the duration (default 12 s here; bench/bench_overload.py
    runs the issue's 60 s and prints the same figures).
    """
    duration_s = float(os.environ.get("AME_OVERLOAD_S", "12"))
    res = run_overload(tmp_path, duration_s, rate_factor=3.0)
    assert not res.exited
    sal = res.latencies("saliency")
    vis = res.latencies("visible")
    assert sal and vis, "no frame made it through saliency and the mapper"
    dropped = res.dropped()
    # the services are slower than 30 Hz here: frames must be dropped, not queued
    assert dropped["saliency"] > 0 or len(sal) >= 0.9 * res.frames_sent
    for which in ("saliency", "visible"):
        first, last = res.thirds(which)
        if first and last:
            assert np.median(last) <= 3 * np.median(first) + 1.0, (
                f"{which} latency grew: {percentiles(first)} -> {percentiles(last)}"
            )
    warm = min(5.0, duration_s / 3)
    rss = res.rss_summary(warm)
    for name, r in rss.items():
        assert r["peak_mb"] - r["after_warmup_mb"] < 150, f"{name} RSS grew: {r}"
    report(
        f"overload: {res.frames_sent} frames at {res.rate_hz:.0f} Hz for {duration_s:.0f} s",
        [
            ("saliency latency", percentiles(sal)),
            ("map/visible latency", percentiles(vis)),
            ("processed", f"saliency {len(sal)}, visible {len(vis)}"),
            ("dropped_stale", dropped),
        ]
        + [(f"RSS {n}", {k: round(v, 1) for k, v in r.items()}) for n, r in rss.items()],
    )


# --------------------------------------------------------------------------- partition


def _changes(st: dict, service: str, field: str) -> list[tuple[float, str]]:
    """A service's recent state changes from its status: (wall time, new state), oldest
    first (haptics ``status_changes``, device ``safety_changes``)."""
    return [(float(t), v) for t, v in (st.get(service) or {}).get(field, [])]


def _first_change(
    changes: list[tuple[float, str]], match, t0: float, t1: float = float("inf")
) -> float | None:
    """The wall time of the first change in [t0, t1] whose new state ``match``-es."""
    return next((t for t, v in changes if t0 <= t <= t1 and match(v)), None)


@pytest.mark.parametrize("length", ["short", "beyond-lease"])
class NsWatch:
    """``python -m tests.watch`` (a client) inside a namespace; its JSON lines, parsed."""

    def __init__(self, prefix: list[str], robot: str, endpoint: str, keys: list[str]):
        import json
        import subprocess
        import sys
        import threading

        self._loads = json.loads
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "tests.watch", robot, "--connect", endpoint, *keys],
            cwd=Path(__file__).parent.parent,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        self.msgs: list[dict] = []
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self):
        for line in self.proc.stdout:
            try:
                self.msgs.append(self._loads(line))
            except ValueError:
                pass

    def close(self):
        try:
            self.proc.stdin.close()
            self.proc.wait(5)
        except Exception:
            self.proc.kill()


def _late_odometry(msgs: list[dict], t_cut: float, t_restore: float, stale_s: float):
    """Odometry delivered after the restore that was already old when it arrived.

    The simulator stamps odometry in sim time, which runs at wall speed; the offset
    between arrival and stamp before the cut is the baseline, and a message whose
    offset exceeds it by more than ``stale_s`` arrived that much late.
    """
    odom = [m for m in msgs if m.get("key") == "odom" and m.get("stamp") is not None]
    before = [m["t"] - m["stamp"] for m in odom if t_cut - 2.0 <= m["t"] < t_cut]
    if not before:
        return None
    base = sorted(before)[len(before) // 2]
    after = [(m["t"] - m["stamp"]) - base for m in odom if t_restore <= m["t"] < t_restore + 2]
    late = [a for a in after if a > stale_s]
    return {
        "after_restore": len(after),
        "late": len(late),
        "max_late_s": round(max(late), 3) if late else 0.0,
    }


@pytest.mark.parametrize("length", ["short", "beyond-lease"])
def test_partition_haptic_host(tmp_path, length):
    """Cut the haptic host's link to the router (its veth down), hold, restore.

    What the haptic host does meanwhile is read, after the restore, from its services'
    status (each keeps its recent state changes with their wall time, since nothing on
    the far side of a cut can be asked during it): haptics reports stale odometry (zero
    force), device zeroes cmd_vel; the robot (sim, camera host) counts steps without a
    fresh cmd_vel. After the restore both recover (reconnecting after a cut beyond the
    lease).
    """
    from common.config import read_json5
    from tests.hostlayout import HOSTS, LIGHT_SETTINGS, NetnsLab, make_profiles, netns_reason

    reason = netns_reason()
    if reason:
        pytest.skip(reason)
    # short: the link comes back before Zenoh notices; beyond-lease: longer than the
    # 10 s session lease, so the sessions close and the clients reconnect
    cut_s = float(os.environ.get("AME_PARTITION_S", "3")) if length == "short" else 12.0
    robot = robot_id("part")
    root = Path(__file__).parent.parent
    odom_stale_s = read_json5(root / "deploy/config/haptics.json5")["haptics"]["odom_stale_s"]
    args = {n: [a for kv in sets for a in ("--set", kv)] for n, sets in LIGHT_SETTINGS.items()}
    ups = {}
    with NetnsLab() as lab:
        connect = {
            "mapping": "tcp/127.0.0.1:7447",
            "camera": f"tcp/{lab.router_address('camera')}:7447",
            "haptic": f"tcp/{lab.router_address('haptic')}:7447",
        }
        profiles = make_profiles(
            tmp_path, robot, ["tcp/0.0.0.0:7447"], connect, real=True, service_args=args
        )

        def status():
            return (
                ame_json(
                    "status",
                    "--robot",
                    robot,
                    "--connect",
                    connect["mapping"],
                    prefix=lab.prefix("mapping"),
                )
                or {}
            )

        def sim_stale_steps():
            st = status()
            if "sim" not in st:
                return None
            return st["sim"].get("counters", {}).get("custom", {}).get("cmd_stale_steps", 0)

        def haptic_host_ok():
            st = status()
            ok = (st.get("haptics") or {}).get("status") == "ok" and (st.get("device") or {}).get(
                "safety"
            ) == "ok"
            return st if ok else None

        watch = None
        try:
            for host in HOSTS:
                ups[host] = Up(profiles[host], lab.prefix(host), READY_S)
            wait_for(
                haptic_host_ok,
                READY_S,
                period_s=0.5,
                what="haptics status ok and device cmd_vel enabled",
            )
            watch = NsWatch(lab.prefix("haptic"), robot, connect["haptic"], ["odom"])
            wait_for(lambda: len(watch.msgs) > 200, 30, what="odometry at the haptic host")
            stale0 = (
                wait_for(
                    lambda: (lambda n: None if n is None else n + 1)(sim_stale_steps()),
                    30,
                    what="sim status",
                )
                - 1
            )

            t_cut = time.time()
            lab.cut("haptic")
            wait_for(lambda: time.time() > t_cut + cut_s, cut_s + 1, what="partition held")
            t_restore = time.time()
            lab.restore("haptic")

            def recovered():
                st = haptic_host_ok()
                if st is None:
                    return None
                forces = _changes(st, "haptics", "status_changes")
                safety = _changes(st, "device", "safety_changes")
                ok = _first_change(forces, lambda v: v == "ok", t_restore)
                mv = _first_change(safety, lambda v: v == "ok", t_restore)
                return (forces, safety, ok, mv) if ok and mv else None

            forces, safety, t_ok, t_mv = wait_for(
                recovered, 60, period_s=0.5, what="haptics ok and cmd_vel enabled again"
            )
            t_f = _first_change(forces, lambda v: v == "stale_odom", t_cut, t_restore)
            t_v = _first_change(safety, lambda v: v != "ok", t_cut, t_restore)
            assert t_f is not None and t_v is not None, (forces, safety)
            # safe the whole time the link was down: never re-enabled before the restore
            assert _first_change(safety, lambda v: v == "ok", t_v, t_restore) is None, safety
            stale1 = sim_stale_steps()
            wait_for(lambda: time.time() > t_restore + 2.0, 3, what="odometry after restore")
            late = _late_odometry(watch.msgs, t_cut, t_restore, odom_stale_s)
            report(
                f"partition of the haptic host for {cut_s:.1f} s "
                f"(haptics odom_stale_s {odom_stale_s})",
                [
                    ("haptics stale_odom (force 0) after the cut", f"{t_f - t_cut:.3f} s"),
                    ("device cmd_vel zeroed after the cut", f"{t_v - t_cut:.3f} s"),
                    ("sim steps without fresh cmd_vel during it", stale1 - stale0),
                    ("haptics ok after the restore", f"{t_ok - t_restore:.3f} s"),
                    ("device cmd_vel enabled after the restore", f"{t_mv - t_restore:.3f} s"),
                    ("odometry reaching the haptic host late after the restore", late),
                ],
            )
            # within the stale threshold, plus scheduling slack
            assert t_f - t_cut < odom_stale_s + 0.5
            assert t_v - t_cut < odom_stale_s + 0.6
            assert stale1 > stale0
            codes = {h: ups[h].stop() for h in ("camera", "haptic", "mapping")}
            assert codes == {h: 0 for h in HOSTS}, codes
        except (AssertionError, TimeoutError) as exc:
            raise AssertionError(
                f"{exc}\n" + "\n".join(f"--- {h}\n{u}" for h, u in ups.items())
            ) from None
        finally:
            for up in ups.values():
                if up.proc.poll() is None:
                    up.kill()
            if watch is not None:
                watch.close()
