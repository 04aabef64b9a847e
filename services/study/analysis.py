"""The study's analysis: Table I from the trial records, and the per-system extras.

As in the paper: per subject, the mean of each metric over the subject's trials with a
system; a one-way repeated-measures ANOVA over the systems; Holm-corrected paired
t-tests as post-hoc comparisons (``stats.py``). With one subject (or one system) there
is nothing to test: the means are reported and ``no_anova`` says why.

TLX cannot be simulated. Its proxy here is **control contention**: the impulse
(N s per trial, and N on average) of the repulsive force component that opposes
the direction the operator means to move the handle. It is zero when the
haptics agree with the operator or are silent, and grows when the system fights
an intended approach, which is what the paper's TLX difference is about.
"""

from __future__ import annotations

import math

import numpy as np

from services.study.collisions import collision_split
from services.study.protocol import MODES
from services.study.stats import analyse_metrics, distance_over_time, mean_sem

# (key in a trial's metrics, label, which way is better)
METRICS = [
    ("completion_time_s", "Completion time (s)", "down"),
    ("collisions", "Collisions", "down"),
    ("distance_m", "Total distance (m)", "down"),
    ("average_speed_mps", "Average speed (m/s)", "up"),
    ("contention_n", "Contention, TLX proxy (N)", "down"),
    ("average_force_n", "Average force (N)", "down"),
]
AWARENESS = [
    ("awareness_auc", 'ROC AUC of m for "operator remembers it"', "up"),
    ("unsafe_softening", "unsafe softening: m > 0.5, not known", "down"),
    ("missed_softening", "missed softening: m < 0.2, known, within 1 m", "down"),
]


def analyse(trials: list[dict], modes=MODES) -> dict:
    """Table I from trial records (``stats.metric_entry`` per metric: means and SEMs
    over subjects and over trials, both SDs, the ANOVA with its Greenhouse-Geisser
    correction and the post-hoc tests), then the per-system extras.

    A metric gets an ANOVA and post-hoc tests when at least 2 subjects ran every
    system and there are 2 systems or more; otherwise its entry's ``no_anova`` says
    why not (``stats.no_anova_reason``), and only the means are there."""
    modes = list(modes)
    subjects = sorted({t["spec"]["subject"] for t in trials})
    out: dict = {"n_subjects": len(subjects), "n_trials": len(trials)}
    out["metrics"] = analyse_metrics(trials, [k for k, _l, _b in METRICS], modes)
    out["distance_over_time_mps"] = distance_over_time(trials, modes)
    done = [t for t in trials if t["metrics"]["completed"]]
    out["completed_trials"] = len(done)
    out |= by_system(trials, modes)
    out["collisions_by_place"] = collision_split(trials, modes)
    by: dict[str, dict[str, tuple[int, int]]] = {}
    for t in trials:
        env, mode = t["spec"]["env"], t["spec"]["mode"]
        ok, n = by.setdefault(env, {}).get(mode, (0, 0))
        by[env][mode] = (ok + bool(t["metrics"]["completed"]), n + 1)
    out["completion_by_env_mode"] = by
    return out


