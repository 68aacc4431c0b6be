"""Experiment configs: presets, nested sections that validate their own fields, JSON round trip, migration."""

import json

import pytest

from mirror_imitation.experiment.config import FIELDS, FORMAT_VERSION, PRESETS, ExperimentConfig, MemoryConfig, parse_d


def test_paper_preset_is_the_papers_setting() -> None:
    c = ExperimentConfig.from_preset("paper")
    assert (c.memory.t, c.memory.d, c.memory.eps, c.memory.rule) == (100, "sqrt", 0.2, "dot")
    assert (c.perception.encoder, c.perception.pooling, c.body.backend) == ("dinov2-vits14", "cls", "pybullet-icub")
    assert set(PRESETS) >= {"paper", "best", "best-vit"}


def test_explicit_options_override_the_preset() -> None:
    c = ExperimentConfig.from_preset("best", t=50, eps=None)
    assert c.memory.t == 50 and c.memory.eps == PRESETS["best"]["eps"] and c.preset == "best"
    assert c.override({"memory.t": 7, "color": "blue"}).flat()["t"] == 7
    with pytest.raises(ValueError, match="unknown config field 'colour'"):
        c.override({"colour": "blue"})


def test_round_trip_is_exact() -> None:
    c = ExperimentConfig.from_preset("paper", d=0.5, camera_offset=(0.0, 0.1, 0.0), color="blue", seed=3)
    data = json.loads(json.dumps(c.to_dict()))
    assert data["format_version"] == FORMAT_VERSION and data["memory"]["d"] == 0.5
    assert ExperimentConfig.from_dict(data) == c
    assert ExperimentConfig.from_dict(data).config_hash() == c.config_hash()
    assert c.config_hash() != c.override({"seed": 4}).config_hash()


