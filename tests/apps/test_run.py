"""End to end: a small real experiment (simulator, ViT, VAE, memory), its files, determinism and resuming."""

import json
import shutil

import numpy as np
import pytest

from conftest import small_run_group  # type: ignore[import-not-found]
from mirror_imitation.apps.run.batch import RunInterrupted, run_experiment
from mirror_imitation.core.joints import JOINT_NAMES, RANGE_SPAN_DEG
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import Pipeline

pytestmark = [pytest.mark.e2e, small_run_group("paper")]
"""In the golden ``paper`` case's group, so that :func:`first_run` is made once with the golden test's and the
render-worker test's (they run on one worker)."""

SMALL = dict(t=5, n_test=3, dataset_n=240, max_frames=300, step_deg=6.0)
"""The golden ``paper`` case's settings: :func:`first_run` is that case's run."""
TIMING = ("seconds_phase1", "seconds_phase2")


def _strip(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING}


@pytest.fixture(scope="module")
def first_run(small_runs):
    config = ExperimentConfig.from_preset("paper", **SMALL)
    return config, *small_runs(config)


@pytest.fixture(scope="module")
def pixels_run(small_runs):
    """:func:`first_run`'s config with the pixel encoder: for the tests of resuming, which read and write a run's
    files the same way whatever encoder made the keys, and run a phase again (a ViT phase costs 10-20 times more)."""
    config = ExperimentConfig.from_preset("paper", encoder="pixels:8", **SMALL)
    return config, *small_runs(config)


