"""Cached recordings that cannot serve their cells are named in a warning and recorded again, never a traceback."""

import logging
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.study.backends import LocalBackend
from mirror_imitation.apps.study.replays import record_stream, record_twin
from mirror_imitation.apps.study.runner import run_study
from mirror_imitation.apps.study.spec import StudySpec
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.keycache import load_stream, load_twin, stream_path, twin_path
from mirror_imitation.experiment.recordfiles import write_recording
from mirror_imitation.fileio import CACHE_ENV, cache_dir

pytestmark = pytest.mark.e2e

SMALL = {"n_test": 3, "dataset_n": 240, "max_frames": 300, "step_deg": 6.0, "encoder": "pixels:8"}
CONFIG = ExperimentConfig.from_preset("best", t=3, **SMALL)
KEY_DIM = 192  # pixels:8: 8 x 8 pixels x 3 colours


def _rewrite(path: Path, change) -> None:
    """Change a recording's arrays and write it back whole, with the (keyed) digest of its new content (so what
    is caught is the change itself, not the digest: an edit without it is damage, tests/experiment/test_recordfiles.py)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files if k not in ("digest", "keyed")}
    change(arrays)
    assert write_recording(path, **arrays)


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One scratch cache for the module (each test leaves its recordings whole again)."""
    folder = tmp_path_factory.mktemp("cache")
    dataset = cache_dir() / f"babbling-{CONFIG.dataset_config().key()}.npz"
    if dataset.is_file():  # content-addressed: a copy of the shared one saves building it again
        shutil.copyfile(dataset, folder / dataset.name)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(folder))
        yield folder


def _same(a, b) -> None:
    for name in ("postures", "values", "keys"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize(
    "damage, said",
    [
        (lambda a: a.pop("postures"), "lacks postures"),
        (lambda a: a.update(keys=a["keys"][:, :5]), "keys of width 5, but its encoder makes keys of width 192"),
        (lambda a: a.update(values=a["values"][:2]), "values of shape"),
        (lambda a: a.update(postures=a["postures"][:, :4]), "postures of shape"),
    ],
)
def test_a_broken_stream_is_named_and_recorded_again(
    cache: Path, caplog: pytest.LogCaptureFixture, damage, said: str
) -> None:
    good = record_stream(CONFIG, 4)
    _rewrite(stream_path(CONFIG), damage)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert load_stream(CONFIG, 4, KEY_DIM) is None
        again = record_stream(CONFIG, 4, key_dim=KEY_DIM)
    assert f"the recording {stream_path(CONFIG)} " in caplog.text and said in caplog.text
    _same(again, good)
    assert load_stream(CONFIG, 4, KEY_DIM) is not None


def test_a_stale_stream_is_recorded_again_not_extended(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    record_stream(CONFIG, 3)

    def change(arrays: dict) -> None:
        arrays["postures"][1] += 1.0

    _rewrite(stream_path(CONFIG), change)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        grown = record_stream(CONFIG, 6)
    assert (
        "does not match its babbling stream from frame 1 on" in caplog.text and str(stream_path(CONFIG)) in caplog.text
    )
    (cache / "recordings" / stream_path(CONFIG).name).unlink()
    _same(grown, record_stream(CONFIG, 6))


@pytest.mark.parametrize(
    "damage, said",
    [
        (lambda a: a.pop("keys/showcase"), "lacks the keys of the test set 'showcase'"),
        (lambda a: a.update({"keys/showcase": a["keys/showcase"][:, :7]}), "of width 7"),
        (lambda a: a.update({"keys/showcase": a["keys/showcase"][:3]}), "holds 3 keys for the test set 'showcase'"),
    ],
)
def test_a_broken_twin_is_named_and_recorded_again(
    cache: Path, caplog: pytest.LogCaptureFixture, damage, said: str
) -> None:
    good = record_twin(CONFIG)  # recorded by the first case, read from the cache by the others
    _rewrite(twin_path(CONFIG), damage)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        again = record_twin(CONFIG)
    assert f"the recording {twin_path(CONFIG)} " in caplog.text and said in caplog.text
    assert good.keys.keys() == again.keys.keys()
    for key in good.keys:
        np.testing.assert_array_equal(good.keys[key], again.keys[key])
    assert load_twin(CONFIG, {k: len(v) for k, v in good.keys.items()}, KEY_DIM) is not None


def test_a_study_rerecords_what_it_cannot_use(cache: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    spec = {"name": "rec", "presets": ["best"], "seeds": 0, "grid": {"t": [3]}, "fixed": SMALL}
    first = run_study(StudySpec.from_mapping(spec), tmp_path / "a", LocalBackend(1), progress=False)
    config = first.cells[0].config
    _rewrite(stream_path(config), lambda a: a.update(keys=a["keys"][:, :5]))
    _rewrite(twin_path(config), lambda a: a.pop("keys/showcase"))
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        second = run_study(StudySpec.from_mapping(spec), tmp_path / "b", LocalBackend(1), progress=False)
    assert str(stream_path(config)) in caplog.text and str(twin_path(config)) in caplog.text
    timing = ("seconds_phase1", "seconds_phase2")
    assert [{k: v for k, v in m.items() if k not in timing} for m in second.results.values()] == [
        {k: v for k, v in m.items() if k not in timing} for m in first.results.values()
    ]