def test_a_flat_version_1_config_still_loads() -> None:
    old = {
        "preset": "best", "seed": 2, "t": 100, "d": 0.02, "eps": 0.12, "rule": "cosine", "encoder": "pixels:32",
        "pooling": "cls", "step_deg": 3.0, "path": "latent", "latent_range": 1.0, "max_frames": 5000, "mirror": True,
        "present_test": False, "color": "blue", "background": "white", "camera_offset": [0.0, 0.05, 0.05],
        "test_seed": 0, "n_test": 100, "split": "test", "postures_file": None, "vae_dir": None, "dataset_seed": 0,
        "dataset_n": 60000, "package_version": "0.1.0",
    }  # fmt: skip
    c = ExperimentConfig.from_dict(old)
    assert c == ExperimentConfig.from_preset("best", seed=2, color="blue", camera_offset=(0.0, 0.05, 0.05))
    later = {
        "body",
        "posture_model",
        "latent_dim",
        "vae_per_arm",
        "per_arm",
        "d_phase1",
        "calibrate",
        "twin_shows",
        "goals",
        "flip",
        "cover_candidates",
        "scene",
        "twin_scene",
        "focus",
        "twin_body",
        "eye",
    } | {name for name, (section, _) in FIELDS.items() if section == "selfmodel"}  # a section that joined later
    assert set(FIELDS) == set(old) - {"preset", "package_version"} | later
    assert c.phase1.scene == c.phase2.scene == "clean"  # version 1 knew no scenes


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"t": 0}, r"memory\.t must be >= 1"),
        ({"t": True}, r"memory\.t must be a whole number"),
        ({"t": 1_000_000}, r"memory\.t \(--t.*at most"),
        ({"rule": "magic"}, "unknown association rule 'magic'.*dot"),
        ({"encoder": "resnet"}, "unknown encoder 'resnet'.*dinov2-vits14"),
        ({"d": -1.0}, "d must be a positive"),
        ({"eps": -0.1}, r"memory\.eps must be >= 0"),
        ({"eps": "abc"}, r"memory\.eps must be a finite number, got 'abc'"),
        ({"color": "purplish"}, "unknown colour"),
        ({"split": "train"}, r"phase2\.split must be one of"),
        ({"pooling": "max"}, "unknown pooling"),
        ({"twin_scene": "kitchen"}, r"phase2\.scene \(--twin-scene\): unknown scene 'kitchen'"),
        ({"scene": "room:noise=2"}, r"phase1\.scene \(--scene\): scene noise must be in"),
        ({"twin_scene": 3}, r"phase2\.scene \(--twin-scene\) must be a scene spec"),
        ({"pooling": 3}, "pooling must be a name"),
        ({"pooling": "grid:0"}, "grid:G"),
        ({"pooling": "bodygrid:0"}, "bodygrid:G"),
        ({"pooling": "body:3"}, "takes no ':arg'"),
        ({"pooling": "mean", "encoder": "pixels"}, "no token pooling"),
        ({"max_frames": 10}, r"max_frames \(--max-frames.*must be >= t"),
        ({"step_deg": float("inf")}, "step_deg"),
        ({"camera_offset": 5}, r"camera_offset must be 3 numbers"),
        ({"camera_offset": ("a", 0, 0)}, r"camera_offset must be 3 finite numbers"),
        ({"mirror": "no"}, r"phase1\.mirror must be true or false, got 'no'"),
        ({"body": "gazebo-icub"}, "unknown body backend 'gazebo-icub'.*mujoco-icub.*pybullet-icub"),
        ({"dataset_n": 30}, "multiple of 4"),
        ({"latent_dim": 0}, r"latent dimension k \(--latent-dim\) must be a whole number from 1 to 10"),
        ({"latent_dim": 11}, "from 1 to 10, got 11"),
        ({"latent_dim": 3, "vae_per_arm": True}, "must be even"),
        ({"posture_model": "pca"}, r"posture\.model must be one of identity, vae"),
        ({"posture_model": "identity", "latent_dim": 4}, "the identity posture model has its own latent"),
        ({"vae_dir": "some/vae", "latent_dim": 4}, "brings its own latent dimension"),
        ({"per_arm": True}, "needs a posture model with one block per arm"),
        ({"per_arm": "yes"}, r"memory\.per_arm must be true or false"),
        ({"calibrate": "oracle"}, r"memory\.calibrate must be one of none, frames, loo"),
        ({"d_phase1": 0}, "d must be a positive"),
        ({"twin_shows": "both"}, r"phase2\.twin_shows must be one of projected, raw"),
        ({"goals": "anywhere"}, r"phase1\.goals must be one of latent, postures"),
        ({"flip": 1}, r"phase1\.flip must be true or false"),
    ],
)
def test_bad_values_fail_clearly(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ExperimentConfig.from_preset("paper", **changes)


@pytest.mark.parametrize(
    "data, message",
    [
        ([1, 2], "a config is a JSON object"),
        ({"format_version": 2, "memory": 5}, "section 'memory' must be a JSON object"),
        ({"format_version": 2, "memory": {"tt": 5}}, r"unknown field\(s\) \['tt'\] in config section 'memory'"),
        ({"format_version": 9}, "format_version 9 is not known"),
        ({"colour": "red"}, "unknown config field 'colour' in a version-1 config"),
        ({"format_version": 2, "phase1": {"mirror": "no"}}, "phase1.mirror must be true or false"),
        (
            {k: v for k, v in ExperimentConfig.from_preset("best").to_dict().items() if k != "memory"},
            r"the config lacks memory: .*restore it \(no defaults",
        ),
        ({"format_version": 2}, r"lacks preset, memory, perception, body, phase1, phase2, posture"),
    ],
)
def test_hand_edited_files_fail_clearly(data: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ExperimentConfig.from_dict(data)


def test_files_of_another_machine_load_and_then_say_what_is_missing(tmp_path) -> None:
    config = ExperimentConfig.from_preset(
        "paper", encoder=f"onnx:{tmp_path / 'none.onnx'}", vae_dir=str(tmp_path / "vae")
    )
    again = ExperimentConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    with pytest.raises(FileNotFoundError, match="encoder file not found"):
        again.check_files()
    with pytest.raises(FileNotFoundError, match="VAE folder not found"):
        again.override({"encoder": "pixels"}).check_files()
    with pytest.raises(FileNotFoundError, match="postures file not found"):
        ExperimentConfig.from_preset("paper", postures_file=str(tmp_path / "p.json")).check_files()


def test_sections_validate_on_their_own() -> None:
    assert MemoryConfig(d="0.5").d == 0.5
    with pytest.raises(ValueError, match="unknown association rule"):
        MemoryConfig(rule="nope")
    with pytest.raises(ValueError, match="encoder must be a name"):
        ExperimentConfig().override({"encoder": None})


def test_parse_d() -> None:
    assert parse_d("sqrt") == "sqrt" and parse_d("1/n") == "1/n" and parse_d("0.05") == 0.05
    with pytest.raises(ValueError, match="d must be"):
        parse_d("big")


def test_scenes_are_saved_and_a_clean_one_keeps_the_hash() -> None:
    base = ExperimentConfig.from_preset("paper")
    room = base.override({"twin_scene": "room:light=0.6", "scene": "outdoor"})
    data = room.to_dict()
    assert (data["phase1"]["scene"], data["phase2"]["scene"]) == ("outdoor", "room:light=0.6")
    assert ExperimentConfig.from_dict(data) == room and room.config_hash() != base.config_hash()
    assert base.to_dict()["phase2"]["scene"] == "clean"
    assert base.override({"twin_scene": "clean:noise=0"}).config_hash() == base.config_hash()
    assert "scene" not in base.phase1_dict()["phase1"]
