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
import os
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

import pytest

from mirror_imitation.fileio import CACHE_ENV, cache_dir
from mirror_imitation.perception.vit_onnx import SPINNING_ENV
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.torchload import WAIT_POLICY

os.environ.setdefault(SPINNING_ENV, "0")
os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
"""Thread pools wait without spinning in the suite, its CLIs and workers: two xdist workers share two cores, and a
pool spinning in one took the core the other worked on. onnxruntime's (:data:`~mirror_imitation.perception.vit_onnx.
SPINNING_ENV`): DINOv2 on 64 images, two processes at once, 18 CPU s each spinning, 13-14 without. torch's OpenMP
(what :mod:`mirror_imitation.torchload` sets before it imports torch, set here because collecting a module that
calls ``pytest.importorskip("torch")`` imports torch first): the self-model and VAE tests 84.5 -> 67.0 CPU s. The
numbers are the same to the bit either way. Set before the workers start, so they inherit both."""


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


class SmallRuns:
    """Small real runs, each made once per worker and shared by every test that only reads its folder or metrics.

    ``runs(config)`` runs ``config`` into a folder of its own the first time and returns ``(folder, metrics)``
    (a fresh copy of the metrics each call); a test that edits a folder copies it first. A run repeated with the
    same config gives the same files bit for bit but the times, so sharing one proves what a run of its own did.
    The tests that share a run are kept on one worker by an ``xdist_group`` named after it
    (:func:`small_run_group`).
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        self._made: dict[str, tuple[Path, dict[str, object]]] = {}

    def __call__(self, config) -> tuple[Path, dict[str, object]]:  # type: ignore[no-untyped-def]
        """The folder and metrics of ``config``'s run (an ExperimentConfig), made now if this worker has none."""
        import copy

        from mirror_imitation.apps.run.batch import run_experiment

        key = config.config_hash()
        if key not in self._made:
            out = self.root / key
            self._made[key] = (out, run_experiment(config, out, progress=False).metrics())
        out, metrics = self._made[key]
        return out, copy.deepcopy(metrics)


TINY_SELF_MODEL: dict[str, object] = dict(
    body="mujoco-icub",
    encoder="selfmodel:embed",
    t=5,
    dataset_n=240,
    focus="align:warmup=4",
    self_frames=12,
    self_res=16,
    self_epochs=2,
    self_width=4,
    self_depth=2,
    self_embed=8,
)
"""The smallest real self-model run's settings (12 self-images of 16 px, a 2-layer network of 4 channels trained
2 epochs) over ``imitate``: for the tests of the stage that trains it and of the modes that use it."""


def small_run_group(name: str) -> pytest.MarkDecorator:
    """The ``xdist_group`` of the tests that share the small run ``name`` (a golden case), so it is made once."""
    return pytest.mark.xdist_group(f"small-run-{name}")


@pytest.fixture(scope="session")
def small_runs(tmp_path_factory: pytest.TempPathFactory) -> SmallRuns:
    """The small runs of this worker (see :class:`SmallRuns`)."""
    return SmallRuns(tmp_path_factory.mktemp("small-runs"))


@pytest.fixture
def small_ik_batches(monkeypatch: pytest.MonkeyPatch) -> None:
    """``build_dataset`` on batches of 200 wrist targets instead of the config's 20,000, for a test of a command
    that builds a dataset of a few dozen postures: the inverse kinematics runs on whole batches (at least two an
    arm) whatever ``n`` is. The default dataset's batch, so its content and key, is unchanged."""
    from dataclasses import replace

    from mirror_imitation.posture import babbling

    build = babbling.build_dataset
    monkeypatch.setattr(babbling, "build_dataset", lambda config, log=None: build(replace(config, batch=200), log))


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
        private = link_cache(real, tmp_path / name, without)
        monkeypatch.setenv(CACHE_ENV, str(private))
        return private

    return make


