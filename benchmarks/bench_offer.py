"""Phase 1's offer loop: ms an offer at t = 100, 400 and 1600 stored pairs, synthetic keys of the real sizes.

Keys are float32 pixel-like vectors (dimension 384, the ViT's, and 3072,
``pixels:32``); values are 10 joints in two arm blocks, as ``imitate`` stores
them. For each size the memory is filled to t pairs, then offered a stream
of new pairs two ways: ``rejected`` (eps so large that nothing is kept: the
novelty test alone) and ``kept`` (eps 0: every pair is kept, so each offer
also pays for whatever an add costs the next test). Rounds interleave the
sizes; the median round is reported.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python benchmarks/bench_offer.py [--out benchmarks/results/offer.json]

On a shared machine, OpenBLAS's threads fight the other processes for the
cores and a 1600 x 3072 product takes 5-10 times longer than on one thread;
OPENBLAS_NUM_THREADS=1 measures the work itself (the row records the setting).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory

SIZES = (100, 400, 1600)
DIMS = (384, 3072)


def _keys(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Pixel-like keys: a shared background plus a varying part, float32."""
    base = rng.uniform(0.3, 0.7, dim)
    return (base + 0.2 * rng.standard_normal((n, dim))).astype(np.float32)


def offer_ms(rule: str, dim: int, t: int, mode: str, offers: int, seed: int = 0) -> tuple[float, int]:
    """ms an offer to a memory of ``t`` pairs (``mode`` ``kept`` or ``rejected``) and how many were kept."""
    rng = np.random.default_rng(seed)
    keys = _keys(rng, t + offers, dim)
    values = rng.uniform(-1.0, 1.0, (t + offers, 10))
    eps = 0.0 if mode == "kept" else 1e9
    memory = AssociativeMemory(
        dim, 10, rule=rule, d=0.02 if rule != "dot" else "sqrt", eps=eps, capacity=t + offers, value_blocks=(5, 5)
    )
    for k, v in zip(keys[:t], values[:t], strict=True):
        memory.add(k, v)
    memory.query(keys[0])
    start = time.perf_counter()
    kept = sum(memory.offer(k, v) for k, v in zip(keys[t:], values[t:], strict=True))
    return 1000.0 * (time.perf_counter() - start) / offers, kept


def bench(rules: tuple[str, ...], offers: int, rounds: int) -> list[dict[str, Any]]:
    """Rows per rule, dimension, mode and t, with ``growth``: the ms at 1600 over the ms at 100."""
    settings = [(r, d, m) for r in rules for d in DIMS for m in ("rejected", "kept")]
    runs: dict[tuple[str, int, str, int], list[float]] = {(*s, t): [] for s in settings for t in SIZES}
    for _ in range(rounds):
        for rule, dim, mode in settings:
            for t in SIZES:
                runs[rule, dim, mode, t].append(offer_ms(rule, dim, t, mode, offers)[0])
    rows = []
    for rule, dim, mode in settings:
        ms = {t: statistics.median(runs[rule, dim, mode, t]) for t in SIZES}
        rows.append({"rule": rule, "dim": dim, "mode": mode, "ms_per_offer": ms, "growth": ms[1600] / ms[100]})
        rows[-1]["openblas_threads"] = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    return rows


def main() -> None:
    """Print (and optionally write) the offer-loop table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rules", default="cosine,dot", help="comma-separated association rules")
    parser.add_argument("--offers", type=int, default=40, help="offers timed per size and round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (the median is reported)")
    parser.add_argument("--out", type=Path, help="also write the rows to this JSON file")
    args = parser.parse_args()
    rows = bench(tuple(args.rules.split(",")), args.offers, args.rounds)
    for row in rows:
        ms = "  ".join(f"t={t}: {v:7.3f} ms" for t, v in row["ms_per_offer"].items())
        print(f"{row['rule']:7s} dim {row['dim']:4d} {row['mode']:8s} {ms}  growth {row['growth']:.1f}x")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
