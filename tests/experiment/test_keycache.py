"""The key cache: a run that reuses recorded frames and twin keys gives the metrics of one that makes them all."""

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from conftest import link_cache  # type: ignore[import-not-found]
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.experiment import keycache, phase1, pipeline
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.fileio import cache_dir

pytestmark = pytest.mark.e2e

SMALL = dict(encoder="pixels:8", n_test=3, dataset_n=240, max_frames=300, step_deg=6.0)
TIMING = ("seconds_phase1", "seconds_phase2")


def _config(**extra: object) -> ExperimentConfig:
    return ExperimentConfig.from_preset("best", **{**SMALL, "t": 5, **extra})


def _metrics(config: ExperimentConfig, out: Path, cache: bool) -> dict:
    metrics = run_experiment(config, out, progress=False, cache=cache).metrics()
    return {k: v for k, v in metrics.items() if k not in TIMING}


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache of its own for the recordings, linking everything else from the real one (the dataset, the URDFs):
    a warm cache's dataset is read, not built again for the module."""
    return link_cache(cache_dir(), tmp_path_factory.mktemp("cache") / "cache")


@pytest.fixture
def in_cache(cache: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The module's cache, with no recordings in it."""
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(cache))
    for path in keycache.recordings_dir().glob("*.npz"):
        path.unlink()
    return cache


@pytest.fixture(scope="module")
def recorded(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict[str, bytes]]:
    """The metrics of :func:`_config`'s run with the key cache, and the bytes of the recordings it made (once for
    the module: a test that harms a recording starts from these, as if it had just made them)."""
    with pytest.MonkeyPatch.context() as m:
        m.setenv("MIRROR_IMITATION_CACHE", str(cache))
        for path in keycache.recordings_dir().glob("*.npz"):
            path.unlink()
        metrics = _metrics(_config(), tmp_path_factory.mktemp("recorded") / "run", cache=True)
        made = {path.name: path.read_bytes() for path in keycache.recordings_dir().glob("*.npz")}
    assert len(made) == 2, sorted(made)  # the stream and the twin
    return metrics, made


@pytest.fixture
def recordings(in_cache: Path, recorded: tuple[dict, dict[str, bytes]]) -> dict:
    """The module's cache holding :func:`recorded`'s recordings; the metrics of the run that made them."""
    metrics, made = recorded
    for name, data in made.items():
        (keycache.recordings_dir() / name).write_bytes(data)
    return metrics


