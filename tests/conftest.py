"""Fixtures shared by the whole suite, and how the suite runs on several cores.

``make test`` runs pytest with pytest-xdist (``-n auto --dist loadgroup``): every test goes
to whichever worker is free, except the tests of a module that share one of that module's
own module-scoped fixtures (a small real run, a robot, renders): :func:`pytest_collection_modifyitems`
puts them in one ``xdist_group`` so that the fixture is made once, on one worker. A test can
also name its group itself with ``@pytest.mark.xdist_group("name")``.

Parallel workers are safe here because every port is a free one (port 0), every results
folder is a ``tmp_path``, and the shared cache (``~/.cache/mirror-imitation``) is
content-addressed and written atomically: two workers that make the same entry write the
same bytes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

import pytest

from mirror_imitation.fileio import CACHE_ENV, cache_dir
from mirror_imitation.posture.codec import PostureCodec


@pytest.fixture(autouse=True)
def _package_logger_restored() -> Iterator[None]:
    """Put the package's logger back as it was after each test: a CLI run in this process (``-q`` sets it to
    errors only) would otherwise hide the warnings a later test on the same worker checks with ``caplog``."""
    logger = logging.getLogger("mirror_imitation")
    level, handlers = logger.level, list(logger.handlers)
    yield
    logger.setLevel(level)
    for handler in list(logger.handlers):
        if handler not in handlers:
            logger.removeHandler(handler)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Keep the tests that share a module-scoped fixture of their own module on one xdist worker."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None or not isinstance(item, pytest.Function):
            continue
        module = item.module.__name__ if item.module is not None else None
        for defs in item._fixtureinfo.name2fixturedefs.values():
            if any(d.scope == "module" and getattr(d.func, "__module__", None) == module for d in defs):
                item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
                break


@pytest.fixture(scope="session")
def codec() -> PostureCodec:
    """The packaged posture VAE (H and G), loaded once per worker."""
    return PostureCodec.default()


@pytest.fixture
def linked_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., Path]:
    """A factory of private caches: ``make(name, without=...)`` points the cache at a new folder and returns it.

    The new folder links every entry of the real cache (datasets, URDFs, ONNX cuts, VAEs) except
    those named in ``without`` (by default the study recordings), so that a test sees those made
    from nothing without rebuilding the rest, and never deletes what other tests (or workers) read.
    """
    real = cache_dir()

    def make(name: str, without: Collection[str] = ("recordings",)) -> Path:
        private = tmp_path / name
        private.mkdir()
        for entry in real.iterdir():
            if entry.name not in without and not entry.name.startswith("."):
                (private / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
        monkeypatch.setenv(CACHE_ENV, str(private))
        return private

    return make
