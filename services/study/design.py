"""The study's design: which trials it has, subject by subject, and which are recorded.

A study is ``subjects`` simulated subjects (``first_subject`` on), each running every
system in every environment ``reps`` times in its own trial order
(:func:`services.study.protocol.trial_order`). Each finished trial is a record at
``<out>/trials/<key>.json`` (written by ``executors.drive``), so the same design run
again resumes where it stopped.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from services.study.pipeline import TrialSpec
from services.study.protocol import ENVS, MODES, REPS, trial_order


def trial_specs(
    subjects: int,
    reps: int = REPS,
    envs=ENVS,
    modes=MODES,
    first_subject: int = 1,
    study_seed: int | None = None,
) -> list[TrialSpec]:
    """Every trial of the study, subject by subject, each subject's in its trial order."""
    specs = []
    for s in range(first_subject, first_subject + subjects):
        for k, (env, mode, r) in enumerate(trial_order(s, envs, modes, reps, study_seed)):
            specs.append(TrialSpec(env, mode, s, r, study_seed=study_seed, order=k))
    return specs


def load_trials(out_dir: Path) -> list[dict]:
    """The trial records in ``out_dir/trials`` (an unreadable one is skipped, said so)."""
    trials = []
    for p in sorted((Path(out_dir) / "trials").glob("*.json")):
        try:
            trials.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            print(f"ame study: ignoring unreadable {p}", file=sys.stderr)
    return trials
