"""``ame study``: the paper's protocol with simulated operators, in lockstep.

Every subject runs AMGPF, GPF and LH in E1 and E2, twice each (12 trials a
subject, as in the paper). Trials run faster than real time in worker processes
(spawned, each with its own MuJoCo context) or as Ray tasks (``--executor ray``,
``executors.py``). Each finished trial is written to ``<out>/trials/<key>.json`` at
once, so an interrupted study resumes where it stopped: run the same command again.

The analysis follows the paper: per subject, the mean of each metric over the
subject's trials with a system; one-way repeated-measures ANOVA over the three
systems; Holm-corrected paired t-tests as post-hoc comparisons.

TLX cannot be simulated. Its proxy here is **control contention**: the impulse
(N s per trial, and N on average) of the repulsive force component that opposes
the direction the operator means to move the handle. It is zero when the
haptics agree with the operator or are silent, and grows when the system fights
an intended approach, which is what the paper's TLX difference is about.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from itertools import combinations
from pathlib import Path

import numpy as np

from services.study.stats import mean_sem, posthoc_paired, rm_anova, stars

MODES = ["amgpf", "gpf", "lh"]
# amgpf-gaze: AMGPF on the eye tracker's map around the simulated operator's gaze (the
# paper's future work); not in the paper's protocol, so only when asked for (--modes)
ALL_MODES = MODES + ["amgpf-gaze"]
AWARENESS = [
    ("awareness_auc", 'ROC AUC of m for "operator remembers it"', "up"),
    ("unsafe_softening", "unsafe softening: m > 0.5, not known", "down"),
    ("missed_softening", "missed softening: m < 0.2, known, within 1 m", "down"),
]
STUDY_CAMERA_RATE_HZ = 10.0  # the paper's AME rate
STUDY_CAMERA = (320, 240)  # smallest size within 20 % of 640x480's time-to-m=0.5 (docs/study.md)
ENVS = ["e1", "e2"]
METRICS = [
    ("completion_time_s", "Completion time (s)", "down"),
    ("collisions", "Collisions", "down"),
    ("distance_m", "Total distance (m)", "down"),
    ("average_speed_mps", "Average speed (m/s)", "up"),
    ("contention_n", "Contention, TLX proxy (N)", "down"),
    ("average_force_n", "Average force (N)", "down"),
]
# The paper's Table I (N = 21 people), mean +- SEM, for the report.
PAPER = {
    "completion_time_s": {"amgpf": "162.3 ± 4.9", "gpf": "181.8 ± 5.9", "lh": "167.9 ± 6.4"},
    "collisions": {"amgpf": "0.56 ± 0.12", "gpf": "0.67 ± 0.18", "lh": "1.81 ± 0.31"},
    "distance_m": {"amgpf": "54.11 ± 0.82", "gpf": "55.82 ± 1.03", "lh": "53.54 ± 0.69"},
    "average_speed_mps": {"amgpf": "0.372 ± 0.011", "gpf": "0.342 ± 0.010", "lh": "0.366 ± 0.012"},
    "contention_n": {
        "amgpf": "TLX 36.78 ± 1.86",
        "gpf": "TLX 45.49 ± 1.87",
        "lh": "TLX 34.66 ± 1.61",
    },
    "average_force_n": {"amgpf": "5.11 ± 0.00", "gpf": "6.93 ± 0.01", "lh": "2.40 ± 0.00"},
}


def trial_order(
    subject: int, envs=ENVS, modes=MODES, reps: int = 2, study_seed: int | None = None
) -> list[tuple[str, str, int]]:
    """One subject's trials, (env, mode, repetition), in the paper's order: random, with
    neither the environment nor the system the same in two consecutive trials.

    Drawn from the subject (and ``study_seed``), uniformly over the valid orders: the
    environments must alternate, so each environment's trials are shuffled into its
    slots until the systems do not repeat either (rejection sampling; a randomised
    depth-first search if that keeps failing). With one environment or one system the
    rule cannot hold and only the other one is kept."""
    key = [int(subject), 5147] + ([] if study_seed is None else [int(study_seed)])
    rng = np.random.default_rng(key)
    pool = [(e, m) for e in envs for m in modes for _ in range(reps)]

    def ok(prev, cand):
        return prev is None or (
            (cand[0] != prev[0] or len(envs) == 1) and (cand[1] != prev[1] or len(modes) == 1)
        )

    def search(seq, left):
        if not left:
            return seq
        prev = seq[-1] if seq else None
        tried = set()
        for k in rng.permutation(len(left)):
            cand = left[k]
            if cand in tried or not ok(prev, cand):
                continue
            tried.add(cand)
            got = search(seq + [cand], left[:k] + left[k + 1 :])
            if got is not None:
                return got
        return None

    seq = None
    n_env = len(envs)
    for _ in range(20000 if n_env > 1 else 0):
        start = int(rng.integers(n_env))
        per_env = {e: [(e, m) for m in modes for _ in range(reps)] for e in envs}
        for e in envs:
            per_env[e] = [per_env[e][k] for k in rng.permutation(len(per_env[e]))]
        cand = [per_env[envs[(start + k) % n_env]][k // n_env] for k in range(len(pool))]
        if all(ok(a, b) for a, b in zip(cand, cand[1:], strict=False)):
            seq = cand
            break
    if seq is None:
        seq = search([], sorted(pool))
    if seq is None:
        raise ValueError(f"no trial order with envs {envs} and modes {modes}")
    count: dict = {}
    out = []
    for env, mode in seq:
        r = count.get((env, mode), 0)
        count[(env, mode)] = r + 1
        out.append((env, mode, r))
    return out


def trial_specs(
    subjects: int,
    reps: int,
    envs=ENVS,
    modes=MODES,
    first_subject: int = 1,
    study_seed: int | None = None,
):
    """Every trial of the study, subject by subject, each subject's in its trial order."""
    from services.study.pipeline import TrialSpec

    specs = []
    for s in range(first_subject, first_subject + subjects):
        for k, (env, mode, r) in enumerate(trial_order(s, envs, modes, reps, study_seed)):
            specs.append(TrialSpec(env, mode, s, r, study_seed=study_seed, order=k))
    return specs


