"""Where a study's tasks run: local processes (every core by default) or a Ray cluster.

A backend runs picklable module-level functions on argument tuples and yields
their results as they complete. Tasks talk to each other only through the
content-addressed recording cache (atomic files), so the same study gives
the same table on either backend.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from mirror_imitation.fileio import CACHE_ENV

log = logging.getLogger(__name__)


class Backend(Protocol):
    """Runs ``fn(*args)`` for each argument tuple; yields the results as they complete."""

    name: str

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """The results of ``fn(*args)`` for every ``args`` in ``tasks``, in completion order."""
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


class LocalBackend:
    """Worker processes on this machine (``workers`` = 1 runs the tasks in this process, in order)."""

    def __init__(self, workers: int | None = None) -> None:
        count = workers if workers is not None else (os.cpu_count() or 1)
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"--workers must be a whole number >= 1, got {workers!r}")
        self.workers = count
        self.name = f"local ({count} worker{'s' if count > 1 else ''})"
        self._pool: ProcessPoolExecutor | None = None

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Run the tasks; a worker that dies stops the study with an error naming the task's function."""
        if self.workers == 1:
            for args in tasks:
                yield fn(*args)
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        pending: set[Future[Any]] = {self._pool.submit(fn, *args) for args in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            raise

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


def _reachable(address: str, timeout_s: float = 3.0) -> None:
    """Fail at once, with a clear message, if nothing listens at a Ray ``host:port`` address."""
    host, sep, port = address.rpartition(":")
    if address == "auto":
        return
    if not sep or not port.isdigit():
        raise ValueError(
            f"--address must be host:port of a Ray cluster's head (e.g. 127.0.0.1:6379) or 'auto', got {address!r}"
        )
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        raise ValueError(
            f"cannot reach a Ray cluster at {address} ({err.strerror or err}); start one with `ray start --head` or drop --address"
        ) from err


class RayBackend:
    """Ray tasks: on a local instance started here (``address`` None) or on the cluster at ``address``."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        try:
            import ray
        except ModuleNotFoundError as err:
            raise ModuleNotFoundError('the Ray backend needs the ray extra: pip install -e ".[ray]"') from err
        if address is not None:
            _reachable(address)
        env = {CACHE_ENV: os.environ[CACHE_ENV]} if CACHE_ENV in os.environ else {}
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            options: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": env},
            }
            if address is None:
                options["num_cpus"] = num_cpus or os.cpu_count() or 1
            try:
                ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise ValueError(f"cannot start or join Ray at {address or 'a local instance'}: {err}") from err
        self.name = f"ray ({address or 'local instance'})"

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Run each task as a Ray task; yield the results as they complete."""
        remote = self._ray.remote(fn)
        refs = [remote.remote(*args) for args in tasks]
        while refs:
            done, refs = self._ray.wait(refs, num_returns=1)
            yield self._ray.get(done[0])

    def close(self) -> None:
        """Shut down the local Ray instance this backend started (a cluster is left running)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


def make_backend(name: str, *, workers: int | None = None, address: str | None = None) -> Backend:
    """``local`` or ``ray``; the error lists the choices."""
    if name == "local":
        if address is not None:
            raise ValueError("--address goes with --backend ray")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    raise ValueError(f"unknown backend {name!r}; backends: local, ray")
