"""Where a study's tasks run: local processes (every core by default) or a Ray cluster.

A backend runs picklable module-level functions on argument tuples and yields
their results as they complete. Tasks talk to each other only through the
content-addressed recording cache (atomic files), so the same study gives
the same table on either backend. The backends are entries of
:data:`BACKENDS` (a :class:`~mirror_imitation.registry.Registry`; a package
adds one through the entry-point group ``mirror_imitation.study_backends``):
each is a factory ``(workers, address) -> Backend``.

Joining a Ray cluster: Ray 2.60 turns on token authentication, so a process
joins a cluster only with its token. On the head node (where ``ray start
--head`` ran, which saves the token in ``~/.ray/auth_token``) join with the
address ``auto``; on another machine set ``RAY_AUTH_MODE=token`` and give
the cluster's token (``RAY_AUTH_TOKEN``, or ``RAY_AUTH_TOKEN_PATH`` to a copy
of the head's token file; see Ray's token-authentication docs) with the
head's ``host:port``; or, on a trusted network only, run the cluster and the
study with ``RAY_AUTH_MODE=disabled``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from mirror_imitation.children import become_child, sigint_ignored
from mirror_imitation.experiment.workercount import check_workers
from mirror_imitation.fileio import CACHE_ENV
from mirror_imitation.registry import Registry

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
        check_workers(count, "study --workers")  # each is a process that builds its own simulators and encoders
        self.workers = count
        self.name = f"local ({count} worker{'s' if count > 1 else ''})"
        self._pool: ProcessPoolExecutor | None = None

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Run the tasks; a worker that dies stops the study with an error naming the task's function.

        The workers ignore Ctrl-C and die with this process (:mod:`mirror_imitation.children`);
        when anything stops the run (Ctrl-C, a failed task) they are stopped at
        once, losing only the tasks still running.
        """
        if self.workers == 1:
            for args in tasks:
                yield fn(*args)
            return
        with sigint_ignored():  # the pool starts its workers as tasks are submitted
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    self.workers,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=become_child,
                    initargs=(os.getpid(),),
                )
            pending: set[Future[Any]] = {self._pool.submit(fn, *args) for args in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            self._stop_workers()
            raise

    def _stop_workers(self) -> None:
        """End the worker processes now (the pool has no public way to; its ``_processes`` are the workers)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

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
        if address is None and num_cpus is not None:
            check_workers(num_cpus, "study --workers")  # a local instance runs a worker process per CPU it is given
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
            except Exception as err:  # Ray raises ConnectionError, RuntimeError or its own AuthenticationError
                raise ValueError(join_error(address, err)) from err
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


def join_error(address: str | None, err: BaseException) -> str:
    """The message for Ray refusing to start or join; joining an address says how to pass token authentication.

    Ray 2.60 clusters use token authentication, and a driver without the token
    fails with only "Failed to connect" (the reason goes to Ray's log), so every
    failure to join a reachable address explains the ways in (measured against
    a real ``ray start --head``).
    """
    text = " ".join(str(err).split())
    first = text[:200] + ("..." if len(text) > 200 else "")
    if address is None:
        return f"cannot start Ray (a local instance): {first}"
    return (
        f"cannot join the Ray cluster at {address} ({first}); Ray clusters use token authentication: "
        "on the head node join with the address auto; from another machine set RAY_AUTH_MODE=token and the "
        "cluster's token (RAY_AUTH_TOKEN, or RAY_AUTH_TOKEN_PATH to a copy of the head's ~/.ray/auth_token; see "
        "Ray's token-authentication docs); on a trusted network only, start the cluster and the study with "
        "RAY_AUTH_MODE=disabled"
    )


def _local(workers: int | None = None, address: str | None = None) -> Backend:
    if address is not None:
        raise ValueError("an address goes with the ray backend; the local backend runs on this machine")
    return LocalBackend(workers)


def _ray(workers: int | None = None, address: str | None = None) -> Backend:
    return RayBackend(address, workers)


BACKENDS: Registry[Callable[..., Backend]] = Registry("study backend", "mirror_imitation.study_backends")
"""The study backends by name: factories ``(workers=None, address=None) -> Backend``."""
BACKENDS.register("local", _local, doc="worker processes on this machine (workers: how many; default every core)")
BACKENDS.register(
    "ray", _ray, doc="Ray tasks: a local instance (workers: its CPUs), or the cluster at address host:port or auto"
)


def make_backend(name: str, *, workers: int | None = None, address: str | None = None) -> Backend:
    """The backend registered as ``name`` (see :data:`BACKENDS`); the error lists the choices."""
    return BACKENDS.load(name)(workers=workers, address=address)
