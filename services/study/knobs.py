"""Every study parameter a sweep (or a study) can set, by one name.

Three kinds, told apart by their prefix:

- ``<section>.<field>`` of a service config (``saliency``, ``mapper``, ``memory``,
  ``haptics``, ``device``, ``eyetracker``): the lockstep chain builds its stages from
  these, so the name is the config file's, e.g. ``haptics.gamma``, ``memory.decay_rate``.
  Only the fields the study reads (``STUDY_FIELDS``) can be set: a node's own field
  (a thread priority, a backend, a query limit) changes no trial, and a sweep over it
  is refused, naming it and saying why (``UNUSED``);
- ``settings.<field>`` of ``LockstepParams`` (``settings.camera_rate_hz``,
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
from services.study.operator import TRAIT_RANGES, SubjectParams
from services.study.pipeline import ChainParams, LockstepParams
from services.study.presets import PRESETS
from services.study.protocol import STUDY_CAMERA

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
CONFIG_SECTIONS = ("saliency", "mapper", "memory", "haptics", "device", "eyetracker")

# The fields of each section that a lockstep trial reads: the parameters of the steps its
# chain runs (SaliencyStep, MapperStep, MemoryStep, HapticsStep, DeviceStep, and in
# amgpf-gaze trials EyetrackerStep), the schedule's periods, and what the trial reads
# itself (the device's workspace and limits for the simulated Falcon and the operator).
# tests/test_study_package.py runs short trials on audited sections: a field they read
# must be here (or be one whose value the trial replaces, like haptics.mode).
STUDY_FIELDS: dict[str, tuple[str, ...]] = {
    "saliency": (
        "start_level",
        "min_map_side_px",
        "peak_floor",
        "orientation_gain",
        "gabor_wavelength_px",
        "gabor_sigma_px",
        "k_m",
        "k_d",
        "depth_min_m",
        "depth_max_m",
        "depth_min_span_m",
    ),
    "mapper": (
        "resolution_m",
        "min_height_m",
        "floor_tolerance_m",
        "max_height_m",
        "min_range_m",
        "max_ray_m",
        "max_rays",
        "log_odds_hit",
        "log_odds_miss",
        "log_odds_min",
        "log_odds_max",
        "occupied_threshold",
        "free_threshold",
        "clock_jump_back_s",
        "occupancy_source",
        "occupancy_window_m",
        "max_query_cells",  # the occupancy window's size limit
        "max_extent_m",
        "occupancy_period_s",  # the schedule's occupancy rate
    ),
    "memory": (
        "encoding_scale",
        "decay_rate",
        "step_s",
        "max_encode_dt_s",
        "resolution_m",
        "max_cells_per_update",
        "max_extent_m",
        "window_m",
        "clock_jump_back_s",
        "position_source",
        "publish_period_s",  # the schedule's attentiveness rate
    ),
    "haptics": (
        "t_safe_s",
        "d_safe_m",
        "alpha",
        "gain",
        "n",
        "gamma",
        "force_scale_n",
        "footprint_radius_m",
        "min_distance_m",
        "obstacle_radius_m",
        "occupied_threshold",
        "cap_amgpf_to_gpf",
        "odom_stale_s",
        "attentiveness_stale_s",
        "occupancy_stale_s",
        "extraction_margin_m",
    ),
    "device": (
        "deadband_m",
        "workspace_m",
        "max_linear_mps",
        "max_angular_radps",
        "max_force_n",
        "centering_stiffness_npm",
        "centering_damping_nspm",
        "z_damping_nspm",
        "repulsion_gain",
        "force_stale_s",
        "device_stale_s",
        "require_force",
        "unsafe_force_status",
    ),
    "eyetracker": (  # amgpf-gaze trials; k_m, k_d and depth_* when fuse_depth is on
        "k_m",
        "k_d",
        "depth_min_m",
        "depth_max_m",
        "depth_min_span_m",
        "confidence_min",
        "fovea_sigma_deg",
        "gaze_timeout_s",
        "fuse_depth",
    ),
}
_RATE = "the lockstep's device, haptics and hand run at settings.device_rate_hz"
_HAND = "the lockstep's hand is the subject's (operator.hand_stiffness_npm, ...)"
_HW = "a hardware backend's; the lockstep's device is the simulated Falcon"
_GAZE = "a gaze source of the node; the lockstep's gaze is the simulated operator's"
# Every other field, and why a trial does not read it.
UNUSED: dict[str, dict[str, str]] = {
    "saliency": {},
    "mapper": {
        "base_T_camera": "the lockstep gives the mapper each frame's camera pose",
        "odom_gap_max_s": "the lockstep gives the mapper each frame's camera pose",
        "join_timeout_s": "the node's join of frames and saliency maps",
        "join_buffer": "the node's join of frames and saliency maps",
        "saliency_source": "the node's subscription filter",
    },
    "memory": {
        "snapshot_path": "the node's persistence",
        "snapshot_period_s": "the node's persistence",
        "max_query_cells": "the node's replies to get queries",
    },
    "haptics": {
        "mode": "each trial's system sets it (the study's modes)",
        "rate_hz": _RATE,
        "realtime_priority": "the node's thread priority",
    },
    "device": {
        "backend": "the lockstep's device is the simulated Falcon",
        "rate_hz": _RATE,
        "cmd_rate_hz": _RATE,
        "sim_script": "the sim backend's scripted hand; the lockstep's is the operator",
        "sim_replay_path": "the sim backend's scripted hand; the lockstep's is the operator",
        "sim_loop": "the sim backend's scripted hand; the lockstep's is the operator",
        "hand_stiffness_npm": _HAND,
        "hand_damping_nspm": _HAND,
        "hand_mass_kg": _HAND,
        "nifalcon_index": _HW,
        "nifalcon_firmware": _HW,
        "nifalcon_library": _HW,
        "nifalcon_z_center_m": _HW,
        "nifalcon_axis_signs": _HW,
        "keyboard_readout_hz": _HW,
        "realtime_priority": "the node's thread priority",
    },
    "eyetracker": {
        f: _GAZE
        for f in (
            "source",
            "csv_path",
            "csv_loop",
            "pupil_address",
            "pupil_port",
            "surface_name",
            "sim_rate_hz",
            "sim_period_s",
            "sim_blink_every_s",
            "sim_blink_s",
        )
    },
}


def canonical(name: str) -> str:
    """The full name of a parameter (aliases resolved); ValueError if there is none, or if
    the study does not use it (a sweep over it would run trials that all equal)."""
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
    if head in CONFIG_SECTIONS and tail not in STUDY_FIELDS[head]:
        why = UNUSED[head].get(tail, "no step of the lockstep chain reads it")
        raise ValueError(
            f"study parameter {full!r} is not used by the lockstep study ({why}): "
            "every trial would be the same"
        )
    return full


def _owner(head: str, name: str):
    if head == "settings":
        return LockstepParams
    if head == "operator":
        return SubjectParams
    if head in CONFIG_SECTIONS:
        return type(getattr(ChainParams(), head))
    raise ValueError(f"unknown study parameter {name!r}: no section {head!r}")


def default(name: str):
    """The value the study uses when nothing overrides ``name`` (the paper's where it has
    one); for an operator trait, its (lo, hi) range."""
    full = canonical(name)
    if full == "camera":
        return f"{STUDY_CAMERA[0]}x{STUDY_CAMERA[1]}"
    head, _, tail = full.partition(".")
    if head == "settings":
        return PRESETS["paper"].get(tail, getattr(LockstepParams(), tail))
    if head == "operator":
        return TRAIT_RANGES[tail][0] if tail in TRAIT_RANGES else None
    return getattr(getattr(ChainParams(), head), tail)


def normalise(overrides) -> tuple:
    """((full name, value), ...) sorted, from a dict or pairs; checked."""
    items = overrides.items() if isinstance(overrides, dict) else overrides
    out = {canonical(k): v for k, v in items}
    out = tuple(sorted(out.items()))
    check(out)
    return out


def check(overrides: tuple) -> None:
    """Build everything the overrides touch once, so a bad value fails now."""
    apply_settings(LockstepParams(), overrides)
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
    """(ChainParams, SubjectParams or None) for a trial of ``spec`` with ``overrides``;
    None when no operator trait is overridden (the trial draws its subject as usual)."""
    cfg = ChainParams()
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