def load_trials(out_dir: Path) -> list[dict]:
    trials = []
    for p in sorted((out_dir / "trials").glob("*.json")):
        try:
            trials.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            print(f"ame study: ignoring unreadable {p}", file=sys.stderr)
    return trials


def progress_bar(done: int, total: int, started: float, width: int = 30) -> str:
    frac = done / max(total, 1)
    elapsed = time.monotonic() - started
    eta = (elapsed / done * (total - done)) if done else math.nan
    bar = "#" * int(frac * width) + "." * (width - int(frac * width))
    eta_s = "--" if math.isnan(eta) else f"{eta / 60:.1f} min"
    return f"[{bar}] {done}/{total} trials, {elapsed / 60:.1f} min elapsed, ETA {eta_s}"


def run_trials(
    specs,
    settings,
    out_dir: Path,
    workers: int,
    quiet: bool = False,
    executor=None,
    overrides: tuple = (),
) -> dict:
    """Run the specs that have no record in ``out_dir`` yet on ``executor`` (default: local
    worker processes), writing each record as it arrives (``executors.drive``)."""
    from services.study.executors import LocalExecutor, TrialJob, drive

    (out_dir / "trials").mkdir(parents=True, exist_ok=True)
    todo = [s for s in specs if not (out_dir / "trials" / f"{s.key}.json").exists()]
    done = len(specs) - len(todo)
    if done and not quiet:
        print(f"ame study: resuming, {done} of {len(specs)} trials already done", file=sys.stderr)
    executor = executor or LocalExecutor(workers)
    # in subject order: an interrupted study has whole subjects
    jobs = [TrialJob(s, settings, str(out_dir), overrides) for s in todo]
    return drive(jobs, executor, quiet=quiet).info()


