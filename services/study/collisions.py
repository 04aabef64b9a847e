"""Where collisions happen: each collision by what it hit and the operator's phase.

The simulator says what a collision hit (``services/sim/trial.py``: ``target``,
``behind_area`` or ``other``); the lockstep adds the simulated operator's phase at that
moment (:func:`with_phase`). :func:`place` puts each collision in one of five places, the
obstacle first, then the manoeuvre:

- ``target``: the working area's own obstacle (workstation, shelf);
- ``behind_area``: the obstacle the course places behind a working area;
- anything else, by the operator's phase: ``travel`` (travel, to_goal), ``approach``
  (approach, align, hold: at or near an area) or ``backout`` (the blind back-out after a
  dwell, or backing up when stuck, ``unstick``).

:func:`collision_split` aggregates them per system. Pure Python: no simulator here.
"""

from __future__ import annotations

PLACES = ("travel", "approach", "backout", "target", "behind_area")
PLACE_LABELS = {
    "travel": "elsewhere, travelling",
    "approach": "elsewhere, approaching or at an area",
    "backout": "elsewhere, backing out or unsticking",
    "target": "on the target itself",
    "behind_area": "on the obstacle behind an area",
}
PHASE_PLACE = {
    "travel": "travel",
    "to_goal": "travel",
    "done": "travel",
    "approach": "approach",
    "align": "approach",
    "hold": "approach",
    "backout": "backout",
    "unstick": "backout",
}
UNKNOWN = "unknown"  # a record without the phase or the obstacle's role


def with_phase(event: dict, phase: str) -> dict:
    """``event`` (a simulator event as a dict) with the operator's ``phase`` added to its
    data when it is a collision; other events unchanged. Returns the same dict."""
    if event.get("kind") == "collision":
        event["data"]["phase"] = phase
    return event


def place(hit: str | None, phase: str | None) -> str:
    """One of ``PLACES`` (or ``UNKNOWN``) for a collision with ``hit`` in ``phase``."""
    if hit in ("target", "behind_area"):
        return hit
    if hit is None or phase is None:
        return UNKNOWN
    return PHASE_PLACE.get(phase, UNKNOWN)


def events_of(record: dict) -> list[dict]:
    """A trial's collisions, each ``{t_s, obstacle, hit, area, phase, x, y}``: a compact
    record's ``collision_events`` (``records.py``), or those of a full record's events
    (``hit`` and ``phase`` None where the record predates them)."""
    if "collision_events" in record:
        return record["collision_events"]
    out = []
    for e in record.get("events", []):
        if e.get("kind") == "collision":
            d = e["data"]
            out.append(
                {"t_s": e["stamp_s"], "obstacle": d["obstacle"]}
                | {k: d.get(k) for k in ("hit", "area", "phase", "x", "y")}
            )
    return out


def collision_split(trials: list[dict], modes) -> dict:
    """Per system: trials, collisions in all, by place (count and mean per trial) and
    by what was hit and the operator's phase (:func:`events_of` each trial)."""
    out: dict[str, dict] = {}
    for m in modes:
        ts = [t for t in trials if t["spec"]["mode"] == m]
        if not ts:
            continue
        by_place = dict.fromkeys(PLACES, 0)
        by_hit_phase: dict[str, dict[str, int]] = {}
        for t in ts:
            for c in events_of(t):
                where = place(c.get("hit"), c.get("phase"))
                by_place[where] = by_place.get(where, 0) + 1
                row = by_hit_phase.setdefault(c.get("hit") or UNKNOWN, {})
                ph = c.get("phase") or UNKNOWN
                row[ph] = row.get(ph, 0) + 1
        out[m] = {
            "trials": len(ts),
            "total": sum(by_place.values()),
            "by_place": by_place,
            "per_trial": {k: v / len(ts) for k, v in by_place.items()},
            "by_hit_phase": by_hit_phase,
        }
    return out
