"""Figures for the demo and the study (matplotlib, headless)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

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


def plot_study_bars(
    summary: dict, metrics: list[tuple[str, str]], modes: list[str], path: Path
) -> Path:
    """Mean +- SEM of each metric per mode (one panel a metric)."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.2))
    for ax, (key, label) in zip(np.atleast_1d(axes), metrics, strict=True):
        means = [summary[key][m][0] for m in modes]
        sems = [summary[key][m][1] for m in modes]
        ax.bar(
            range(len(modes)),
            means,
            yerr=sems,
            capsize=4,
            color=[MODE_COLOURS.get(m, "#888") for m in modes],
        )
        ax.set_xticks(
            range(len(modes)),
            [m.upper().replace("-", "-\n") for m in modes],
            fontsize=8 if len(modes) > 3 else None,
        )
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