def analyse(trials: list[dict], modes=MODES) -> dict:
    """Table I from trial records: per-mode mean +- SEM, ANOVA, post-hoc."""
    subjects = sorted({t["spec"]["subject"] for t in trials})
    out = {"n_subjects": len(subjects), "n_trials": len(trials), "metrics": {}}
    for key, _label, _better in METRICS:
        table = np.full((len(subjects), len(modes)), np.nan)
        for i, s in enumerate(subjects):
            for j, m in enumerate(modes):
                vals = [
                    t["metrics"][key]
                    for t in trials
                    if t["spec"]["subject"] == s and t["spec"]["mode"] == m
                ]
                if vals:
                    table[i, j] = float(np.mean(vals))
        per_trial = {
            m: mean_sem([t["metrics"][key] for t in trials if t["spec"]["mode"] == m])
            for m in modes
        }
        complete = table[np.isfinite(table).all(axis=1)]
        entry = {
            "by_mode": per_trial,
            "by_subject_mean": {m: mean_sem(table[:, j]) for j, m in enumerate(modes)},
        }
        if len(complete) >= 2 and complete.shape[1] >= 2:  # one system: nothing to compare
            a = rm_anova(complete)
            entry["anova"] = {"F": a.f, "p": a.p, "df": [a.df_effect, a.df_error]}
            entry["posthoc"] = posthoc_paired(complete, [m.upper() for m in modes])
        out["metrics"][key] = entry
    done = [t for t in trials if t["metrics"]["completed"]]
    out["completed_trials"] = len(done)
    out |= by_system(trials, modes)
    by = {}
    for t in trials:
        env, mode = t["spec"]["env"], t["spec"]["mode"]
        ok, n = by.setdefault(env, {}).get(mode, (0, 0))
        by[env][mode] = (ok + bool(t["metrics"]["completed"]), n + 1)
    out["completion_by_env_mode"] = by
    return out


