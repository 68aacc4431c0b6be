"""How many render workers a machine takes: at most a few a core, each a process with its own simulator."""

from __future__ import annotations

import os

WORKERS_PER_CORE = 4
"""At most this many render workers a core: each holds a simulator (and its memory) of its own."""


def check_workers(n: int, option: str) -> None:
    """Refuse a render-worker count below 0 or above :data:`WORKERS_PER_CORE` x this machine's cores.

    Raises:
        ValueError: one line naming ``option`` and the limit.
    """
    cores = os.cpu_count() or 1
    limit = WORKERS_PER_CORE * cores
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"{option} must be a whole number >= 0, got {n!r}")
    if n > limit:
        raise ValueError(
            f"{option} must be at most {limit} ({WORKERS_PER_CORE} x the {cores} cores of this machine), got {n}; "
            "each worker is a process with a simulator of its own"
        )
