"""Child processes: started the same way everywhere, deaf to Ctrl-C, dead with their parent, one pipe each.

Three parts of the package do their work in child processes: the render pool
(:mod:`mirror_imitation.experiment.overlap`), the live mode's render process
(:mod:`mirror_imitation.apps.live.render`) and a study's local workers
(:mod:`mirror_imitation.apps.study.backends`, a ``ProcessPoolExecutor``). What
they share is here:

- **Ctrl-C.** A terminal sends SIGINT to the whole process group. A child
  ignores it from its very start: the parent starts it with SIGINT ignored
  (:func:`sigint_ignored`), which a new process inherits, so the child is deaf
  to it even while it imports the package. Only the parent reports the
  interruption and stops its children, and no child prints a traceback.
- **Death with the parent.** If the parent dies without cleaning up
  (``kill -9``), the child exits too: on Linux the kernel sends it SIGKILL
  when its parent dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere, or when the
  child was started from a thread other than the main one (the kernel's
  signal follows the thread that started it), a daemon thread polls the
  parent's pid (:func:`watch_parent`).
- **The pipe protocol** (:class:`Child` on the parent's side, :func:`serve` on
  the child's). The parent sends messages; ``None`` asks the child to end.
  The child answers each message with one ``(tag, payload)`` pair; its first
  is ``("ready", None)`` and ``("error", text)`` says what failed. A child
  that died is a :class:`ChildGone` on the parent's side, never a bare
  ``EOFError`` or ``BrokenPipeError``.

SIGTERM (``kill PID``) reaches the main process alone; the commands meet it
as Ctrl-C, raising :class:`Terminated` (a ``KeyboardInterrupt``), so what
stops on Ctrl-C stops on it too and the exit code can still tell them apart.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection
from typing import Any

PR_SET_PDEATHSIG = 1
"""The ``prctl`` option that asks the kernel for a signal when the parent dies (linux/prctl.h)."""
POLL_S = 1.0
"""How often the fallback watch checks that the parent is alive."""
JOIN_S = 5.0
"""How long stopping a child waits for it to exit before it is terminated (and again after)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``), met as Ctrl-C is: the children are stopped, what can be resumed says how."""


class ChildGone(RuntimeError):
    """The child process died (or closed its pipe) before it answered."""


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


def watch_parent(parent: int, interval_s: float = POLL_S, kernel: bool = True) -> None:
    """End this process when process ``parent`` (the one that started it) ends.

    Call it first thing in a child. ``kernel``: the parent's main thread started this child, so the
    kernel's signal may be used (it comes when the starting *thread* ends). If the parent is already
    gone (it died between starting the child and this call), the child exits at once.
    """
    if not (kernel and _kernel_watch()):
        threading.Thread(target=_poll, args=(parent, interval_s), daemon=True, name="parent-watch").start()
    if os.getppid() != parent:
        os._exit(1)


def become_child(parent: int, kernel: bool = True) -> None:
    """What a child does first: ignore Ctrl-C (the parent handles it) and die with ``parent``.

    Also the initializer of a study's worker processes (``initargs=(os.getpid(),)``).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent, kernel=kernel)


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore Ctrl-C in this process while the block starts child processes (they inherit the setting).

    Only the main thread may change signal handling; elsewhere the block runs unchanged (the child then
    sets SIGINT aside itself, in :func:`become_child`, once it has imported the package).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _child_main(parent: int, kernel: bool, target: Callable[..., None], conn: Connection, *args: Any) -> None:
    """A child's life: become a child of ``parent``, then ``target(conn, *args)``."""
    become_child(parent, kernel)
    target(conn, *args)


def serve(conn: Connection, handle: Callable[[Any], tuple[str, Any]], stop_on_error: bool = True) -> None:
    """The child's side of the protocol: ``("ready", None)``, then each message answered with ``handle(message)``
    until ``None`` or the parent's end of the pipe closes.

    An exception in ``handle`` is answered ``("error", "Type: message")``. An error answer (raised, or a
    ``("error", text)`` that ``handle`` returns) ends the child when ``stop_on_error``.
    """
    try:
        conn.send(("ready", None))
        while True:
            message = conn.recv()
            if message is None:
                return
            try:
                reply = handle(message)
            except Exception as err:  # noqa: BLE001 - the parent reports it
                reply = ("error", f"{type(err).__name__}: {err}")
            conn.send(reply)
            if reply[0] == "error" and stop_on_error:
                return
    except (EOFError, OSError):
        return


class Child:
    """A child process running ``target(conn, *args)`` (a module-level function), and the parent's end of its pipe.

    Started with spawn, with Ctrl-C ignored and the watch on this process (see the module docstring);
    ``daemon``, so it does not outlive a parent that exits normally either.
    """

    def __init__(self, target: Callable[..., None], args: tuple[Any, ...] = (), name: str | None = None) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child_end = ctx.Pipe()
        kernel = threading.current_thread() is threading.main_thread()
        self.process = ctx.Process(
            target=_child_main, args=(os.getpid(), kernel, target, child_end, *args), name=name, daemon=True
        )
        try:
            with sigint_ignored():
                self.process.start()
        finally:
            child_end.close()
        self._stopping = False

    @property
    def pid(self) -> int:
        """The child's process id."""
        return int(self.process.pid or 0)

    def exit_note(self) -> str:
        """`` with exit code N`` once the child has ended (after a short wait), else nothing."""
        self.process.join(timeout=1.0)
        code = self.process.exitcode
        return f" with exit code {code}" if code is not None else ""

    def send(self, message: Any) -> None:
        """Send ``message`` to the child; :class:`ChildGone` if it is no longer there."""
        try:
            self.conn.send(message)
        except (OSError, ValueError) as err:
            raise ChildGone(f"child process {self.pid} is gone") from err

    def recv(self, timeout_s: float | None = None) -> tuple[str, Any]:
        """The child's next ``(tag, payload)``; :class:`ChildGone` if it died, ``TimeoutError`` after ``timeout_s``."""
        try:
            if timeout_s is not None and not self.conn.poll(timeout_s):
                raise TimeoutError(f"child process {self.pid} did not answer within {timeout_s:g} s")
            tag, payload = self.conn.recv()
        except (EOFError, OSError) as err:
            raise ChildGone(f"child process {self.pid} is gone") from err
        return tag, payload

    def stop(self, ask: bool = True) -> None:
        """End the child (idempotent): :meth:`begin_stop`, then :meth:`end_stop`."""
        self.begin_stop(ask)
        self.end_stop()

    def begin_stop(self, ask: bool = True) -> None:
        """Ask the child to end with ``None`` when ``ask`` (it is idle), else terminate it at once (what it would
        send is not wanted). A pool begins to stop every child before it waits for any."""
        if self._stopping:
            return
        self._stopping = True
        try:
            if ask:
                self.conn.send(None)
            else:
                self.process.terminate()
        except (OSError, ValueError):
            pass

    def end_stop(self) -> None:
        """Wait for the child to exit (terminated if it has not within :data:`JOIN_S`) and close the pipe."""
        self.begin_stop()
        self.process.join(timeout=JOIN_S)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=JOIN_S)
        self.conn.close()