def by_system(trials: list[dict], modes=MODES) -> dict:
    """Per system: time-limit trials, the device clamp, GPF at the working-area centres,
    completion time over finished trials and with unfinished ones at the limit."""
    out = {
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


def _repulsion_over_gpf(trials: list[dict]) -> dict:
    """Mean |rendered repulsion| over mean |GPF| at the same instants (10 Hz trace), over
    whole trials and by the operator's phase: where AMGPF softens GPF and where not."""
    num: dict[str, float] = {}
    den: dict[str, float] = {}
    for t in trials:
        tr = t.get("trace") or {}
        if not tr.get("fx") or "phase" not in tr:
            continue
        f = np.hypot(tr["fx"], tr["fy"])
        g = np.hypot(tr["fx_gpf"], tr["fy_gpf"])
        phases = np.asarray(tr["phase"])
        for name, sel in [("all", np.ones(len(f), bool))] + [
            (ph, phases == ph)
            for ph in ("travel", "approach", "align", "hold", "backout", "to_goal")
        ]:
            num[name] = num.get(name, 0.0) + float(f[sel].sum())
            den[name] = den.get(name, 0.0) + float(g[sel].sum())
    return {k: num[k] / den[k] for k in num if den[k] > 0}


def _load_runs(out_dir: Path) -> list[dict]:
    try:
        return json.loads((out_dir / "runs.json").read_text())
    except (OSError, json.JSONDecodeError):
        return []


def record_run(out_dir: Path, info: dict, settings) -> None:
    """Keep each run's throughput, so a report rewritten later still shows it."""
    runs = _load_runs(out_dir)
    runs.append(
        info
        | {
            "camera": f"{settings.camera_width_px}x{settings.camera_height_px}",
            "camera_rate_hz": settings.camera_rate_hz,
            "finished_unix_s": time.time(),
        }
    )
    (out_dir / "runs.json").write_text(json.dumps(runs, indent=1))


def _fmt(v: float, key: str) -> str:
    if not math.isfinite(v):
        return "-"
    digits = 3 if key == "average_speed_mps" else 2
    return f"{v:.{digits}f}"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "-"
    return ("<0.0001" if p < 1e-4 else f"{p:.4f}") + stars(p)


def _system_lines(analysis: dict, modes) -> list[str]:
    if not analysis.get("timeouts"):
        return []
    ms = [m for m in modes if m in analysis["timeouts"]]

    def ms_cell(v):
        return f"{v[0]:.1f} ± {v[1]:.1f}" if v and math.isfinite(v[0]) else "-"

    lines = [
        "## By system",
        "",
        "| | " + " | ".join(m.upper() for m in ms) + " |",
        "|---" * (1 + len(ms)) + "|",
        "| trials at the time limit | "
        + " | ".join(str(analysis["timeouts"][m]) for m in ms)
        + " |",
        "| unfinished, by env | "
        + " | ".join(
            ", ".join(f"{e}: {n}" for e, n in analysis["unfinished_by_env"][m].items()) for m in ms
        )
        + " |",
        "| completion time, finished trials (s) | "
        + " | ".join(ms_cell(analysis["completion_time_finished_s"][m]) for m in ms)
        + " |",
        "| completion time, unfinished at the limit (s) | "
        + " | ".join(ms_cell(analysis["completion_time_with_limit_s"][m]) for m in ms)
        + " |",
        "| device ticks at the force clamp | "
        + " | ".join(f"{100 * analysis['force_clamped_fraction'][m]:.1f} %" for m in ms)
        + " |",
        "| ticks with unclamped GPF over the clamp | "
        + " | ".join(f"{100 * analysis['gpf_over_clamp_fraction'][m]:.1f} %" for m in ms)
        + " |",
        "| GPF at rest at the working-area centres, on the trial's map (N) | "
        + " | ".join(f"{analysis['gpf_at_area_centres_n'][m]:.2f}" for m in ms)
        + " |",
    ]
    ratio = analysis.get("repulsion_over_gpf", {})
    for ph in ("all", "travel", "approach", "align", "hold", "backout", "to_goal"):
        if any(ph in ratio.get(m, {}) for m in ms):
            lines.append(
                f"| rendered repulsion / GPF at the same instants, {ph} | "
                + " | ".join(f"{ratio[m][ph]:.2f}" if ph in ratio.get(m, {}) else "-" for m in ms)
                + " |"
            )
    lines.append("")
    return lines


def _awareness_lines(analysis: dict, modes) -> list[str]:
    """Awareness of the map against the operator's own, per system and environment; the
    saliency- and gaze-driven AMGPF side by side when both ran."""
    if not analysis.get("awareness_auc"):
        return []
    ms = [m for m in modes if m in analysis["awareness_auc"]]
    first = [m for m in ("amgpf", "amgpf-gaze") if m in ms]
    ms = first + [m for m in ms if m not in first]

    def cell(v, pct=False):
        if not v or not math.isfinite(v[0]):
            return "-"
        return f"{100 * v[0]:.2f} ± {100 * v[1]:.2f} %" if pct else f"{v[0]:.3f} ± {v[1]:.3f}"

    lines = [
        "## Awareness: does the map know what the operator knows?",
        "",
        "Ground truth: the simulated operator's own awareness (field of view, range, "
        "memory span; `services/study/awareness.py`, `docs/study.md`). Per AME step, "
        "each obstacle within the haptics radius with occupied cells there; m = mean "
        "attentiveness over those cells. Mean ± SEM over trials; the shares are of all "
        "obstacle-time. In GPF and LH trials the map is built too but not used.",
        "",
        "| metric | env | " + " | ".join(m.upper() for m in ms) + " |",
        "|---" * (2 + len(ms)) + "|",
    ]
    by_env = analysis.get("awareness_by_env", {})
    envs = sorted({e for m in ms for e in by_env.get(m, {})})
    for key, label, better in AWARENESS:
        arrow = "↓" if better == "down" else "↑"
        pct = key != "awareness_auc"
        lines.append(
            f"| {label} {arrow} | all | "
            + " | ".join(cell(analysis[key].get(m), pct) for m in ms)
            + " |"
        )
        for env in envs:
            lines.append(
                f"| | {env} | "
                + " | ".join(cell(by_env.get(m, {}).get(env, {}).get(key), pct) for m in ms)
                + " |"
            )
    cal = analysis.get("awareness_calibration", {})
    if any(cal.get(m) for m in ms):
        lines += [
            "",
            "Calibration: share of the obstacle-time in each bin of m that the "
            "operator knew the obstacle (samples in brackets), pooled over trials.",
            "",
            "| m | " + " | ".join(m.upper() for m in ms) + " |",
            "|---" * (1 + len(ms)) + "|",
        ]
        n_bins = max(len(cal.get(m) or []) for m in ms)
        for i in range(n_bins):
            row = []
            for m in ms:
                b = (cal.get(m) or [None] * n_bins)[i]
                row.append(
                    "-" if not b or not b["n"] else f"{100 * b['known'] / b['n']:.0f} % ({b['n']})"
                )
            lo = cal[ms[0]][i]["lo"] if cal.get(ms[0]) else i / n_bins
            lines.append(f"| {lo:.1f}-{lo + 1 / n_bins:.1f} | " + " | ".join(row) + " |")
    lines.append("")
    return lines


def write_report(out_dir: Path, analysis: dict, run_info: dict, settings, modes=MODES) -> Path:
    from services.study.report import plot_study_bars

    pairs = [f"{a.upper()} v. {b.upper()}" for a, b in combinations(modes, 2)]
    lines = [
        "# AME study with simulated operators",
        "",
        f"{analysis['n_subjects']} simulated subjects, {analysis['n_trials']} trials "
        f"({analysis['completed_trials']} reached the goal), lockstep at "
        f"{settings.camera_width_px}x{settings.camera_height_px} px, camera "
        f"{settings.camera_rate_hz:g} Hz, device {settings.device_rate_hz:g} Hz.",
        "",
        "Mean ± SEM over trials. ANOVA: one-way repeated measures over the "
        f"{len(modes)} systems, "
        "on each subject's mean; post-hoc: paired t-tests, Holm-corrected. "
        "`*` p <= 0.05, `**` p <= 0.01, `***` p <= 0.001.",
        "",
        "| metric | "
        + " | ".join(m.upper() for m in modes)
        + " | ANOVA F | ANOVA p | "
        + " | ".join(pairs)
        + " |",
        "|---" * (3 + len(modes) + len(pairs)) + "|",
    ]
    summary = {}
    for key, label, better in METRICS:
        e = analysis["metrics"][key]
        arrow = "↓" if better == "down" else "↑"
        cells = [
            f"{_fmt(e['by_mode'][m][0], key)} ± {_fmt(e['by_mode'][m][1], key)}" for m in modes
        ]
        summary[key] = e["by_mode"]
        an = e.get("anova")
        post = e.get("posthoc", {})
        lines.append(
            f"| {label} {arrow} | "
            + " | ".join(cells)
            + " | "
            + (f"{an['F']:.3f} | {_p(an['p'])}" if an else "- | -")
            + " | "
            + " | ".join(_p(post.get(p, math.nan)) for p in pairs)
            + " |"
        )
    lines += [
        "",
        "## The paper's Table I (21 people) beside it",
        "",
        "| metric | " + " | ".join(m.upper() for m in modes) + " |",
        "|---" * (1 + len(modes)) + "|",
    ]
    for key, label, _ in METRICS:
        lines.append(f"| {label} | " + " | ".join(PAPER[key].get(m, "-") for m in modes) + " |")
    lines += [
        "",
        "The paper's TLX row is a questionnaire score (0-100); the contention row "
        "above is its proxy here (see `docs/study.md`), so compare directions, not "
        "numbers.",
        "",
    ]
    plot = plot_study_bars(
        summary, [(k, lbl) for k, lbl, _ in METRICS], modes, out_dir / "metrics.png"
    )
    lines += [f"![metrics]({plot.name})", ""]
    lines += _system_lines(analysis, modes)
    lines += _awareness_lines(analysis, modes)
    counts = analysis.get("completion_by_env_mode", {})
    if counts:
        envs = sorted(counts)
        lines += [
            "## Trials that reached the goal",
            "",
            "Trials still running at the time limit count with that limit as their "
            "completion time.",
            "",
            "| env | " + " | ".join(m.upper() for m in modes) + " |",
            "|---" * (1 + len(modes)) + "|",
        ]
        for env in envs:
            lines.append(
                f"| {env} | "
                + " | ".join(
                    f"{counts[env][m][0]} / {counts[env][m][1]}" if m in counts[env] else "-"
                    for m in modes
                )
                + " |"
            )
        lines.append("")
    if not run_info.get("new_trials"):
        runs = _load_runs(out_dir)
        run_info = runs[-1] if runs else run_info
    if run_info.get("new_trials"):
        stage = run_info["stage_s"]
        total = sum(v for k, v in stage.items() if k != "wall") or 1.0
        lines += [
            "## Run",
            "",
            f"{run_info['new_trials']} trials in {run_info['wall_s'] / 60:.1f} min "
            f"({run_info['trials_per_min']:.2f} trials/min).",
            "",
            "| stage | share of worker time |",
            "|---|---|",
        ]
        for k in (
            "render",
            "saliency",
            "gaze",
            "mapper",
            "memory",
            "haptics",
            "operator",
            "awareness",
            "physics",
        ):
            if k in stage:
                lines.append(f"| {k} | {100 * stage[k] / total:.1f} % |")
        lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    (out_dir / "analysis.json").write_text(json.dumps(analysis, indent=2, default=float))
    return path


def main(argv=None) -> int:
    from services.study.executors import add_executor_args, executor_from_args
    from services.study.pipeline import PipelineSettings
    from services.study.presets import OPTION_KEYS, PRESETS, study_options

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
    p.add_argument("--max-trial-s", type=float, default=None, help="trial time limit (420)")
    args = p.parse_args(argv)
    opt = study_options(
        args.preset,
        {k: getattr(args, k) for k in OPTION_KEYS},
    )
    if opt["subjects"] < 2 and len(opt["modes"]) > 1:
        p.error("the ANOVA needs at least 2 subjects")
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
