"""Study backends: the registry, workers that leave Ctrl-C to the study and die with it, Ray's join errors."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mirror_imitation.apps.study.backends import BACKENDS, LocalBackend, join_error, make_backend
from mirror_imitation.fileio import CACHE_ENV

STUDY = ["study", "--preset", "best", "--grid", "t=3,6,9,12", "--seeds", "0-7", "--workers", "2", "--no-progress"]
"""Enough cells (32) that a quiet machine is still recording when the Ctrl-C comes (8 finished first)."""
SMALL = ["--set", "encoder=pixels:8", "--set", "n_test=3", "--set", "dataset_n=240", "--set", "step_deg=6"]


def test_the_backends_are_a_registry_with_docs() -> None:
    assert {"local", "ray"} <= set(BACKENDS.names())
    assert all(BACKENDS.get(name).doc for name in BACKENDS.names())
    assert isinstance(make_backend("local", workers=1), LocalBackend)
    with pytest.raises(ValueError, match="unknown study backend 'dask'; known: local, ray"):
        make_backend("dask")
    with pytest.raises(ValueError, match="an address goes with the ray backend"):
        make_backend("local", address="127.0.0.1:6379")


def test_a_ray_join_failure_says_how_to_pass_token_authentication() -> None:
    # What Ray 2.60 raised when a study joined a real `ray start --head` by host:port without the token
    refusal = ConnectionError("Failed to connect to Ray cluster at 192.0.2.2:6399")
    message = join_error("127.0.0.1:6399", refusal)
    assert message.startswith("cannot join the Ray cluster at 127.0.0.1:6399 (Failed to connect")
    assert "token authentication" in message and "address auto" in message and "RAY_AUTH_MODE=token" in message
    assert "RAY_AUTH_TOKEN" in message and "RAY_AUTH_MODE=disabled" in message and "\n" not in message
    assert join_error(None, RuntimeError("no\nspace left")) == "cannot start Ray (a local instance): no space left"


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (read from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _sigint_as_from_a_terminal() -> None:
    """In the child: Ctrl-C at its default, as a terminal leaves it (a suite started in the background of a
    non-interactive shell has SIGINT ignored, and the study would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _study_with_workers(tmp_path: Path) -> tuple[subprocess.Popen, list[int], Path]:
    """A real 2-worker study in its own process group (a fresh cache, so its workers stay busy a while),
    once its two workers and the resource tracker have started."""
    cache = tmp_path / "cache"
    err = tmp_path / "stderr.txt"
    env = {**os.environ, CACHE_ENV: str(cache), "PYTHONPATH": os.pathsep.join(sys.path)}
    argv = [sys.executable, "-m", "mirror_imitation.cli", *STUDY, "--out", str(tmp_path / "s"), *SMALL]
    process = subprocess.Popen(
        argv,
        env=env,
        start_new_session=True,
        stderr=err.open("w"),
        stdout=subprocess.DEVNULL,
        preexec_fn=_sigint_as_from_a_terminal,
    )
    deadline = time.monotonic() + 180
    while len(_children(process.pid)) < 3 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    time.sleep(1.0)  # the workers are importing or recording now
    children = _children(process.pid)
    assert len(children) >= 3, err.read_text()
    return process, children, err


def _gone(pids: list[int], within_s: float) -> list[int]:
    deadline = time.monotonic() + within_s
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if _alive(p)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    return left


@pytest.mark.e2e
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_and_the_resource_tracker_die_with_a_killed_study(tmp_path: Path) -> None:
    process, children, _ = _study_with_workers(tmp_path)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert _gone(children, 10.0) == [], "workers outlived the study's kill -9"
    shutil.rmtree(tmp_path / "cache", ignore_errors=True)


@pytest.mark.e2e
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_stops_the_study_with_its_resume_command_and_no_worker_traceback(tmp_path: Path) -> None:
    process, children, err = _study_with_workers(tmp_path)
    os.killpg(process.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    assert process.wait(timeout=60) == 130
    assert _gone(children, 10.0) == []
    text = err.read_text()
    assert f"mirror-imitation study --resume {tmp_path / 's'}" in text and "Traceback" not in text, text
