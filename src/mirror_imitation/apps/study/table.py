"""A study's results: one tidy row per cell and seed, and a summary per cell with 95% t-intervals.

``results.csv`` and ``results.jsonl`` hold one row per (cell, seed): the
preset, the condition, every knob under its flat name, every scalar metric,
the replay's seconds and the config hash. ``summary.csv`` / ``summary.json``
hold, per (preset, condition, grid point), the number of seeds, the mean,
the sample standard deviation (ddof = 1) and a two-sided 95% confidence
interval of the mean from Student's t distribution with n - 1 degrees of
freedom (mean +- t * sd / sqrt(n)); with one seed the interval is the mean.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio

SUMMARY_METRICS = (
    "nmae_percent",
    "nmae_raw_percent",
    "nmae_moving_percent",
    "nmae_showcase_percent",
    "mae_deg",
    "mae_raw_deg",
    "hand_right_mm",
    "hand_left_mm",
    "frames",
    "pairs",
)
"""The metrics a summary averages over seeds."""


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile of Student's t distribution with ``df`` degrees of freedom (0.5 < p < 1).

    Computed from the density by Simpson integration and bisection, so no
    statistics package is needed; accurate to about 1e-7.
    """
    if not 0.5 < p < 1 or df < 1:
        raise ValueError(f"need 0.5 < p < 1 and df >= 1, got p={p}, df={df}")
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)

    def cdf(x: float) -> float:
        grid = np.linspace(0.0, x, 4001)
        pdf = np.exp(log_c - (df + 1) / 2 * np.log1p(grid**2 / df))
        h = x / 4000
        return 0.5 + h / 3 * (pdf[0] + pdf[-1] + 4 * pdf[1:-1:2].sum() + 2 * pdf[2:-1:2].sum())

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        hi *= 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return (lo + hi) / 2


def interval(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Mean, sample standard deviation and the two-sided t-interval of the mean."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": math.nan, "sd": math.nan, "ci_low": math.nan, "ci_high": math.nan}
    mean = float(x.mean())
    if n == 1:
        return {"n": 1, "mean": mean, "sd": math.nan, "ci_low": mean, "ci_high": mean}
    sd = float(x.std(ddof=1))
    half = t_quantile(0.5 + level / 2, n - 1) * sd / math.sqrt(n)
    return {"n": n, "mean": mean, "sd": sd, "ci_low": mean - half, "ci_high": mean + half}


def row(cell: Any, metrics: dict[str, Any], seconds: float) -> dict[str, Any]:
    """The tidy row of one cell: its labels, every knob, every scalar metric."""
    out: dict[str, Any] = {"cell": cell.id, "preset": cell.preset, "condition": cell.condition}
    out.update({f"knob.{k}": v for k, v in cell.config.flat().items()})
    out.update({k: v for k, v in metrics.items() if not isinstance(v, (list, dict))})
    out["replay_seconds"] = round(seconds, 4)
    return out


def _csv_value(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return ",".join(str(v) for v in value)
    return "" if value is None else value


def write_rows(folder: Path, rows: Sequence[dict[str, Any]], name: str) -> None:
    """``name.csv`` and ``name.jsonl`` of the rows (atomic; the union of keys as columns)."""
    columns: list[str] = []
    for r in rows:
        columns += [k for k in r if k not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _csv_value(r.get(k)) for k in columns})
    fileio.write_bytes(folder / f"{name}.csv", buffer.getvalue().encode("utf-8"))
    lines = "".join(json.dumps(r, default=fileio.json_default) + "\n" for r in rows)
    fileio.write_bytes(folder / f"{name}.jsonl", lines.encode("utf-8"))


def summarize(cells: Iterable[Any], results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary row per (preset, condition, grid point) over its seeds."""
    groups: dict[Any, list[Any]] = {}
    for cell in cells:
        groups.setdefault(cell.group, []).append(cell)
    rows = []
    for (preset, condition, point), members in groups.items():
        done = [results[c.id] for c in members if c.id in results]
        summary: dict[str, Any] = {"preset": preset, "condition": condition, **{k: v for k, v in point}}
        summary["seeds"] = [c.seed for c in members if c.id in results]
        for metric in SUMMARY_METRICS:
            stats = interval([m[metric] for m in done if metric in m])
            summary.update({f"{metric}.{k}": v for k, v in stats.items()})
        rows.append(summary)
    return rows
