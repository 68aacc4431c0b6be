"""PyTorch, imported only where a network is trained (the VAE, the self-model), with OpenMP threads that wait
passively.

torch is an extra (``train``): a run that needs it and has none gets one error line naming the extra. Its CPU
threads come from OpenMP, whose idle threads spin by default: on a machine whose cores are shared (a study's
workers, the test suite's, another program) the spinning threads take the cores the working ones need. One
epoch of the self-model took 29.9 s with spinning and 7.8 s with passive waits at load 7 on 2 cores, with the
same losses to the last digit (the wait policy says how threads sleep, not how the work is split).
``OMP_WAIT_POLICY`` is read when torch's OpenMP starts, so it is set (unless the user set it) before the first
import; a torch imported before this module asked keeps its policy.
"""

from __future__ import annotations

import os
import sys
from typing import Any

WAIT_POLICY = "PASSIVE"
"""OpenMP's wait policy for torch's threads, unless ``OMP_WAIT_POLICY`` is set already."""


def require_torch(needed_for: str) -> Any:
    """torch, or a ModuleNotFoundError whose one line says what ``needed_for`` needs and which extra installs it."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    try:
        import torch
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError(needed_for) from err
    return torch
