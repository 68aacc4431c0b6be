"""How a study's worker processes start: they leave Ctrl-C to their parent and die with it.

A terminal's Ctrl-C reaches every process of the group; a worker ignores it,
so only the parent reports the interruption (and stops the workers), and no
worker prints a traceback. The parent starts its workers with Ctrl-C ignored
(:func:`sigint_ignored`), which a new process inherits, so a worker is deaf
to it even while it imports the package, before its initializer runs. If the parent dies without cleaning up (``kill -9``),
each worker exits too: on Linux the kernel sends it SIGKILL when its parent
dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread polls the
parent's pid. With the workers gone, multiprocessing's resource tracker sees
its pipe close and exits as well.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

PR_SET_PDEATHSIG = 1
"""The ``prctl`` option that asks the kernel for a signal when the parent dies (linux/prctl.h)."""
POLL_S = 1.0
"""How often the fallback watch checks that the parent is alive."""


def _kernel_watch() -> bool:
    """Ask Linux to kill this process when its parent dies; ``False`` where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _poll(parent: int, interval_s: float) -> None:
    while os.getppid() == parent:
        time.sleep(interval_s)
    os._exit(1)


def watch_parent(parent: int, interval_s: float = POLL_S) -> None:
    """End this process when process ``parent`` (the one that started it) ends.

    Call it first thing in a child. If the parent is already gone (it died
    between starting the child and this call), the child exits at once.
    """
    if not _kernel_watch():
        threading.Thread(target=_poll, args=(parent, interval_s), daemon=True, name="parent-watch").start()
    if os.getppid() != parent:
        os._exit(1)


def init_worker(parent: int) -> None:
    """The initializer of a study worker: ignore Ctrl-C (the parent handles it) and die with ``parent``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent)


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore Ctrl-C in this process while the block starts child processes (they inherit the setting).

    Only the main thread may change signal handling; elsewhere the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
