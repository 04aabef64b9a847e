"""Study benchmark: trials per minute, the split of time by stage, and the 24-trial budget.

    python bench/bench_study.py [--subjects 1] [--workers 2] [--short-s 40]

In the same run:

1. one short trial (``--short-s`` of sim time) in one process at the study's
   settings (320x240 render, AME at 10 Hz, device/haptics at 100 Hz) against the live
   system's settings as a baseline (640x480 render, device/haptics at 400 Hz):
   wall time per simulated second and the split by stage;
2. a real batch through ``ame study``'s own runner: ``--subjects`` subjects x E1,
   E2 x 1 repetition x AMGPF, GPF, LH in ``--workers`` spawned workers, from
   which trials per minute and the projected wall time of a 2-subject study
   (24 trials) and of the paper's 21-subject study (252 trials) follow.

Target: the 2-subject study (``ame study --subjects 2``, 24 trials) in under 15 minutes
on this machine.

3. (``--awareness``, or ``--awareness-only``) the cost of the awareness metrics
   (``services/study/awareness.py``): one E1 trial of ``--short-s`` at the study's
   settings, AMGPF and AMGPF-gaze, with the recorder against the same trial without
   it (a recorder that does nothing). Target: <= 5 % of the trial's wall time.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("MUJOCO_GL", "egl")

from services.study.design import load_trials, trial_specs  # noqa: E402
from services.study.executors import run_trials  # noqa: E402
from services.study.pipeline import LockstepParams, LockstepTrial, TrialSpec  # noqa: E402
from services.study.protocol import STUDY_CAMERA, STUDY_CAMERA_RATE_HZ  # noqa: E402

STAGES = ("render", "saliency", "mapper", "memory", "haptics", "operator", "physics")


def short_trial(settings: LockstepParams) -> dict:
    res = LockstepTrial(TrialSpec("e1", "amgpf", 1), settings).run()
    t = res.timing_s
    sim = res.metrics["sim_time_s"]
    return {
        "wall_per_sim_s": t["wall"] / sim,
        "split": {k: t.get(k, 0.0) / t["wall"] for k in STAGES},
        "sim_s": sim,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--subjects", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--short-s", type=float, default=40.0)
    p.add_argument("--camera-rate-hz", type=float, default=STUDY_CAMERA_RATE_HZ)
    p.add_argument("--skip-short", action="store_true")
    p.add_argument("--awareness", action="store_true", help="also section 3")
    p.add_argument("--awareness-only", action="store_true", help="only section 3")
    args = p.parse_args()
    if args.awareness or args.awareness_only:
        _awareness(args)
        if args.awareness_only:
            return 0

    study = LockstepParams(
        camera_width_px=STUDY_CAMERA[0],
        camera_height_px=STUDY_CAMERA[1],
        max_trial_s=args.short_s,
        camera_rate_hz=args.camera_rate_hz,
    )
    live = LockstepParams(
        camera_width_px=640, camera_height_px=480, device_rate_hz=400.0, max_trial_s=args.short_s
    )
    if not args.skip_short:
        _short(study, live, args)
    _batch(args)
    return 0


def _short(study, live, args) -> None:
    a, b = short_trial(study), short_trial(live)
    print(f"\n1. one E1 trial, {args.short_s:.0f} s of sim time, one process")
    print(f"{'settings':<34}{'wall / sim s':>13}" + "".join(f"{s:>10}" for s in STAGES))
    for name, r in (
        (
            f"study: {study.camera_width_px}x{study.camera_height_px}, "
            f"{study.camera_rate_hz:g} Hz cam",
            a,
        ),
        ("baseline: 640x480, 10 Hz, 400 Hz dev", b),
    ):
        print(
            f"{name:<34}{r['wall_per_sim_s']:>13.3f}"
            + "".join(f"{100 * r['split'][s]:>9.1f}%" for s in STAGES)
        )
    print(
        f"speed-up of the study settings over the baseline: "
        f"{b['wall_per_sim_s'] / a['wall_per_sim_s']:.2f}x"
    )


def _batch(args) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        specs = trial_specs(args.subjects, 1)
        t0 = time.monotonic()
        settings = LockstepParams(
            camera_width_px=STUDY_CAMERA[0],
            camera_height_px=STUDY_CAMERA[1],
            camera_rate_hz=args.camera_rate_hz,
        )
        info = run_trials(specs, settings, Path(tmp), args.workers, quiet=True)
        wall = time.monotonic() - t0
        trials = load_trials(Path(tmp))
    sims = [t["metrics"]["sim_time_s"] for t in trials]
    per_min = len(trials) / wall * 60
    stage = info["stage_s"]
    busy = sum(stage.get(k, 0.0) for k in STAGES) or 1.0
    print(
        f"\n2. {len(trials)} full trials ({args.subjects} subject(s) x E1, E2 x AMGPF, GPF, "
        f"LH) with {args.workers} workers, camera {args.camera_rate_hz:g} Hz"
    )
    from bench.report import Column, Report, Value

    rep = Report("bench_study", args)
    projected = 24 / per_min
    done = sum(t["metrics"]["completed"] for t in trials)
    table = rep.table("full trials", [Column("what", width=28), Column("value", width=8), "unit"])
    table.row("wall", Value(wall / 60, ".1f"), "min")
    table.row("trials per minute", Value(per_min, ".2f"), "")
    table.row("mean sim time per trial", Value(sum(sims) / len(sims), ".1f"), "s")
    table.row("completed (goal)", Value(done, "d", f" / {len(trials)}"), "trials")
    for k in STAGES:
        table.row(f"worker time: {k}", Value(100 * stage.get(k, 0) / busy, ".1f"), "%")
    table.row("projected 24-trial study", Value(projected, ".1f"), "min")
    table.row("projected 252-trial study", Value(252 / per_min, ".1f"), "min")
    print()
    rep.note(f"24-trial study, target < 15 min: {'PASS' if projected < 15 else 'FAIL'}")
    rep.save()


class _NoAwareness:
    """A recorder that records nothing: the baseline of section 3."""

    def step(self, *args) -> int:
        return 0

    def finish(self) -> dict:
        return {"metrics": {}, "record": {}}


def _awareness(args) -> None:
    settings = LockstepParams(
        camera_width_px=STUDY_CAMERA[0],
        camera_height_px=STUDY_CAMERA[1],
        camera_rate_hz=args.camera_rate_hz,
        max_trial_s=args.short_s,
    )
    print(
        f"\n3. awareness metrics: one E1 trial, {args.short_s:.0f} s of sim time, "
        f"{settings.camera_width_px}x{settings.camera_height_px}, one process"
    )
    print(
        f"{'mode':<12}{'variant':<16}{'wall (s)':>10}{'awareness (s)':>15}{'share':>8}"
        f"{'samples':>9}"
    )
    for mode in ("amgpf", "amgpf-gaze"):
        walls = {}
        for variant in ("baseline", "with metrics"):
            trial = LockstepTrial(TrialSpec("e1", mode, 1), settings)
            if variant == "baseline":
                trial.awareness = _NoAwareness()
            res = trial.run()
            t = res.timing_s
            walls[variant] = t["wall"]
            n = res.metrics.get("awareness_samples", 0)
            print(
                f"{mode:<12}{variant:<16}{t['wall']:>10.2f}{t['awareness']:>15.3f}"
                f"{100 * t['awareness'] / t['wall']:>7.1f}%{n:>9d}"
            )
        d = walls["with metrics"] / walls["baseline"] - 1
        share = t["awareness"] / t["wall"]
        print(
            f"{mode:<12}{'wall difference':<16}{100 * d:>+9.1f}%   timed share "
            f"{100 * share:.1f}%   target <= 5 %: {'PASS' if share <= 0.05 else 'FAIL'}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