def _no_rendering(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a cached run rendered or encoded")

    monkeypatch.setattr(phase1, "observe", refuse)
    monkeypatch.setattr(pipeline, "twin_sets_kept", refuse)


def test_a_repeated_run_renders_nothing_and_gives_the_same_metrics(
    in_cache: Path, recorded: tuple[dict, dict[str, bytes]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first run with the cache (which records) is :func:`recorded`'s; this test runs without the cache, and
    replays what that run recorded."""
    config = _config()
    plain = _metrics(config, tmp_path / "plain", cache=False)
    assert not list(keycache.recordings_dir().glob("*.npz")), "an uncached run writes no recording"
    first, made = recorded
    assert first == plain
    assert sorted(made) == sorted([keycache.stream_path(config).name, keycache.twin_path(config).name])
    for name, data in made.items():
        (keycache.recordings_dir() / name).write_bytes(data)
    with monkeypatch.context() as m:
        _no_rendering(m)
        assert _metrics(config, tmp_path / "second", cache=True) == plain
    other = _config(eps=0.5, rule="cosine", d=0.05)  # the same stream and twin, another memory
    assert keycache.stream_path(other) == keycache.stream_path(config)
    assert keycache.twin_path(other) == keycache.twin_path(config)
    assert _metrics(other, tmp_path / "other", cache=True) == _metrics(other, tmp_path / "other-plain", cache=False)


def test_a_run_that_needs_more_frames_extends_the_recording(in_cache: Path, tmp_path: Path) -> None:
    short, long = _config(t=3), _config(t=12)
    _metrics(short, tmp_path / "short", cache=True)
    before = len(keycache.load_stream(short))
    assert _metrics(long, tmp_path / "long", cache=True) == _metrics(long, tmp_path / "plain", cache=False)
    grown = keycache.load_stream(long)
    assert len(grown) > before
    fresh = tmp_path / "fresh-cache"
    fresh.mkdir()
    for name in in_cache.glob("babbling-*.npz"):
        (fresh / name.name).symlink_to(name)
    with pytest.MonkeyPatch.context() as m:
        m.setenv("MIRROR_IMITATION_CACHE", str(fresh))
        _metrics(long, tmp_path / "once", cache=True)
        made_at_once = keycache.load_stream(long)
    for name in ("postures", "values", "keys"):
        np.testing.assert_array_equal(getattr(grown, name), getattr(made_at_once, name))


@pytest.mark.parametrize("harm", ["truncated", "foreign", "other-stream"])
def test_a_damaged_or_foreign_recording_is_named_and_made_again(
    harm: str, recordings: dict, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    plain = recordings
    path = keycache.stream_path(config)
    if harm == "truncated":
        path.write_bytes(path.read_bytes()[:300])
    elif harm == "foreign":
        path.write_bytes(keycache.twin_path(config).read_bytes())
    else:
        rec = keycache.load_stream(config)
        keycache.write_stream(config, keycache.StreamRecording(rec.postures + 1.0, rec.values, rec.keys, rec.encoder))
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert _metrics(config, tmp_path / "again", cache=True) == plain
    assert path.name in caplog.text and "recording it again" in caplog.text
    assert keycache.load_stream(config) is not None, "the recording made again is sound"


def test_a_twin_recording_without_a_test_set_is_made_again(
    recordings: dict, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    plain = recordings
    keys = keycache.load_twin(config).keys
    keycache.write_twin(config, keycache.TwinRecording({"showcase": keys["showcase"]}))
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert _metrics(config, tmp_path / "again", cache=True) == plain
    assert keycache.twin_path(config).name in caplog.text and "lacks the keys of the test set" in caplog.text


def test_a_cache_that_cannot_be_written_is_left_out_with_one_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache wants a folder")
    monkeypatch.setattr(keycache, "recordings_dir", lambda: blocker / "recordings")
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert not keycache.cache_usable()
    assert caplog.text.count("cannot be written") == 1 and "goes without it" in caplog.text
    monkeypatch.undo()
    assert keycache.cache_usable()


def test_a_recording_keeps_the_encoders_nan_keys_but_not_nan_postures(
    in_cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    rng = np.random.default_rng(0)
    keys = rng.uniform(0, 1, (4, 6)).astype(np.float32)
    keys[1, 2] = np.nan  # what the encoder gave: a replay must meet it, as the run that recorded it did
    good = keycache.StreamRecording(rng.normal(size=(4, 10)), rng.normal(size=(4, 2)), keys, "pixels:8")
    keycache.write_stream(config, good)
    found = keycache.load_stream(config)
    assert found is not None and np.isnan(found.keys[1, 2])
    keycache.write_twin(config, keycache.TwinRecording({"heldout": keys}))
    assert np.isnan(keycache.load_twin(config).keys["heldout"][1, 2])
    postures = good.postures.copy()
    postures[0, 0] = np.inf
    keycache.write_stream(config, keycache.StreamRecording(postures, good.values, keys, "pixels:8"))
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_stream(config) is None
    assert "postures or values that are not finite" in caplog.text


def test_a_postures_file_edited_in_place_is_not_answered_from_its_old_recording(in_cache: Path, tmp_path: Path) -> None:
    posts = tmp_path / "posts.json"
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", body="mujoco-icub", postures_file=str(posts))
    posts.write_text(json.dumps([[10.0 * i, 5, 0, 20, 0, -10.0 * i, 5, 0, 20, 0] for i in range(3)]))
    first = pipeline.build(config).twin_keys(cache=True)["postures"]
    posts.write_text(json.dumps([[-30, 40, 10, 60, 0, -40, 30, 0, 50, 10]] * 3))  # the same path, other postures
    edited = pipeline.build(config)
    again, uncached = edited.twin_keys(cache=True)["postures"], edited.twin_keys(cache=False)["postures"]
    assert not np.array_equal(again, first), "the edited file was answered with the keys of the old postures"
    np.testing.assert_array_equal(again, uncached)