def by_system(trials: list[dict], modes=MODES) -> dict:
    """Per system: time-limit trials, the device clamp, GPF at the working-area centres,
    completion time over finished trials and with unfinished ones at the limit."""
    out: dict[str, dict] = {
        "timeouts": {},
        "force_clamped_fraction": {},
        "gpf_at_area_centres_n": {},
        "gpf_over_clamp_fraction": {},
        "unfinished_by_env": {},
        "completion_time_finished_s": {},
        "completion_time_with_limit_s": {},
    }
    for m in modes:
        ts = [t for t in trials if t["spec"]["mode"] == m]
        if not ts:
            continue
        met = [t["metrics"] for t in ts]
        out["timeouts"][m] = int(sum(bool(x.get("timed_out")) for x in met))
        for key in ("force_clamped_fraction", "gpf_at_area_centres_n", "gpf_over_clamp_fraction"):
            vals = [x[key] for x in met if key in x]
            out[key][m] = float(np.mean(vals)) if vals else math.nan
        out["unfinished_by_env"][m] = {
            env: int(sum(not t["metrics"]["completed"] for t in ts if t["spec"]["env"] == env))
            for env in sorted({t["spec"]["env"] for t in ts})
        }
        _awareness_by_system(out, m, ts)
        ratio = _repulsion_over_gpf(ts)
        if ratio:
            out.setdefault("repulsion_over_gpf", {})[m] = ratio
        out["completion_time_finished_s"][m] = mean_sem(
            [x["completion_time_s"] for x in met if x["completed"]]
        )
        out["completion_time_with_limit_s"][m] = mean_sem(
            [
                x["completion_time_s"]
                if x["completed"]
                else max(x["completion_time_s"], x.get("max_trial_s", 0.0))
                for x in met
            ]
        )
    return out


def _awareness_by_system(out: dict, mode: str, ts: list[dict]) -> None:
    """Awareness metrics of one system: mean +- SEM over trials, overall and by env, and
    the calibration table pooled over its trials (services/study/awareness.py)."""
    ts = [t for t in ts if "awareness_samples" in t["metrics"]]
    if not ts:
        return
    for key, _label, _better in AWARENESS:
        out.setdefault(key, {})[mode] = mean_sem([t["metrics"][key] for t in ts])
        for env in sorted({t["spec"]["env"] for t in ts}):
            out.setdefault("awareness_by_env", {}).setdefault(mode, {}).setdefault(env, {})[key] = (
                mean_sem([t["metrics"][key] for t in ts if t["spec"]["env"] == env])
            )
    bins = None
    for t in ts:
        cal = t["metrics"].get("awareness_calibration") or []
        if bins is None:
            bins = [dict(b) for b in cal]
        else:
            for b, c in zip(bins, cal, strict=True):
                b["n"] += c["n"]
                b["known"] += c["known"]
    out.setdefault("awareness_calibration", {})[mode] = bins or []
    out.setdefault("awareness_samples", {})[mode] = int(
        sum(t["metrics"]["awareness_samples"] for t in ts)
    )


PHASES = ("travel", "approach", "align", "hold", "backout", "to_goal")


def repulsion_sums(trace: dict) -> dict[str, list[float]]:
    """``{phase: [sum |rendered repulsion|, sum |GPF|]}`` over a trial's 10 Hz trace, over
    the whole trial (``all``) and by the operator's phase; {} without a force trace. What
    a compact record keeps of the trace (``records.py``)."""
    if not trace.get("fx") or "phase" not in trace:
        return {}
    f = np.hypot(trace["fx"], trace["fy"])
    g = np.hypot(trace["fx_gpf"], trace["fy_gpf"])
    phases = np.asarray(trace["phase"])
    out = {}
    for name, sel in [("all", np.ones(len(f), bool))] + [(ph, phases == ph) for ph in PHASES]:
        out[name] = [float(f[sel].sum()), float(g[sel].sum())]
    return out


def _repulsion_over_gpf(trials: list[dict]) -> dict:
    """Mean |rendered repulsion| over mean |GPF| at the same instants (10 Hz trace), over
    whole trials and by the operator's phase: where AMGPF softens GPF and where not.
    From each record's ``repulsion_by_phase`` (a compact record) or its trace."""
    num: dict[str, float] = {}
    den: dict[str, float] = {}
    for t in trials:
        sums = t["repulsion_by_phase"] if "repulsion_by_phase" in t else None
        for name, (f, g) in (sums or repulsion_sums(t.get("trace") or {})).items():
            num[name] = num.get(name, 0.0) + f
            den[name] = den.get(name, 0.0) + g
    return {k: num[k] / den[k] for k in num if den[k] > 0}