def link_cache(real: Path, private: Path, without: Collection[str] = ("recordings",)) -> Path:
    """Make the folder ``private`` and link into it every entry of the cache ``real`` but those named in ``without``
    (and hidden ones): what :func:`linked_cache` points the cache at, for a module-scoped fixture to use too."""
    private.mkdir()
    for entry in real.iterdir() if real.is_dir() else ():
        if entry.name not in without and not entry.name.startswith("."):
            (private / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
    return private


GOLDEN_FILE = Path(__file__).resolve().parent / "data" / "golden_metrics.json"
"""Small runs of each preset and what they gave (``python tests/experiment/test_golden.py`` records them)."""


def instruction_set() -> dict[str, object]:
    """What the numbers of a run depend on across machines: the CPU, numpy's kernels and OpenBLAS's settings.

    numpy and onnxruntime pick their kernels by the instruction set (AVX-512, AVX2, ...), so floats
    agree bit for bit on one machine but only to the last bits across CPUs.
    """
    import os
    import platform

    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    model = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    simd = [name for name in ("AVX512F", "AVX2", "AVX", "SSE42") if features.get(name)]
    return {
        "machine": platform.machine(),
        "cpu": model,
        "widest_simd": simd[0] if simd else "none",
        "numpy": np.__version__,
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE", ""),
    }


class Golden:
    """The recorded small runs, and the one rule for comparing a run against them.

    Across machines, integers, flags and names (pairs, frames, the frame cap, the encoder) must be
    exact, and floats must agree within ``REL`` relative (``ROUNDED`` lists, stored to 4 decimals,
    within one unit of their last place). On one machine a run is repeatable bit for bit: that is
    checked by running a case twice, not against this file.
    """

    REL = 1e-5
    TIMES = frozenset({"seconds_phase1", "seconds_phase2"})
    """Metrics that are times, not results: the only ones two runs on one machine may differ in."""
    ROUNDED = 1.5e-4
    TRAINED = frozenset({"imitate-self"})
    """Cases whose key is a network trained in the run: torch's kernels are chosen by the instruction set too, and
    a difference in the last bits of one step grows over the training, so their floats agree within
    ``TRAINED_REL`` relative and ``TRAINED_ROUNDED`` (percentage points) across machines. Measured: recorded on an
    AMD EPYC with AVX2, run on one with AVX-512, ``imitate-self`` differs by 4.0e-5 relative and 0.0027 points; a
    behaviour change moves a tiny run's errors by tenths of a point. On one machine it is still exact."""
    TRAINED_REL = 1e-3
    TRAINED_ROUNDED = 0.02
    THRESHOLD_NOTE = {
        "pairs": "a novelty decision (||v - A(k)|| > eps) near eps flipped",
        "frames": "a novelty decision near eps flipped, so phase 1 needed another number of frames",
        "frame_cap_hit": "phase 1 reached its frame cap on one machine only",
    }

    def __init__(self, path: Path = GOLDEN_FILE) -> None:
        import json

        data = json.loads(path.read_text())
        self.recorded_on: dict[str, object] = data["recorded_on"]
        self.cases: dict[str, dict[str, object]] = data["cases"]

    def config(self, case: str):  # type: ignore[no-untyped-def]
        """The ExperimentConfig of a recorded case."""
        from mirror_imitation.experiment.config import ExperimentConfig

        spec = self.cases[case]
        overrides = dict(spec["overrides"])  # type: ignore[call-overload]
        if "camera_offset" in overrides:
            overrides["camera_offset"] = tuple(overrides["camera_offset"])
        return ExperimentConfig.from_preset(spec["preset"], **overrides)  # type: ignore[arg-type]

    def mismatches(self, case: str, metrics: dict[str, object]) -> list[str]:
        """Every recorded metric of ``case`` that ``metrics`` does not match, each said with its rule."""
        import math

        here = instruction_set()
        where = f"(recorded on {self.recorded_on.get('cpu')} {self.recorded_on.get('widest_simd')}, here {here['cpu']} {here['widest_simd']})"
        rel, rounded = (self.TRAINED_REL, self.TRAINED_ROUNDED) if case in self.TRAINED else (self.REL, self.ROUNDED)
        out = []
        for key, want in self.cases[case]["metrics"].items():  # type: ignore[attr-defined]
            got = metrics[key]
            if isinstance(want, float) and isinstance(got, float):
                if not math.isclose(got, want, rel_tol=rel, abs_tol=0.0):
                    out.append(f"{case}: {key} {got!r} differs from {want!r} by more than {rel:g} relative {where}")
            elif isinstance(want, list) and all(isinstance(v, float) for v in want):
                if not isinstance(got, list) or len(got) != len(want):
                    out.append(f"{case}: {key} has {got!r}, recorded {want!r}")
                elif any(abs(g - w) > rounded for g, w in zip(got, want, strict=True)):
                    out.append(f"{case}: {key} {got!r} differs from {want!r} by more than {rounded:g} {where}")
            elif got != want:
                why = self.THRESHOLD_NOTE.get(key, "exact values must match on every machine")
                out.append(f"{case}: {key} is {got!r}, recorded {want!r}: {why} {where}")
        return out


@pytest.fixture(scope="session")
def golden() -> Golden:
    """The recorded small runs of each preset (tests/data/golden_metrics.json) and how to compare against them."""
    return Golden()


def _rewrite_npz(path: Path, **members: object) -> None:
    """Write the ``.npz`` ``path`` again with ``members`` in place of its own: an array, or a shape (a tuple) that
    the member's header declares while it holds nothing (a crafted header)."""
    import io
    import zipfile

    import numpy as np

    with zipfile.ZipFile(path) as zf:
        data = {info.filename: zf.read(info) for info in zf.infolist()}
    for name, value in members.items():
        buffer = io.BytesIO()
        if isinstance(value, tuple):
            header = {"descr": "<f8", "fortran_order": False, "shape": value}
            np.lib.format.write_array_header_1_0(buffer, header)
        else:
            np.save(buffer, np.asarray(value))
        data[f"{name}.npy"] = buffer.getvalue()
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, raw in data.items():
            zf.writestr(name, raw)


@pytest.fixture
def rewrite_npz() -> Callable[..., None]:
    """``rewrite(path, name=array_or_shape, ...)``: an ``.npz`` with some members replaced or given crafted headers."""
    return _rewrite_npz