def test_small_run_writes_every_output(first_run) -> None:
    config, out, metrics = first_run
    for name in (
        "config.json",
        "metrics.json",
        "memory.npz",
        "phase1.npz",
        "fig1_pairs.png",
        "fig2_showcase.png",
        "fig2_heldout.png",
        "phase2_latents.png",
    ):
        assert (out / name).is_file(), name
    assert ExperimentConfig.from_dict(json.loads((out / "config.json").read_text())) == config
    assert json.loads((out / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert metrics["pairs"] == 5 and metrics["frames"] >= 5 and not metrics["frame_cap_hit"]
    assert metrics["n_postures"] == 3 and len(metrics["errors_heldout_percent"]) == 3
    assert len(metrics["errors_showcase_percent"]) == 8
    for key in ("nmae_percent", "nmae_moving_percent", "nmae_showcase_percent", "nmae_raw_percent"):
        assert 0.0 <= metrics[key] < 100.0
    assert metrics["nmae_percent"] == pytest.approx(np.mean(metrics["errors_heldout_percent"]), abs=1e-3)
    assert metrics["schema_version"] == 1 and metrics["config_hash"] == config.config_hash()
    saved = json.loads((out / "config.json").read_text())
    assert saved["provenance"] == metrics["provenance"]  # beside the settings, not in the hash
    assert set(saved["provenance"]["models"]) == {"encoder", "vae_encoder", "vae_decoder"}
    assert saved["provenance"]["versions"]["pybullet"] == "3.2.7"
    memory = AssociativeMemory.load(out / "memory.npz", expected_key_dim=384)
    assert len(memory) == 5 and memory.rule == "dot" and memory.eps == 0.2
    with np.load(out / "phase1.npz") as z:
        assert int(z["kept"].sum()) == 5 and z["kept"][0]


def test_metrics_give_errors_in_degrees_and_millimetres(first_run) -> None:
    config, _, metrics = first_run
    joints = metrics["mae_joints_deg"]
    assert list(joints) == list(JOINT_NAMES)
    assert metrics["mae_deg"] == pytest.approx(np.mean(list(joints.values())))
    # NMAE is the same errors divided by each joint's range
    assert metrics["nmae_percent"] == pytest.approx(np.mean(np.array(list(joints.values())) / RANGE_SPAN_DEG) * 100)
    for key in ("mae_raw_deg", "mae_showcase_deg", "mae_moving_deg", "mae_showcase_joints_deg"):
        assert key in metrics, key
    for key in ("hand_right_mm", "hand_left_mm", "hand_right_raw_mm", "hand_left_showcase_mm"):
        assert 0.0 <= metrics[key] < 1000.0, key
    assert metrics["mae_deg"] > 0.0 and metrics["hand_right_mm"] + metrics["hand_left_mm"] > 0.0


def test_same_config_and_seed_give_identical_metrics(first_run, tmp_path) -> None:
    config, _, metrics = first_run
    again = run_experiment(config, tmp_path / "b", progress=False).metrics()
    assert _strip(again) == _strip(metrics)


def test_an_existing_folder_is_never_overwritten(first_run) -> None:
    config, out, _ = first_run
    with pytest.raises(FileExistsError, match="never overwritten"):
        run_experiment(config, out, progress=False)


def test_resume_reuses_phase_1_and_gives_the_same_metrics(pixels_run, tmp_path, monkeypatch) -> None:
    config, out, metrics = pixels_run
    broken = tmp_path / "c"
    shutil.copytree(out, broken)
    for name in ("metrics.json", "fig2_showcase.png"):
        (broken / name).unlink()

    def no_phase1(*args: object, **kwargs: object) -> None:
        raise AssertionError("resume ran phase 1 again although its memory was saved")

    monkeypatch.setattr(Pipeline, "phase1", no_phase1)
    resumed = run_experiment(config, broken, progress=False, resume=True).metrics()
    assert _strip(resumed) == _strip(metrics)


def test_resume_refuses_a_config_edited_after_phase_1(first_run, tmp_path) -> None:
    config, out, _ = first_run
    broken = tmp_path / "e"
    shutil.copytree(out, broken)
    (broken / "metrics.json").unlink()
    edited = config.override({"t": 4, "rule": "cosine"})
    with pytest.raises(ValueError, match=r"changed after phase 1 ran .*memory.t: 5 -> 4"):
        run_experiment(edited, broken, progress=False, resume=True)


@pytest.mark.parametrize("settings_saved", [True, False], ids=["config-in-phase1", "older-phase1-file"])
def test_resume_refuses_an_encoder_edited_after_phase_1(first_run, tmp_path, settings_saved: bool) -> None:
    """An edited encoder is an edit like eps or t: refused, and the saved phase 1 is left as it was."""
    config, out, _ = first_run
    broken = tmp_path / "enc"
    shutil.copytree(out, broken)
    (broken / "metrics.json").unlink()
    if not settings_saved:
        with np.load(broken / "phase1.npz", allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in z.files if k != "config"}
        np.savez_compressed(broken / "phase1.npz", **arrays)
    saved = {name: (broken / name).read_bytes() for name in ("memory.npz", "phase1.npz")}
    pattern = r"changed after phase 1 ran .*perception\.encoder" if settings_saved else r"encoder=pixels:8"
    with pytest.raises(ValueError, match=pattern):
        run_experiment(config.override({"encoder": "pixels:8"}), broken, progress=False, resume=True)
    assert {name: (broken / name).read_bytes() for name in saved} == saved


@pytest.mark.parametrize("damage", ["truncated", "petabytes"])
def test_resume_runs_phase_1_again_when_its_files_are_damaged(pixels_run, tmp_path, rewrite_npz, damage) -> None:
    """A crafted header (``petabytes``) was "Unable to allocate 71.1 PiB"; it is damage like any other."""
    config, out, metrics = pixels_run
    broken = tmp_path / "d"
    shutil.copytree(out, broken)
    (broken / "metrics.json").unlink()
    if damage == "truncated":
        (broken / "phase1.npz").write_bytes(b"PK\x03\x04 not a whole zip")
    else:
        rewrite_npz(broken / "phase1.npz", postures=(10**9, 10**7))
    resumed = run_experiment(config, broken, progress=False, resume=True).metrics()
    assert _strip(resumed) == _strip(metrics)


def test_ctrl_c_says_how_to_resume(tmp_path, monkeypatch) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(Pipeline, "phase1", interrupted)
    config = ExperimentConfig.from_preset("paper", encoder="pixels:8", **SMALL)  # pixels_run's
    with pytest.raises(RunInterrupted, match=r"--resume .*f"):
        run_experiment(config, tmp_path / "f", progress=False)
    assert (tmp_path / "f" / "config.json").is_file()


def test_user_postures_are_taken_as_given(tmp_path) -> None:
    postures = [
        [-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0],
        [-30.0, 30.0, 0.0, 45.0, 0.0, -80.0, 40.0, 10.0, 90.0, 0.0],
    ]
    path = tmp_path / "p.json"
    path.write_text(json.dumps(postures))
    config = ExperimentConfig.from_preset("paper", postures_file=str(path), encoder="pixels", **SMALL)
    m = run_experiment(config, tmp_path / "u", progress=False).metrics()
    assert m["n_postures"] == 2 and len(m["errors_postures_percent"]) == 2
    assert "nmae_raw_percent" not in m


def test_bad_settings_fail_before_the_folder_is_made(tmp_path) -> None:
    with pytest.raises(ValueError, match="n_test=100000"):
        run_experiment(
            ExperimentConfig.from_preset("paper", encoder="pixels:8", **{**SMALL, "n_test": 100_000}), tmp_path / "g"
        )
    with pytest.raises(ValueError, match="grid:100 asks for more cells"):
        run_experiment(ExperimentConfig.from_preset("paper", pooling="grid:100", **SMALL), tmp_path / "g")
    assert not (tmp_path / "g").exists()


def test_a_run_with_a_k3_vae_end_to_end(tmp_path) -> None:
    pytest.importorskip("torch")
    from mirror_imitation.posture.babbling import BabblingConfig, build_dataset
    from mirror_imitation.posture.vae import VAEConfig, train_vae

    data = build_dataset(BabblingConfig(n=400, n_test=80, seed=1, batch=2000))
    train_vae(tmp_path / "vae3", VAEConfig(epochs=1, latent_dim=3, dataset=data.config), data=data)
    config = ExperimentConfig.from_preset(
        "best", **SMALL, encoder="pixels:8", vae_dir=str(tmp_path / "vae3"), twin_shows="raw", calibrate="loo", eps=0.0
    )
    result = run_experiment(config, tmp_path / "run", progress=False)
    m = result.metrics()
    assert np.asarray(AssociativeMemory.load(tmp_path / "run" / "memory.npz").values).shape == (5, 3)
    assert m["pairs"] == 5 and 0 <= m["nmae_raw_percent"] < 60 and m["d_calibrated"] > 0
    assert (tmp_path / "run" / "fig2_heldout.png").is_file()


def test_a_per_arm_identity_run_end_to_end(tmp_path) -> None:
    config = ExperimentConfig.from_preset(
        "best",
        **SMALL,
        encoder="pixels:8",
        posture_model="identity",
        per_arm=True,
        calibrate="frames",
        goals="postures",
    )
    m = run_experiment(config, tmp_path / "run", progress=False).metrics()
    memory = AssociativeMemory.load(tmp_path / "run" / "memory.npz")
    assert memory.value_blocks == (4, 4) and memory.key_dim == 2 * 8 * 8 * 3
    assert m["encoder"] == "halves(pixels:8)" and m["pairs"] == 5 and "d_calibrated" in m
    assert m["nmae_raw_percent"] == pytest.approx(m["nmae_percent"], abs=1e-9)


def test_a_motion_focus_run_before_a_photo_end_to_end(tmp_path, capsys) -> None:
    from mirror_imitation.cli import main

    out = tmp_path / "focus"
    argv = ["run", "--preset", "imitate", "--encoder", "pixels:8", "--focus", "motion:warmup=8", "--t", "6"]
    argv += ["--n-test", "3", "--twin-scene", "background=brick", "--split", "validation"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    assert "focus=motion:crop=0,open=3,threshold=25,warmup=8" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    config = json.loads((out / "config.json").read_text())
    assert config["perception"]["focus"] == "motion:crop=0,open=3,threshold=25,warmup=8"
    for phase in ("phase1", "phase2"):
        stats = m["focus"][phase]
        assert stats["empty"] == 0 and stats["full"] == 0 and 0.005 < stats["mean_keep"] < 0.2, stats
    assert m["focus"]["phase2"]["frames"] == 3 + 8  # the held-out and the showcase postures
    assert np.isfinite(m["nmae_raw_percent"])
