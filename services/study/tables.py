"""The study's report: ``report.md`` (Table I beside the paper's, by system, awareness,
completion, the run's throughput), ``analysis.json`` and the metrics figure.

``runs.json`` keeps each run's throughput (``record_run``), so a report rewritten
later (a resumed study, a sweep's summary) still shows it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from services.study.analysis import AWARENESS, METRICS
from services.study.protocol import MODES
from services.study.report import (
    PAPER_TABLE,
    collision_lines,
    paper_lines,
    plot_study_bars,
    results_lines,
    spread_lines,
)


def load_runs(out_dir: Path) -> list[dict]:
    try:
        return json.loads((out_dir / "runs.json").read_text())
    except (OSError, json.JSONDecodeError):
        return []


def record_run(out_dir: Path, info: dict, settings) -> None:
    """Keep each run's throughput, so a report rewritten later still shows it."""
    runs = load_runs(out_dir)
    runs.append(
        info
        | {
            "camera": f"{settings.camera_width_px}x{settings.camera_height_px}",
            "camera_rate_hz": settings.camera_rate_hz,
            "finished_unix_s": time.time(),
        }
    )
    (out_dir / "runs.json").write_text(json.dumps(runs, indent=1))


def provenance_lines(out_dir: Path) -> list[str]:
    """The runs that made the folder's trials: when, how many, on which commit, by which
    command (``runs.json``; each trial's own commit is in ``trials.jsonl``)."""
    runs = [r for r in load_runs(out_dir) if r.get("command")]
    if not runs:
        return []
    lines = [
        "## Provenance",
        "",
        "Per-trial records: `trials.jsonl` (one line a trial: spec, subject traits, "
        "settings, every metric, collisions, the run's commit). "
        "`ame study --report-only DIR` rewrites this report from them; "
        "`ame study --verify DIR` reruns a sample and compares.",
        "",
        "| finished (UTC) | new trials | commit | command |",
        "|---|---|---|---|",
    ]
    for r in runs:
        c = r.get("commit") or {}
        sha = (c.get("sha") or "unknown")[:12] + (" (dirty)" if c.get("dirty") else "")
        when = time.strftime("%Y-%m-%d %H:%M", time.gmtime(r.get("finished_unix_s", 0)))
        lines.append(f"| {when} | {r.get('new_trials', 0)} | {sha} | `{r['command']}` |")
    return lines + [""]


def fmt(v: float, key: str) -> str:
    if not math.isfinite(v):
        return "-"
    digits = 3 if key == "average_speed_mps" else 2
    return f"{v:.{digits}f}"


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


def write_report(
    out_dir: Path, analysis: dict, run_info: dict, settings, modes=MODES, header=None, extra=()
) -> Path:
    """``header``: lines in place of the simulated study's first paragraph; ``extra``:
    rows of Table I beyond METRICS, as (key, label, better), e.g. the people's TLX. The
    header list is extended in place: pass a fresh one."""
    modes = list(modes)
    lines = header or [
        "# AME study with simulated operators",
        "",
        f"{analysis['n_subjects']} simulated subject{'s' * (analysis['n_subjects'] != 1)}, "
        f"{analysis['n_trials']} trials "
        f"({analysis['completed_trials']} reached the goal), lockstep at "
        f"{settings.camera_width_px}x{settings.camera_height_px} px, camera "
        f"{settings.camera_rate_hz:g} Hz, device {settings.device_rate_hz:g} Hz.",
        "",
    ]
    lines += results_lines(analysis, METRICS + list(extra), modes)
    lines += paper_lines(analysis, METRICS + list(extra), modes)
    over_subjects = analysis["n_subjects"] >= 2
    plot = plot_study_bars(
        {
            k: analysis["metrics"][k]["by_subject_mean" if over_subjects else "by_mode"]
            for k, _l, _b in METRICS
        },
        [(k, lbl) for k, lbl, _ in METRICS],
        modes,
        out_dir / "metrics.png",
        paper=PAPER_TABLE,
        error_label="SEM over subjects" if over_subjects else "SEM over trials",
    )
    lines += [f"![metrics]({plot.name})", ""]
    lines += spread_lines(analysis, modes)
    lines += _system_lines(analysis, modes)
    lines += collision_lines(analysis, modes)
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
        runs = load_runs(out_dir)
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
    lines += provenance_lines(out_dir)
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    (out_dir / "analysis.json").write_text(json.dumps(analysis, indent=2, default=float))
    return path
