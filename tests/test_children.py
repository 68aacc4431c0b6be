"""Child processes (mirror_imitation.children): the pipe protocol, Ctrl-C set aside, death with the parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import pytest

import mirror_imitation
from mirror_imitation.children import Child, ChildGone, serve, sigint_ignored

SRC = str(Path(mirror_imitation.__file__).parents[1])


def _echo(conn: Connection, stop_on_error: bool) -> None:
    """A child that answers ``n`` with ``("double", 2 n)``; a string is an error."""

    def handle(message: Any) -> tuple[str, Any]:
        if isinstance(message, str):
            raise ValueError(f"not a number: {message}")
        return ("double", 2 * message)

    serve(conn, handle, stop_on_error)


def _ignores_sigint(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status").read_text()
    mask = int(next(line for line in status.splitlines() if line.startswith("SigIgn:")).split()[1], 16)
    return bool(mask & (1 << (signal.SIGINT - 1)))


def _gone(pid: int, within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def test_a_child_answers_each_message_and_ends_when_asked() -> None:
    child = Child(_echo, (False,), name="test-echo")
    try:
        assert child.recv(60) == ("ready", None)
        child.send(21)
        assert child.recv(30) == ("double", 42)
        child.send("x")
        assert child.recv(30) == ("error", "ValueError: not a number: x")
        child.send(1)  # an error does not end it unless asked to
        assert child.recv(30) == ("double", 2)
    finally:
        child.stop()
    assert child.process.exitcode == 0
    child.stop()  # idempotent


def test_an_error_ends_a_child_that_stops_on_errors_and_a_dead_child_is_child_gone() -> None:
    child = Child(_echo, (True,))
    try:
        assert child.recv(60)[0] == "ready"
        child.send("x")
        assert child.recv(30)[0] == "error"
        child.process.join(30)
        assert child.process.exitcode == 0
        with pytest.raises(ChildGone):
            child.recv(5)
    finally:
        child.stop()


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads signal masks from /proc")
def test_a_child_ignores_ctrl_c_and_this_process_keeps_its_handler() -> None:
    before = signal.getsignal(signal.SIGINT)
    child = Child(_echo, (False,))
    try:
        assert child.recv(60)[0] == "ready"
        assert _ignores_sigint(child.pid)
        assert signal.getsignal(signal.SIGINT) is before
        os.kill(child.pid, signal.SIGINT)
        child.send(2)
        assert child.recv(30) == ("double", 4)
    finally:
        child.stop(ask=False)
    assert child.process.exitcode == -signal.SIGTERM


def test_a_child_started_from_another_thread_outlives_that_thread() -> None:
    """The kernel's parent-death signal follows the starting thread; a child started elsewhere is watched by pid."""
    made: list[Child] = []

    def start() -> None:
        child = Child(_echo, (False,))
        made.append(child)
        assert child.recv(60)[0] == "ready"  # the child watches its parent by now; then this thread ends

    starter = threading.Thread(target=start)
    starter.start()
    starter.join()
    child = made[0]
    try:
        time.sleep(1.0)
        child.send(5)
        assert child.recv(30) == ("double", 10)
    finally:
        child.stop()


def test_sigint_ignored_changes_nothing_off_the_main_thread() -> None:
    seen: list[object] = []

    def probe() -> None:
        with sigint_ignored():
            seen.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    assert seen == [signal.getsignal(signal.SIGINT)]
    with sigint_ignored():
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN


@pytest.mark.skipif(sys.platform != "linux", reason="kill -9 of a process group member, read from /proc")
def test_a_child_dies_with_a_parent_killed_without_cleaning_up(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import sys, time
        from mirror_imitation.children import Child
        from test_children import _echo

        child = Child(_echo, (False,))
        assert child.recv(60)[0] == "ready"
        print(child.pid, flush=True)
        time.sleep(120)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, str(Path(__file__).parent)])}
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    try:
        pid = int(parent.stdout.readline())
        parent.kill()
        parent.wait(30)
        assert _gone(pid, 15), f"child {pid} outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
