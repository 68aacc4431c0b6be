"""End to end: a small real experiment (simulator, ViT, VAE, memory), its files and its determinism."""

import json
import shutil

import numpy as np
import pytest

from mirror_imitation.config import ExperimentConfig
from mirror_imitation.experiment import heldout_indices
from mirror_imitation.memory import AssociativeMemory
from mirror_imitation.runner import run_experiment

pytestmark = pytest.mark.e2e

SMALL = dict(t=5, n_test=3, dataset_n=240, max_frames=300, step_deg=6.0)
TIMING = ("seconds_phase1", "seconds_phase2")


def _strip(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING}


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "a"
    config = ExperimentConfig.from_preset("paper", **SMALL)
    return config, out, run_experiment(config, out, progress=False)


def test_small_run_writes_every_output(first_run) -> None:
    config, out, metrics = first_run
    for name in ("config.json", "metrics.json", "memory.npz", "phase1.npz", "fig1_pairs.png", "fig2_showcase.png", "phase2_latents.png"):
        assert (out / name).is_file(), name
    assert ExperimentConfig.from_dict(json.loads((out / "config.json").read_text())) == config
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert metrics["pairs"] == 5 and metrics["frames"] >= 5 and not metrics["frame_cap_hit"]
    assert metrics["n_postures"] == 3 and len(metrics["errors_heldout_percent"]) == 3
    assert len(metrics["errors_showcase_percent"]) == 8
    for key in ("nmae_percent", "nmae_moving_percent", "nmae_showcase_percent", "nmae_raw_percent"):
        assert 0.0 <= metrics[key] < 100.0
    assert metrics["nmae_percent"] == pytest.approx(np.mean(metrics["errors_heldout_percent"]), abs=1e-3)
    memory = AssociativeMemory.load(out / "memory.npz", expected_key_dim=384)
    assert len(memory) == 5 and memory.rule == "dot" and memory.eps == 0.2
    with np.load(out / "phase1.npz") as z:
        assert int(z["kept"].sum()) == 5 and z["kept"][0]


def test_same_config_and_seed_give_identical_metrics(first_run, tmp_path) -> None:
    config, _, metrics = first_run
    again = run_experiment(config, tmp_path / "b", progress=False)
    assert _strip(again) == _strip(metrics)


def test_an_existing_folder_is_never_overwritten(first_run) -> None:
    config, out, _ = first_run
    with pytest.raises(FileExistsError, match="never overwritten"):
        run_experiment(config, out, progress=False)


def test_resume_finishes_an_interrupted_run(first_run, tmp_path) -> None:
    config, out, metrics = first_run
    broken = tmp_path / "c"
    shutil.copytree(out, broken)
    for name in ("metrics.json", "fig2_showcase.png"):
        (broken / name).unlink()
    resumed = run_experiment(config, broken, progress=False, resume=True)
    assert _strip(resumed) | {"seconds_phase1": 0} == _strip(metrics) | {"seconds_phase1": 0}


def test_user_postures_are_taken_as_given(tmp_path) -> None:
    postures = [[-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0], [-30.0, 30.0, 0.0, 45.0, 0.0, -80.0, 40.0, 10.0, 90.0, 0.0]]
    path = tmp_path / "p.json"
    path.write_text(json.dumps(postures))
    config = ExperimentConfig.from_preset("paper", postures_file=str(path), encoder="pixels", **SMALL)
    m = run_experiment(config, tmp_path / "u", progress=False)
    assert m["n_postures"] == 2 and len(m["errors_postures_percent"]) == 2
    assert "nmae_raw_percent" not in m


def test_heldout_and_validation_sets_are_disjoint() -> None:
    sets = heldout_indices(10_000, 100, test_seed=0)
    assert len(set(sets["test"]) | set(sets["validation"])) == 200
    np.testing.assert_array_equal(heldout_indices(10_000, 100, 0)["test"], sets["test"])
    with pytest.raises(ValueError, match="needs 200 postures"):
        heldout_indices(150, 100, 0)



def test_latent_path_moves_along_the_manifold_in_small_steps() -> None:
    from mirror_imitation.body import as_postures
    from mirror_imitation.experiment import latent_path
    from mirror_imitation.posture import PostureCodec

    codec = PostureCodec.default()
    start, goal = np.array([-0.9, -0.9]), np.array([0.9, 0.8])
    path = latent_path(codec, start, goal, step_deg=3.0)
    np.testing.assert_array_equal(path[-1], as_postures(codec.decode(goal))[0])
    steps = np.abs(np.diff(np.vstack([as_postures(codec.decode(start)), path]), axis=0)).max(axis=1)
    assert steps[:-1].min() >= 3.0 and steps.max() < 6.0
    on_manifold = codec.project(path)
    assert np.abs(on_manifold - path).mean() < 2.0  # measured 0.97 degrees: G(H(G(z))) ~ G(z)


def test_babbling_goals_stay_in_the_latent_range() -> None:
    from mirror_imitation.experiment import babbling_postures
    from mirror_imitation.posture import PostureCodec
    from mirror_imitation.robot import Robot

    codec = PostureCodec.default()
    with Robot() as robot:
        stream = babbling_postures(robot, codec, np.random.default_rng(0), 5.0, path="latent", latent_range=0.3)
        postures = np.stack([next(stream) for _ in range(80)])
    latents = codec.encode(postures[40:])
    assert np.abs(latents).max() < 0.6, "goals drawn in [-0.3, 0.3]^2 keep the path near the centre"
