"""A study's figures: NMAE against one knob with 95% bands (the paper's Fig. 3), and a heat map of two knobs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.core.memory import resolve_scale
from mirror_imitation.figures import new_figure, save_figure_png

AXIS_LABELS = {"t": "t (pairs stored)", "d": "scale d", "eps": "eps", "step_deg": "step per frame (deg)"}


def knob_position(knob: str, value: Any, key_dim: int | None) -> float:
    """Where a knob's value lies on its axis: ``d``'s ``sqrt`` and ``1/n`` become numbers for the key dimension."""
    if knob == "d":
        return resolve_scale(value, key_dim or 384)
    return float(value)


def plot_against(
    summary: Sequence[dict[str, Any]],
    knob: str,
    path: Path,
    metric: str = "nmae_percent",
    key_dims: dict[str, int] | None = None,
) -> None:
    """NMAE (mean and 95% band over seeds) against ``knob``, one line per (preset, condition); log x for t and d."""
    fig = new_figure((6.8, 4.6))
    ax = fig.subplots()
    lines: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
    for s in summary:
        if s.get(f"{metric}.n", 0) == 0 or knob not in s:
            continue
        x = knob_position(knob, s[knob], (key_dims or {}).get(s["preset"]))
        lines.setdefault((s["preset"], s["condition"]), []).append(
            (x, s[f"{metric}.mean"], s[f"{metric}.ci_low"], s[f"{metric}.ci_high"])
        )
    for (preset, condition), points in sorted(lines.items()):
        xs, mean, lo, hi = (np.array(v) for v in zip(*sorted(points), strict=True))
        label = preset if condition == "default" else f"{preset}, {condition}"
        (line,) = ax.plot(xs, mean, marker="o", ms=4, label=label)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if knob in ("t", "d"):
        ax.set_xscale("log")
    ax.set_xlabel(AXIS_LABELS.get(knob, knob))
    ax.set_ylabel(f"{metric.replace('_percent', '')} (%), mean and 95% CI over seeds")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"NMAE against {knob}")
    save_figure_png(fig, path)


def plot_heatmap(
    summary: Sequence[dict[str, Any]], knobs: tuple[str, str], path: Path, metric: str = "nmae_percent"
) -> None:
    """The mean ``metric`` over two knobs, one panel per (preset, condition)."""
    panels: dict[tuple[str, str], dict[tuple[Any, Any], float]] = {}
    for s in summary:
        if s.get(f"{metric}.n", 0):
            panels.setdefault((s["preset"], s["condition"]), {})[(s[knobs[0]], s[knobs[1]])] = s[f"{metric}.mean"]
    if not panels:
        return
    fig = new_figure((4.8 * len(panels), 4.2))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, ((preset, condition), cells) in zip(axes, sorted(panels.items()), strict=True):
        xs = sorted({k[0] for k in cells}, key=str)
        ys = sorted({k[1] for k in cells}, key=str)
        grid = np.array([[cells.get((x, y), math.nan) for x in xs] for y in ys])
        im = ax.imshow(grid, origin="lower", cmap="viridis_r", aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            if math.isfinite(v):
                ax.text(j, i, f"{v:.1f}", ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_yticks(range(len(ys)), [str(y) for y in ys])
        ax.set_xlabel(knobs[0])
        ax.set_ylabel(knobs[1])
        ax.set_title(preset if condition == "default" else f"{preset}, {condition}", fontsize=9)
        fig.colorbar(im, ax=ax, label=f"{metric} (%)")
    save_figure_png(fig, path)
