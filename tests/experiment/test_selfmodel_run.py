"""The smallest real run with a self-model as its key: fitted before phase 1, its curve and errors in the run folder."""

import importlib.util
import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_SELF_MODEL  # type: ignore[import-not-found]
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.apps.run.sinks import SELFMODEL_FIGURE
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytest.importorskip("torch")
if importlib.util.find_spec("mujoco") is None:  # not importorskip: MuJoCo must be imported after MUJOCO_GL is set
    pytest.skip("the self-model's e2e run uses the MuJoCo body (extra mujoco)", allow_module_level=True)

SMALL = {**TINY_SELF_MODEL, "n_test": 3}


def _config(**extra: object) -> ExperimentConfig:
    return ExperimentConfig.from_preset("imitate", **{**SMALL, **extra})


@pytest.mark.e2e
def test_a_run_keyed_by_a_self_model_fits_it_first_and_reports_it(
    linked_cache: Callable[..., Path], tmp_path: Path
) -> None:
    linked_cache("cache", without=("recordings", "selfmodel"))
    result = run_experiment(_config(), tmp_path / "run", progress=False)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    report = metrics["selfmodel"]
    assert report["frames"] == 12 and report["seconds_training"] > 0 and report["seconds_selfimages"] > 0
    assert np.isfinite(report["train_nmae_percent"]) and np.isfinite(report["heldout_nmae_percent"])
    assert metrics["key_dim"] == 16 and re.match(r"selfmodel:embed@[0-9a-f]{16}\|focus=align", metrics["encoder"])
    assert (tmp_path / "run" / SELFMODEL_FIGURE).is_file() and result.pairs == 5


@pytest.mark.e2e
def test_a_direct_answer_after_a_run_whose_keys_are_all_cached_fits_the_self_model(
    linked_cache: Callable[..., Path], tmp_path: Path
) -> None:
    """A second run of the same self-model reads phase 1 and the twin from the key cache, so nothing fitted the
    network before its direct answer was asked for (it raised 'the self-model is not fitted')."""
    linked_cache("cache", without=("recordings", "selfmodel"))
    run_experiment(_config(), tmp_path / "memory", progress=False, cache=True)
    direct = run_experiment(_config(answer="direct"), tmp_path / "direct", progress=False, cache=True)
    metrics = json.loads((tmp_path / "direct" / "metrics.json").read_text())
    assert (
        direct.pairs == 5
        and np.isfinite(metrics["nmae_raw_percent"])
        and metrics["selfmodel"]["seconds_selfimages"] == 0
    )


def test_a_fitted_self_model_is_read_back_from_the_caches_and_answers_directly(
    linked_cache: Callable[..., Path],
) -> None:
    linked_cache("cache", without=("recordings", "selfmodel"))
    config = _config(encoder="selfmodel:joints", answer="direct")
    pipe, again = build(config), build(config)
    learner = pipe.learner()
    try:
        pipe.fit_selfmodel(learner)
        again.fit_selfmodel(learner)  # the self-images and the model come from the caches
        images = np.stack([learner.render()] * 2)
        keys = pipe.stream_encoder(pipe.learner_focus(learner)).encode(images)
    finally:
        learner.close()
    first, second = pipe.selfmodel_report, again.selfmodel_report
    assert first is not None and second is not None
    assert first["seconds_selfimages"] > 0 and second["seconds_selfimages"] == 0 and first["model"] == second["model"]
    answer = pipe.direct_answer()
    assert answer is not None and keys.shape == (2, 8)
    postures = answer(keys)
    assert postures.shape == (2, 10) and np.allclose(postures[:, [4, 9]], 0.0)
    assert np.allclose(postures[0], postures[1])


def test_a_direct_answer_leaves_a_key_that_is_not_finite_to_the_memory(codec: object) -> None:
    from mirror_imitation.experiment.loop import direct_imitation
    from mirror_imitation.experiment.phase2 import Imitation

    keys = np.array([[0.1, 0.2], [np.nan, 0.0]])
    taken = np.tile([-30.0, 30.0, 0.0, 45.0, 0.0], (2, 2))
    memory_answer = Imitation(np.zeros((2, 2)), taken, queries=keys)
    wanted = np.tile([-20.0, 40.0, 10.0, 50.0, 0.0], (1, 2))
    out = direct_imitation(memory_answer, lambda k: np.repeat(wanted, len(k), axis=0), codec)  # type: ignore[arg-type]
    assert np.allclose(out.taken[0], wanted[0]) and np.allclose(out.taken[1], taken[1])
    assert out.answers.shape == (2, 2)


def test_bad_self_model_settings_give_one_error_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    base = ["run", "--preset", "imitate", "--encoder", "selfmodel:embed", "--no-progress", "--out", str(tmp_path / "r")]
    for extra, pattern in (
        (["--self-frames", "0"], r"--self-frames.*>= 1"),
        (["--self-frames", "100"], r"must be at least t \(400\)"),
        (["--self-frames", "1000000"], r"hours of rendering"),
        (["--self-augment", "photo=brick"], r"augmentation 'photo=brick'"),
        (["--self-res", "8"], r"at least 16 px"),
    ):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert err.count("error:") == 1 and re.search(pattern, err), err
        assert "Traceback" not in err
    assert (
        main(["run", "--preset", "imitate", "--answer", "direct", "--no-progress", "--out", str(tmp_path / "s")]) == 2
    )
    assert "--answer direct answers with a self-model" in capsys.readouterr().err


@pytest.mark.e2e
def test_a_study_cell_replays_a_self_model_s_keys_and_answers_directly_from_the_caches(
    linked_cache: Callable[..., Path],
) -> None:
    from mirror_imitation.apps.study.cells import CellContext, replay_cell
    from mirror_imitation.apps.study.replays import record_stream, record_twin

    linked_cache("cache", without=("recordings", "selfmodel"))
    config = _config()
    stream, twin = record_stream(config, 40), record_twin(config)  # both fit the self-model (and cache it)
    context = CellContext()
    memory = replay_cell(config, stream, twin, context)
    direct = replay_cell(_config(answer="direct"), stream, twin, context)
    assert memory is not None and direct is not None
    assert memory.selfmodel is not None and memory.selfmodel["model"] == direct.selfmodel["model"]  # type: ignore[index]
    assert memory.metrics()["nmae_raw_percent"] != direct.metrics()["nmae_raw_percent"]


@pytest.mark.e2e
def test_an_export_checks_a_self_model_run_s_frames_through_the_cached_model(
    linked_cache: Callable[..., Path], tmp_path: Path
) -> None:
    from mirror_imitation.apps.export.rerender import check_frames
    from mirror_imitation.apps.export.runread import read_run

    linked_cache("cache", without=("recordings", "selfmodel"))
    run_experiment(_config(focus="none"), tmp_path / "run", progress=False)
    checked = check_frames(read_run(tmp_path / "run"))
    assert any("encodes to its stored key" in line for line in checked)
    assert any("gives the recorded answer" in line for line in checked)
