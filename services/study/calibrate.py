"""``ame calibrate``: the force scale from the system's own maps, closed loop.

The paper states one thing about the strength of its haptics: "when the robot is
in the middle of the working areas, we find that vanilla GPF produces
approximately 10 N". What GPF gives there depends on what the mapper marks
occupied, so the scale is measured on the maps the system builds, not set by
hand:

1. simulated subjects drive every environment under LH (the control condition:
   no repulsion, so the haptics cannot change the path the map is built from),
   through the study's lockstep chain at the study's camera size and rate; the
   mapper builds the occupancy map from the camera as they go;
2. at the end of each trial, on that trial's map, the unclamped |GPF| is
   evaluated with the robot at rest at each working-area centre
   (``pipeline.gpf_at_area_centres``);
3. ``force_scale_n`` (the force is proportional to it) is set so that the mean
   over all areas is ``--target-n`` (10 N).

The result is written to ``services/study/calibration.json`` (``--write``); the
haptics default ``HapticsConfig.force_scale_n`` must hold the same value, and
``tests/test_study_calibration.py`` fails when a cheap re-measurement drifts more
than 20 % from the committed one. Run it again whenever the mapper, saliency, the
renderer or the environments change.

The same LH trials also give LH's average rendered force, speed and distance,
which the centring spring-damper, the operator's cruise speed and the courses'
length are set from (the paper: 2.40 N, 0.366 m/s, 53.5 m); they are printed
beside the paper's values.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from services.haptics.config import HapticsConfig
from services.study.executors import worker_environment
from services.study.pipeline import LockstepParams, LockstepTrial, TrialSpec
from services.study.protocol import ENVS, STUDY_CAMERA, STUDY_CAMERA_RATE_HZ

CALIBRATION_PATH = Path(__file__).resolve().parent / "calibration.json"
PAPER_LH = {"average_force_n": 2.40, "average_speed_mps": 0.366, "distance_m": 53.54}


def load_calibration(path: Path = CALIBRATION_PATH) -> dict:
    return json.loads(Path(path).read_text())


def _one(args):
    spec, settings = args
    t = LockstepTrial(spec, settings)
    res = t.run()
    scale = t.cfg.haptics.force_scale_n
    m = res.metrics
    return {
        "env": spec.env,
        "subject": spec.subject,
        "force_scale_n": scale,
        "per_area_unit": {k: v / scale for k, v in m["gpf_at_areas_n"].items()},
        "lh": {
            k: m[k]
            for k in (
                "average_force_n",
                "average_speed_mps",
                "distance_m",
                "completion_time_s",
                "collisions",
                "completed",
            )
        },
    }


def measure(envs, subjects, settings, workers: int = 2) -> list[dict]:
    specs = [TrialSpec(env, "lh", s) for s in subjects for env in envs]
    if workers <= 1:
        return [_one((s, settings)) for s in specs]
    with worker_environment(), mp.get_context("spawn").Pool(min(workers, len(specs))) as pool:
        return pool.map(_one, [(s, settings) for s in specs])


def summarise(runs: list[dict], target_n: float) -> dict:
    per_area: dict[str, list[float]] = {}
    for r in runs:
        for k, v in r["per_area_unit"].items():
            per_area.setdefault(f"{r['env']}/{k}", []).append(v)
    unit = {k: float(np.mean(v)) for k, v in per_area.items()}
    mean_unit = float(np.mean(list(unit.values())))
    scale = target_n / mean_unit
    lh = {k: float(np.mean([r["lh"][k] for r in runs])) for k in PAPER_LH}
    return {
        "force_scale_n": round(scale, 2),
        "target_n": target_n,
        "gpf_per_unit_scale": {k: round(v, 5) for k, v in unit.items()},
        "gpf_at_areas_n": {k: round(v * scale, 2) for k, v in unit.items()},
        "lh": lh,
        "trials": runs,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="ame calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("--subjects", type=int, default=2, help="simulated subjects (default 2)")
    p.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    p.add_argument(
        "--target-n",
        type=float,
        default=10.0,
        help="mean unclamped GPF at the working-area centres (paper: ~10 N)",
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--write",
        action="store_true",
        help=f"write the result to {CALIBRATION_PATH.name} (then set "
        "HapticsConfig.force_scale_n to the same value)",
    )
    args = p.parse_args(argv)
    if not (args.target_n > 0 and args.subjects >= 1):
        p.error("--target-n must be > 0 and --subjects >= 1")
    w, h = STUDY_CAMERA
    settings = LockstepParams(
        camera_width_px=w, camera_height_px=h, camera_rate_hz=STUDY_CAMERA_RATE_HZ
    )
    t0 = time.monotonic()
    runs = measure(args.envs, range(1, args.subjects + 1), settings, args.workers)
    out = summarise(runs, args.target_n)
    out |= {
        "camera": f"{w}x{h}",
        "camera_rate_hz": STUDY_CAMERA_RATE_HZ,
        "mode": "lh",
        "subjects": args.subjects,
        "envs": args.envs,
        "measured_unix_s": round(time.time()),
        "wall_s": round(time.monotonic() - t0, 1),
    }
    print(f"{'area':<28} {'GPF/scale':>10} {'GPF at new scale (N)':>22}")
    for k, v in out["gpf_per_unit_scale"].items():
        print(f"{k:<28} {v:>10.4f} {out['gpf_at_areas_n'][k]:>22.2f}")
    print(
        f"\nforce_scale_n = {out['force_scale_n']} N (mean over {len(out['gpf_per_unit_scale'])}"
        f" areas: {args.target_n:g} N)"
    )
    print("\nLH on the same trials (paper's LH beside it):")
    for k, v in out["lh"].items():
        print(f"  {k:<20} {v:8.3f}   paper {PAPER_LH[k]}")
    try:
        old = load_calibration()["force_scale_n"]
        drift = 100 * (out["force_scale_n"] / old - 1)
        print(f"\ncommitted force_scale_n = {old} N: drift {drift:+.1f} %")
    except (OSError, KeyError, json.JSONDecodeError):
        pass
    if abs(HapticsConfig().force_scale_n - out["force_scale_n"]) > 0.01 * out["force_scale_n"]:
        print(
            f"note: HapticsConfig.force_scale_n is {HapticsConfig().force_scale_n}", file=sys.stderr
        )
    if args.write:
        CALIBRATION_PATH.write_text(json.dumps(out, indent=1) + "\n")
        print(f"written to {CALIBRATION_PATH}")
    return 0


def drift_check_settings(settings):
    """The cheap re-measurement the drift test uses: E1, subject 1, until the first
    working area is done (about 40 s of trial), at the study's camera settings."""
    return replace(settings, max_trial_s=45.0)


if __name__ == "__main__":
    raise SystemExit(main())
