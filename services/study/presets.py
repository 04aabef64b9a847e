"""Named study settings: ``ame study --preset paper`` and ``--preset quick``.

A preset fills in what the command line leaves unset; an option given on the
command line wins over the preset.

- ``paper``: the paper's protocol and rates (``protocol.py``): 21 subjects x 2
  environments x 2 repetitions x 3 systems (252 trials), AME (camera, saliency,
  mapping, memory) at 10 Hz, rendered at 320x240 (the study-fidelity choice,
  ``docs/study.md``, "Render size"), the 420 s trial limit.
- ``quick``: a smoke run of a few minutes: 2 subjects, E1 only, one repetition
  (6 trials), 160x120, trials stopped after 30 s of sim time.
"""

from __future__ import annotations

from services.study.protocol import (
    ENVS,
    MAX_TRIAL_S,
    MODES,
    PAPER_SUBJECTS,
    REPS,
    STUDY_CAMERA,
    STUDY_CAMERA_RATE_HZ,
)

PRESETS: dict[str, dict] = {
    "paper": {
        "subjects": PAPER_SUBJECTS,
        "reps": REPS,
        "envs": list(ENVS),
        "modes": list(MODES),
        "camera": f"{STUDY_CAMERA[0]}x{STUDY_CAMERA[1]}",
        "camera_rate_hz": STUDY_CAMERA_RATE_HZ,
        "max_trial_s": MAX_TRIAL_S,
    },
    "quick": {
        "subjects": 2,
        "reps": 1,
        "envs": ["e1"],
        "modes": list(MODES),
        "camera": "160x120",
        "camera_rate_hz": 10.0,
        "max_trial_s": 30.0,
    },
}
# without --preset: what `ame study` has always run (8 subjects, otherwise the paper's)
DEFAULTS: dict = PRESETS["paper"] | {"subjects": 8}
# the options a preset sets: what `ame study` and a sweep file's `study` section give
OPTION_KEYS: tuple[str, ...] = tuple(PRESETS["paper"])


def study_options(preset: str | None, given: dict) -> dict:
    """The preset's options (or the defaults) with the ones given (not None) on top."""
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)} (got {preset!r})")
    base = dict(PRESETS[preset] if preset else DEFAULTS)
    return base | {k: v for k, v in given.items() if v is not None}
