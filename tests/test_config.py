"""Experiment configs: presets, validation before any work, JSON round trip."""

import json

import pytest

from mirror_imitation.config import PRESETS, ExperimentConfig, load_postures_file, parse_d


def test_paper_preset_is_the_papers_setting() -> None:
    c = ExperimentConfig.from_preset("paper")
    assert (c.t, c.d, c.eps, c.rule, c.encoder, c.pooling) == (100, "sqrt", 0.2, "dot", "dinov2-vits14", "cls")
    assert set(PRESETS) >= {"paper", "best"}


def test_explicit_options_override_the_preset() -> None:
    c = ExperimentConfig.from_preset("best", t=50, eps=None)
    assert c.t == 50 and c.eps == PRESETS["best"]["eps"] and c.preset == "best"


def test_round_trip_is_exact(tmp_path) -> None:
    c = ExperimentConfig.from_preset("paper", d=0.5, camera_offset=(0.0, 0.1, 0.0), color="blue", seed=3)
    text = json.dumps(c.to_dict())
    again = ExperimentConfig.from_dict(json.loads(text))
    assert again == c


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"t": 0}, "t .* must be an integer >= 1"),
        ({"rule": "magic"}, "unknown association rule 'magic'.*dot"),
        ({"encoder": "resnet"}, "unknown encoder 'resnet'.*dinov2-vits14"),
        ({"d": -1.0}, "d must be a positive"),
        ({"eps": -0.1}, "eps must be"),
        ({"color": "purplish"}, "unknown colour"),
        ({"split": "train"}, "split must be one of"),
        ({"pooling": "max"}, "pooling"),
        ({"max_frames": 10}, "max_frames must be"),
    ],
)
def test_bad_options_fail_clearly(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ExperimentConfig.from_preset("paper", **changes)


def test_missing_files_fail_clearly(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="encoder file not found"):
        ExperimentConfig(encoder=f"onnx:{tmp_path / 'none.onnx'}")
    with pytest.raises(FileNotFoundError, match="postures file not found"):
        ExperimentConfig(postures_file=str(tmp_path / "none.json"))


def test_postures_file_with_nine_angles_names_the_posture(tmp_path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[0.0] * 10, [0.0] * 9]))
    with pytest.raises(ValueError, match="posture 1 has 9 angles; every posture needs 10"):
        ExperimentConfig(postures_file=str(path))
    path.write_text("not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_postures_file(path)
    path.write_text(json.dumps([[0.0] * 10]))
    assert load_postures_file(path).shape == (1, 10)


def test_parse_d() -> None:
    assert parse_d("sqrt") == "sqrt" and parse_d("1/n") == "1/n" and parse_d("0.05") == 0.05
    with pytest.raises(ValueError, match="d must be"):
        parse_d("big")
