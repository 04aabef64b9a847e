"""Every study parameter a sweep (or a study) can set, by one name.

Three kinds, told apart by their prefix:

- ``<section>.<field>`` of a service config (``saliency``, ``mapper``, ``memory``,
  ``haptics``, ``device``): the lockstep chain builds its stages from these, so the
  name is the config file's, e.g. ``haptics.gamma``, ``memory.decay_rate``;
- ``settings.<field>`` of ``PipelineSettings`` (``settings.camera_rate_hz``,
  ``settings.camera_width_px``; ``camera`` takes ``"WxH"`` and sets both);
- ``operator.<trait>`` of ``SubjectParams``: every subject gets that value for the
  trait instead of drawing it from its range (``operator.TRAIT_RANGES``).

The paper's symbols are aliases: ``gamma``, ``n`` (haptics), ``c``, ``D`` (memory),
``k_m``, ``k_d`` (saliency), ``force_scale`` (``haptics.force_scale_n``), ``camera_rate``.
An override's value is checked where the dataclass checks it (``ValueError`` with the
field's name) when the sweep is loaded, before any trial runs.
"""

from __future__ import annotations

import dataclasses

from services.sim.render import SimCameraParams

ALIASES = {
    "gamma": "haptics.gamma",
    "n": "haptics.n",
    "c": "memory.encoding_scale",
    "D": "memory.decay_rate",
    "k_m": "saliency.k_m",
    "k_d": "saliency.k_d",
    "force_scale": "haptics.force_scale_n",
    "force_scale_n": "haptics.force_scale_n",
    "camera_rate": "settings.camera_rate_hz",
    "camera_rate_hz": "settings.camera_rate_hz",
}
# the short name tables and figures show for a full name
SYMBOLS = {
    "haptics.gamma": "gamma",
    "haptics.n": "n",
    "memory.encoding_scale": "c",
    "memory.decay_rate": "D",
    "saliency.k_m": "k_m",
    "saliency.k_d": "k_d",
    "haptics.force_scale_n": "force_scale",
    "settings.camera_rate_hz": "camera_rate",
}
CONFIG_SECTIONS = ("saliency", "mapper", "memory", "haptics", "device")


def canonical(name: str) -> str:
    """The full name of a parameter (aliases resolved); ValueError if there is none."""
    full = ALIASES.get(name, name)
    if full == "camera":
        return full
    head, _, tail = full.partition(".")
    if not tail:
        raise ValueError(
            f"unknown study parameter {name!r}: use section.field "
            f"(sections {list(CONFIG_SECTIONS)}, settings, operator) or one "
            f"of {sorted(ALIASES)}"
        )
    fields = {f.name for f in dataclasses.fields(_owner(head, name))}
    if tail not in fields:
        raise ValueError(f"unknown study parameter {name!r}: {head} has no field {tail!r}")
    return full


def _owner(head: str, name: str):
    from services.study.operator import SubjectParams
    from services.study.pipeline import Configs, PipelineSettings

    if head == "settings":
        return PipelineSettings
    if head == "operator":
        return SubjectParams
    if head in CONFIG_SECTIONS:
        return type(getattr(Configs(), head))
    raise ValueError(f"unknown study parameter {name!r}: no section {head!r}")


def default(name: str):
    """The value the study uses when nothing overrides ``name`` (the paper's where it has
    one); for an operator trait, its (lo, hi) range."""
    from services.study.operator import TRAIT_RANGES
    from services.study.pipeline import Configs, PipelineSettings

    full = canonical(name)
    if full == "camera":
        from services.study.study import STUDY_CAMERA

        return f"{STUDY_CAMERA[0]}x{STUDY_CAMERA[1]}"
    head, _, tail = full.partition(".")
    if head == "settings":
        from services.study.presets import PRESETS

        paper = PRESETS["paper"]
        return paper.get(tail, getattr(PipelineSettings(), tail))
    if head == "operator":
        return TRAIT_RANGES[tail][0] if tail in TRAIT_RANGES else None
    return getattr(getattr(Configs(), head), tail)


def normalise(overrides) -> tuple:
    """((full name, value), ...) sorted, from a dict or pairs; checked."""
    items = overrides.items() if isinstance(overrides, dict) else overrides
    out = {canonical(k): v for k, v in items}
    out = tuple(sorted(out.items()))
    check(out)
    return out


def check(overrides: tuple) -> None:
    """Build everything the overrides touch once, so a bad value fails now."""
    from services.study.pipeline import PipelineSettings

    apply_settings(PipelineSettings(), overrides)
    resolve(overrides, None)


def apply_settings(settings, overrides: tuple):
    """``settings`` with the ``settings.*`` and ``camera`` overrides applied."""
    changes = {}
    for name, value in overrides:
        if name == "camera":
            try:
                w, h = (int(v) for v in str(value).lower().split("x"))
            except ValueError as e:
                raise ValueError(f"camera must look like 320x240 (got {value!r})") from e
            changes |= {"camera_width_px": w, "camera_height_px": h}
        elif name.startswith("settings."):
            changes[name.partition(".")[2]] = value
    if not changes:
        return settings
    out = dataclasses.replace(settings, **changes)
    # the camera size within the simulator's own limits (sim.width_px, sim.height_px)
    SimCameraParams(width_px=out.camera_width_px, height_px=out.camera_height_px)
    if not out.camera_rate_hz > 0:
        raise ValueError(f"bad pipeline settings {changes}")
    return out


def resolve(overrides: tuple, spec):
    """(Configs, SubjectParams or None) for a trial of ``spec`` with ``overrides``;
    None when no operator trait is overridden (the trial draws its subject as usual)."""
    from services.study.operator import SubjectParams
    from services.study.pipeline import Configs

    cfg = Configs()
    traits = {}
    per_section: dict[str, dict] = {}
    for name, value in overrides:
        head, _, tail = name.partition(".")
        if head in CONFIG_SECTIONS:
            per_section.setdefault(head, {})[tail] = value
        elif head == "operator":
            traits[tail] = value
    for head, changes in per_section.items():
        setattr(cfg, head, dataclasses.replace(getattr(cfg, head), **changes))
    subject = None
    if traits:
        base = (
            SubjectParams.from_seed(spec.subject, spec.study_seed)
            if spec is not None
            else SubjectParams()
        )
        subject = dataclasses.replace(base, **traits)
    return cfg, subject
