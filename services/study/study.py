"""``ame study``: the paper's protocol with simulated operators, in lockstep.

Every subject runs AMGPF, GPF and LH in E1 and E2, twice each (12 trials a
subject, as in the paper; ``protocol.py``). Trials run faster than real time in
worker processes (spawned, each with its own MuJoCo context) or as Ray tasks
(``--executor ray``, ``executors.py``). Each finished trial is written to
``<out>/trials/<key>.json`` at once, so an interrupted study resumes where it
stopped: run the same command again.

The analysis follows the paper (``analysis.py``): per subject, the mean of each
metric over the subject's trials with a system; one-way repeated-measures ANOVA
over the three systems; Holm-corrected paired t-tests as post-hoc comparisons. A
one-subject study reports its means and says that no ANOVA is possible. The report
(``tables.py``) puts the paper's Table I beside it.

The command line only: the protocol, the design, the executors, the analysis and
the report each have their module.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.study.analysis import analyse
from services.study.design import load_trials, trial_specs
from services.study.executors import add_executor_args, executor_from_args, run_trials
from services.study.pipeline import PipelineSettings
from services.study.presets import OPTION_KEYS, PRESETS, study_options
from services.study.protocol import ALL_MODES, ENVS, MAX_TRIAL_S, STUDY_CAMERA, STUDY_CAMERA_RATE_HZ
from services.study.tables import record_run, write_report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="ame study", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default=None,
        help="paper: 21 subjects, 320x240, AME at 10 Hz (252 trials); quick: a "
        "6-trial smoke run. Options given here override the preset's",
    )
    p.add_argument(
        "--subjects", type=int, default=None, help="simulated subjects (default 8; paper preset 21)"
    )
    p.add_argument("--reps", type=int, default=None, help="repetitions per system and env")
    p.add_argument("--envs", nargs="+", default=None, choices=ENVS)
    p.add_argument(
        "--modes",
        nargs="+",
        default=None,
        choices=ALL_MODES,
        help="systems (default the paper's three; amgpf-gaze: AMGPF driven by "
        "the simulated operator's gaze)",
    )
    p.add_argument("--out", default="reports/study", help="output folder (resumes if present)")
    add_executor_args(p)
    cam = f"{STUDY_CAMERA[0]}x{STUDY_CAMERA[1]}"
    p.add_argument("--camera", default=None, help=f"render size WxH (default {cam})")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="draw the subjects (and their trial orders) from this seed; the "
        "default keeps the usual subjects",
    )
    p.add_argument(
        "--camera-rate-hz",
        type=float,
        default=None,
        help="camera, saliency, mapping and memory rate in the lockstep "
        f"(default {STUDY_CAMERA_RATE_HZ:g}; the paper's AME ran at 10)",
    )
    p.add_argument(
        "--max-trial-s", type=float, default=None, help=f"trial time limit ({MAX_TRIAL_S:g})"
    )
    args = p.parse_args(argv)
    opt = study_options(
        args.preset,
        {k: getattr(args, k) for k in OPTION_KEYS},
    )
    if opt["subjects"] < 1 or opt["reps"] < 1:
        p.error("--subjects and --reps must be >= 1")
    try:
        w, h = (int(v) for v in opt["camera"].lower().split("x"))
        settings = PipelineSettings(
            camera_width_px=w,
            camera_height_px=h,
            camera_rate_hz=opt["camera_rate_hz"],
            max_trial_s=opt["max_trial_s"],
        )
    except ValueError:
        p.error(f"--camera must look like 160x120 (got {opt['camera']!r})")
    executor = executor_from_args(p, args)
    out = Path(args.out)
    specs = trial_specs(
        opt["subjects"], opt["reps"], opt["envs"], opt["modes"], study_seed=args.seed
    )
    print(
        f"ame study: {len(specs)} trials ({opt['subjects']} subjects x {len(opt['envs'])} "
        f"envs x {opt['reps']} reps x {len(opt['modes'])} systems) on {executor.describe} "
        f"-> {out}",
        file=sys.stderr,
    )
    try:
        info = run_trials(specs, settings, out, args.workers, executor=executor)
    except KeyboardInterrupt:
        print("\name study: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    if info["new_trials"]:
        record_run(out, info | {"executor": executor.describe}, settings)
    keys = {s.key for s in specs}
    trials = [t for t in load_trials(out) if t["spec"]["key"] in keys]
    if not trials:
        print("ame study: no trial finished; nothing to report", file=sys.stderr)
        return 1
    analysis = analyse(trials, opt["modes"])
    report = write_report(out, analysis, info, settings, opt["modes"])
    why = sorted({e["no_anova"] for e in analysis["metrics"].values() if e.get("no_anova")})
    if why:
        print(f"ame study: {'; '.join(why)}; the report has the means only", file=sys.stderr)
    print(f"ame study: report at {report}")
    if info["failed"]:
        print(
            f"ame study: {len(info['failed'])} trial(s) FAILED (listed in "
            f"{out / 'failed.json'}); the report leaves them out. Run the same command "
            "again to retry them.",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
