"""Figures for the demo and the study (matplotlib, headless), and the study's tables.

The study's part: Table I from ``stats.analyse_metrics`` (mean +- SEM over subjects,
the ANOVA uncorrected and Greenhouse-Geisser-corrected, post-hoc tests marked where the
corrected ANOVA is not significant), the paper's Table I beside it with the speed its own
distance and time rows imply, the two spreads of each system, and the metrics figure with
the paper's values beside ours.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from services.study.collisions import PLACE_LABELS, PLACES, UNKNOWN  # noqa: E402
from services.study.stats import ALPHA, stars  # noqa: E402

MODE_COLOURS = {"amgpf": "#c0392b", "gpf": "#2c3e50", "lh": "#27ae60", "amgpf-gaze": "#e67e22"}


def _box_corners(cx, cy, hx, hy, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    return [(cx + c * u - s * v, cy + s * u + c * v) for u, v in pts]


def draw_environment(ax, env: dict) -> None:
    """Obstacles (grey, in their colour), working areas (blue), goal (green), start."""
    for o in env.get("obstacles", []):
        rgba = o.get("rgba") or [0.5, 0.5, 0.5, 1.0]
        colour = tuple(rgba[:3])
        for b in o.get("boxes", []):
            ax.add_patch(
                Polygon(_box_corners(*b), closed=True, fc=colour, ec="k", lw=0.3, alpha=0.8)
            )
        for cx, cy, r in o.get("discs", []):
            ax.add_patch(Circle((cx, cy), r, fc=colour, ec="k", lw=0.3, alpha=0.8))
    for a in env.get("working_areas", []):
        (cx, cy), (hx, hy) = a["center"], a["half_size"]
        ax.add_patch(
            Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, fc="#3498db", alpha=0.35, ec="#2471a3")
        )
    g = env.get("goal")
    if g:
        (cx, cy), (hx, hy) = g["center"], g["half_size"]
        ax.add_patch(
            Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, fc="#2ecc71", alpha=0.35, ec="#1e8449")
        )
    s = env.get("start")
    if s:
        ax.add_patch(Circle(tuple(s["xy"]), 0.3, fill=False, ec="red", lw=1.5))


def plot_trajectory(
    trace: dict,
    env: dict,
    path: Path,
    title: str = "",
    arrow_every_s: float = 1.0,
    scale_m_per_n: float = 0.08,
) -> Path:
    """Top-down trajectory with force arrows, like the paper's Fig. 7.

    Red arrows: the force rendered (the trial's mode); grey: plain GPF at the same
    instant. Forces are in the robot frame in the trace and drawn in the world frame.
    """
    fig, ax = plt.subplots(figsize=(11, 6))
    draw_environment(ax, env)
    x, y = np.asarray(trace["x"]), np.asarray(trace["y"])
    ax.plot(x, y, "-", color="#555", lw=1.0, label="trajectory")
    t = np.asarray(trace["t"])
    if len(t) > 1:
        step = max(1, int(round(arrow_every_s / max(np.median(np.diff(t)), 1e-6))))
        for k in range(0, len(t), step):
            yaw = trace["yaw"][k]
            c, s = math.cos(yaw), math.sin(yaw)
            for fx, fy, colour in (
                (trace["fx_gpf"][k], trace["fy_gpf"][k], "#999"),
                (trace["fx"][k], trace["fy"][k], "#c0392b"),
            ):
                wx, wy = c * fx - s * fy, s * fx + c * fy
                if math.hypot(wx, wy) > 0.3:
                    ax.arrow(
                        x[k],
                        y[k],
                        wx * scale_m_per_n,
                        wy * scale_m_per_n,
                        head_width=0.06,
                        color=colour,
                        lw=0.8,
                        length_includes_head=True,
                    )
    ax.plot([], [], color="#c0392b", label="rendered force")
    ax.plot([], [], color="#999", label="plain GPF force")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_attentiveness_snapshots(snaps: list[dict], path: Path, title: str = "") -> Path:
    """Attentiveness map over time (like Fig. 5): occupied cells outlined, robot marked."""
    n = max(1, len(snaps))
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, s in zip(axes.flat, snaps, strict=False):
        a = np.asarray(s["attn"])
        res = s["res"]
        ox, oy = s["origin"]
        extent = (ox, ox + a.shape[1] * res, oy, oy + a.shape[0] * res)
        ax.imshow(a, origin="lower", extent=extent, cmap="inferno", vmin=0, vmax=1)
        occ = s.get("occ")
        if occ is not None:
            occ = np.asarray(occ)
            ox2, oy2 = s["occ_origin"]
            ext2 = (ox2, ox2 + occ.shape[1] * res, oy2, oy2 + occ.shape[0] * res)
            ax.contour(
                (occ >= 50).astype(float),
                levels=[0.5],
                origin="lower",
                extent=ext2,
                colors="cyan",
                linewidths=0.4,
            )
        rx, ry = s["robot_xy"]
        ax.plot([rx], [ry], "o", color="lime", ms=5)
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_title(f"t = {s['t']:.0f} s", fontsize=9)
        ax.axis("on")
        ax.tick_params(labelsize=6)
    fig.suptitle(title or "attentiveness (bright = attended; cyan = occupied)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_saliency_overlays(frames: list[dict], path: Path) -> Path:
    """A few camera frames with their fused saliency map beside them."""
    n = max(1, len(frames))
    fig, axes = plt.subplots(n, 2, figsize=(8, 3 * n), squeeze=False)
    for row, f in zip(axes, frames, strict=False):
        row[0].imshow(f["rgb"])
        row[0].set_title(f"camera, t = {f['t']:.0f} s", fontsize=9)
        row[1].imshow(f["rgb"])
        row[1].imshow(f["saliency"], cmap="jet", alpha=0.55, vmin=0, vmax=1)
        row[1].set_title("saliency overlay", fontsize=9)
        for ax in row:
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# The paper's Table I (N = 21 people, 2 environments x 2 repetitions: 84 trials a system):
# mean and its "+-" (the paper does not say over what), per metric and system.
PAPER_TABLE: dict[str, dict[str, tuple[float, float]]] = {
    "completion_time_s": {"amgpf": (162.3, 4.9), "gpf": (181.8, 5.9), "lh": (167.9, 6.4)},
    "collisions": {"amgpf": (0.56, 0.12), "gpf": (0.67, 0.18), "lh": (1.81, 0.31)},
    "distance_m": {"amgpf": (54.11, 0.82), "gpf": (55.82, 1.03), "lh": (53.54, 0.69)},
    "average_speed_mps": {"amgpf": (0.372, 0.011), "gpf": (0.342, 0.010), "lh": (0.366, 0.012)},
    "average_force_n": {"amgpf": (5.11, 0.00), "gpf": (6.93, 0.01), "lh": (2.40, 0.00)},
}
# NASA-TLX (0-100), the paper's row where the study has its contention proxy: a
# questionnaire score, so compared by direction only and never drawn on the same axis.
PAPER_TLX: dict[str, tuple[float, float]] = {
    "amgpf": (36.78, 1.86),
    "gpf": (45.49, 1.87),
    "lh": (34.66, 1.61),
}
# The paper's ANOVA F and p and its post-hoc p-values, as printed ("-": not reported).
PAPER_ANOVA: dict[str, tuple[str, str]] = {
    "completion_time_s": ("12.5449", "0.0001***"),
    "collisions": ("9.5770", "0.0004***"),
    "distance_m": ("2.8758", "0.0681"),
    "average_speed_mps": ("3.1802", "0.0523"),
    "contention_n": ("20.0867", "<0.0001***"),
    "average_force_n": ("464.1455", "<0.0001***"),
}
PAPER_POSTHOC: dict[str, tuple[str, str, str]] = {  # AMGPF v. GPF, AMGPF v. LH, GPF v. LH
    "completion_time_s": ("0.0433*", "0.7635", "0.2084"),
    "collisions": ("0.9339", "0.0002***", "0.0008***"),
    "distance_m": ("-", "-", "-"),
    "average_speed_mps": ("-", "-", "-"),
    "contention_n": ("0.0018**", "0.6792", "0.0001***"),
    "average_force_n": ("<0.0001***", "<0.0001***", "<0.0001***"),
}
PAPER_SUBJECTS = 21
PAPER_TRIALS_PER_SYSTEM = 84
INFO_ONLY = "†"  # beside a post-hoc p whose ANOVA is not significant


def paper_distance_over_time() -> dict[str, float]:
    """The paper's mean distance / mean completion time per system (m/s).

    Its reported average speed (0.372 / 0.342 / 0.366) is higher: a mean of per-trial
    speeds, or a speed over moving time only; the paper does not say which."""
    dist, time_s = PAPER_TABLE["distance_m"], PAPER_TABLE["completion_time_s"]
    return {m: dist[m][0] / time_s[m][0] for m in dist}


def paper_sd_readings(key: str = "completion_time_s") -> dict[str, dict[str, float]]:
    """The SD the paper's "+-" implies per system, read as an SEM over its subjects
    (SD of subject means = +- * sqrt(21)) or over its trials (+- * sqrt(84))."""
    return {
        m: {
            "sd_subject_means": pm * math.sqrt(PAPER_SUBJECTS),
            "sd_trials": pm * math.sqrt(PAPER_TRIALS_PER_SYSTEM),
        }
        for m, (_mean, pm) in PAPER_TABLE[key].items()
    }


def fmt_value(v: float, key: str) -> str:
    if not math.isfinite(v):
        return "-"
    return f"{v:.{3 if key == 'average_speed_mps' else 2}f}"


def fmt_p(p: float) -> str:
    if not math.isfinite(p):
        return "-"
    return ("<0.0001" if p < 1e-4 else f"{p:.4f}") + stars(p)


def _cell(pair, key: str) -> str:
    if not pair:
        return "-"
    return f"{fmt_value(pair[0], key)} ± {fmt_value(pair[1], key)}"


def _pairs(modes) -> list[str]:
    return [f"{a.upper()} v. {b.upper()}" for i, a in enumerate(modes) for b in modes[i + 1 :]]


def _anova_cells(e: dict) -> list[str]:
    """F (df), p, GG epsilon and GG p of one metric ('-' where there is no ANOVA)."""
    an = e.get("anova")
    if not an:
        return ["-"] * 4
    f, eps = an["F"], an.get("epsilon_gg", math.nan)
    return [
        f"{f:.3f} ({', '.join(str(d) for d in an['df'])})" if math.isfinite(f) else "-",
        fmt_p(an["p"]),
        f"{eps:.3f}" if math.isfinite(eps) else "-",
        fmt_p(an.get("p_gg", math.nan)),
    ]


def _posthoc_cells(e: dict, pairs: list[str]) -> list[str]:
    mark = INFO_ONLY if e.get("posthoc_information_only") else ""
    post = e.get("posthoc", {})
    return [
        "-" if not math.isfinite(post.get(p, math.nan)) else fmt_p(post[p]) + mark for p in pairs
    ]


def results_lines(analysis: dict, metrics, modes) -> list[str]:
    """Table I of the study: cells over subjects, ANOVA with and without correction."""
    pairs = _pairs(modes)
    n = int(analysis.get("n_subjects", 0))
    over_subjects = n >= 2  # one subject has no spread between subjects
    spread = (
        f"Mean ± SEM over subjects: each subject's mean per system, SEM = SD of the "
        f"{n} subject means / √{n}; the SEM over trials is in analysis.json (`by_mode`). "
        if over_subjects
        else f"Mean ± SEM over trials ({n} subject: no SEM over subjects). "
    )
    tested = any("anova" in analysis["metrics"][key] for key, _l, _b in metrics)
    method = (
        "ANOVA: one-way repeated measures over the systems on the subject means, F (df); "
        "p uncorrected and Greenhouse-Geisser-corrected (ε: its sphericity estimate, "
        "1 = none needed). Post-hoc: paired t-tests on the subject means, Holm-corrected; "
        f"{INFO_ONLY} ANOVA n.s. (corrected p > {ALPHA:g}): post-hoc for information only. "
        "`*` p <= 0.05, `**` p <= 0.01, `***` p <= 0.001."
        if tested
        else "The means only (the reason is under the table)."
    )
    lines = [
        spread + method,
        "",
        "| metric | "
        + " | ".join(m.upper() for m in modes)
        + " | ANOVA F (df) | p | ε (GG) | p (GG) | "
        + " | ".join(pairs)
        + " |",
        "|---" * (5 + len(modes) + len(pairs)) + "|",
    ]
    reasons = []
    for key, label, better in metrics:
        e = analysis["metrics"][key]
        cells = e["by_subject_mean"] if over_subjects and "by_subject_mean" in e else e["by_mode"]
        row = [_cell(cells.get(m), key) for m in modes] + _anova_cells(e)
        row += _posthoc_cells(e, pairs)
        lines.append(f"| {label} {'↓' if better == 'down' else '↑'} | " + " | ".join(row) + " |")
        if e.get("no_anova"):
            reasons.append(e["no_anova"])
    lines.append("")
    if reasons:  # one reason for the whole table, as a rule: the same subjects and systems
        lines += ["; ".join(r[0].upper() + r[1:] for r in dict.fromkeys(reasons)) + ".", ""]
    return lines


def _paper_cell(key: str, mode: str) -> str:
    if key in ("contention_n", "tlx_raw"):
        v = PAPER_TLX.get(mode)
        return f"TLX {v[0]:.2f} ± {v[1]:.2f}" if v else "-"
    v = PAPER_TABLE.get(key, {}).get(mode)
    return _cell(v, key) if v else "-"


def paper_lines(analysis: dict, metrics, modes) -> list[str]:
    """The paper's Table I beside ours, and the speed its distance and time rows imply."""
    pairs = _pairs(modes)
    paper_pairs = ["AMGPF v. GPF", "AMGPF v. LH", "GPF v. LH"]
    lines = [
        "## The paper's Table I (21 people) beside it",
        "",
        "| metric | "
        + " | ".join(m.upper() for m in modes)
        + " | ANOVA F | p | "
        + " | ".join(pairs)
        + " |",
        "|---" * (3 + len(modes) + len(pairs)) + "|",
    ]
    for key, label, _ in metrics:
        src = "contention_n" if key == "tlx_raw" else key  # the paper's TLX row is under it
        f, p = PAPER_ANOVA.get(src, ("-", "-"))
        post = dict(zip(paper_pairs, PAPER_POSTHOC.get(src, ("-",) * 3), strict=True))
        row = [_paper_cell(key, m) for m in modes] + [f, p] + [post.get(q, "-") for q in pairs]
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return (
        lines
        + speed_lines(analysis, modes)
        + [
            "The paper's TLX row is a questionnaire score (0-100); the contention row "
            "is its proxy here (see `docs/study.md`), so compare directions, not numbers.",
            "",
        ]
    )


def speed_lines(analysis: dict, modes) -> list[str]:
    """The paper's reported speed and its mean distance / mean time, beside both of ours."""
    speed = analysis["metrics"].get("average_speed_mps", {})
    cells = speed.get("by_subject_mean") or speed.get("by_mode") or {}

    def speed_row(label: str, values: dict) -> str:
        vals = [fmt_value(values.get(m, math.nan), "average_speed_mps") for m in modes]
        return f"| {label} | " + " | ".join(vals) + " |"

    reported = {m: v[0] for m, v in PAPER_TABLE["average_speed_mps"].items()}
    return [
        "",
        "The paper's ± is not said to be over subjects or over trials. Its average speed is "
        "not its mean distance over its mean time; both are below, beside ours (m/s):",
        "",
        "| average speed (m/s) | " + " | ".join(m.upper() for m in modes) + " |",
        "|---" * (1 + len(modes)) + "|",
        speed_row("paper, reported", reported),
        speed_row("paper, mean distance / mean time", paper_distance_over_time()),
        speed_row(
            "here, mean of each trial's distance / time", {m: v[0] for m, v in cells.items()}
        ),
        speed_row("here, mean distance / mean time", analysis.get("distance_over_time_mps", {})),
        "",
    ]


def spread_lines(
    analysis: dict, modes, key: str = "completion_time_s", label: str = "completion time"
) -> list[str]:
    """Both spreads of one metric per system, beside the two the paper's ± can mean."""
    e = analysis["metrics"].get(key, {})
    if "sd_subject_means" not in e:
        return []
    paper = paper_sd_readings(key) if key in PAPER_TABLE else {}

    def row(name, values):
        return (
            f"| {name} | "
            + " | ".join(fmt_value(values.get(m, math.nan), key) for m in modes)
            + " |"
        )

    return [
        f"## Spread of {label}",
        "",
        "Between subjects (SD of each subject's mean) and over trials (SD of all trials), "
        f"beside the SD the paper's ± implies if it is an SEM over its {PAPER_SUBJECTS} "
        f"subjects (± × √{PAPER_SUBJECTS}) or over its {PAPER_TRIALS_PER_SYSTEM} trials a "
        f"system (± × √{PAPER_TRIALS_PER_SYSTEM}).",
        "",
        "| SD | " + " | ".join(m.upper() for m in modes) + " |",
        "|---" * (1 + len(modes)) + "|",
        row("here, of subject means", e["sd_subject_means"]),
        row("here, over trials", e["sd_trials"]),
        row(
            f"paper, ± as SEM over {PAPER_SUBJECTS} subjects",
            {m: v["sd_subject_means"] for m, v in paper.items()},
        ),
        row(
            f"paper, ± as SEM over {PAPER_TRIALS_PER_SYSTEM} trials",
            {m: v["sd_trials"] for m, v in paper.items()},
        ),
        "",
    ]


def collision_lines(analysis: dict, modes) -> list[str]:
    """Collisions by where they happen (``collisions.py``), per system: count and mean
    per trial by place, then the count by what was hit and the operator's phase."""
    split = analysis.get("collisions_by_place") or {}
    ms = [m for m in modes if m in split]
    if not ms or not any(split[m]["total"] for m in ms):
        return []

    def cell(m, k):
        n, t = split[m]["by_place"].get(k, 0), split[m]["trials"]
        return f"{n} ({n / t:.2f})"

    places = list(PLACES) + (
        [UNKNOWN] if any(split[m]["by_place"].get(UNKNOWN) for m in ms) else []
    )
    lines = [
        "## Collisions by where they happen",
        "",
        "Each collision once: on a working area's own obstacle, on the obstacle the course "
        "places behind an area (`services/sim/trial.py`, `obstacle_roles`), else by the "
        "operator's phase when it happened. Count (mean per trial).",
        "",
        "| where | " + " | ".join(m.upper() for m in ms) + " |",
        "|---" * (1 + len(ms)) + "|",
    ]
    lines += [
        f"| {PLACE_LABELS.get(k, 'phase or obstacle not recorded')} | "
        + " | ".join(cell(m, k) for m in ms)
        + " |"
        for k in places
    ]
    lines.append(
        "| all | "
        + " | ".join(
            f"{split[m]['total']} ({split[m]['total'] / split[m]['trials']:.2f})" for m in ms
        )
        + " |"
    )
    pairs = sorted(
        {(h, ph) for m in ms for h, row in split[m]["by_hit_phase"].items() for ph in row}
    )
    lines += [
        "",
        "By what was hit and the operator's phase (count):",
        "",
        "| hit | phase | " + " | ".join(m.upper() for m in ms) + " |",
        "|---" * (2 + len(ms)) + "|",
    ]
    lines += [
        f"| {h} | {ph} | "
        + " | ".join(str(split[m]["by_hit_phase"].get(h, {}).get(ph, 0)) for m in ms)
        + " |"
        for h, ph in pairs
    ]
    lines.append("")
    return lines


def plot_study_bars(
    summary: dict,
    metrics: list[tuple[str, str]],
    modes: list[str],
    path: Path,
    paper: dict | None = None,
    error_label: str = "SEM",
) -> Path:
    """Mean +- SEM of each metric per mode (one panel a metric); with ``paper`` (as
    PAPER_TABLE), the paper's mean +- its "+-" hatched beside ours where it has the
    metric in the same unit."""
    paper = paper or {}
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.4))
    x = np.arange(len(modes))
    for ax, (key, label) in zip(np.atleast_1d(axes), metrics, strict=True):
        colours = [MODE_COLOURS.get(m, "#888") for m in modes]
        theirs = paper.get(key, {})
        width = 0.4 if theirs else 0.8
        shift = width / 2 if theirs else 0.0
        ours = [summary[key][m] for m in modes]
        ax.bar(
            x - shift,
            [v[0] for v in ours],
            width,
            yerr=[v[1] for v in ours],
            capsize=3,
            color=colours,
            label="here",
        )
        if theirs:
            ax.bar(
                x + shift,
                [theirs.get(m, (math.nan, 0.0))[0] for m in modes],
                width,
                yerr=[theirs.get(m, (math.nan, 0.0))[1] for m in modes],
                capsize=3,
                color="white",
                edgecolor=colours,
                hatch="///",
                label="paper (21 people, its ±)",
            )
        elif paper:
            label += "\n(paper: TLX, not drawn)" if key == "contention_n" else "\n(not in paper)"
        ax.set_xticks(
            x,
            [m.upper().replace("-", "-\n") for m in modes],
            fontsize=8 if len(modes) > 3 else None,
        )
        ax.set_title(label, fontsize=9)
    if paper:
        first = np.atleast_1d(axes)[0]
        first.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"mean ± {error_label}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
