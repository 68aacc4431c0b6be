"""The mirror-imitation command: outputs, and clear errors before any work."""

import json

import numpy as np
import pytest
from PIL import Image

from mirror_imitation.cli import main

POSE = "-60,90,0,50,0,-30,30,0,45,0"


def test_render_writes_the_image(tmp_path, capsys) -> None:
    out = tmp_path / "r.png"
    assert (
        main(
            [
                "render",
                f"--posture={POSE}",
                "--color",
                "blue",
                "--mirror",
                "--camera-offset",
                "0,0.05,0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    image = np.asarray(Image.open(out))
    assert image.shape == (224, 224, 3)
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["render", "--posture=1,2,3", "--out", "x.png"], "got 3 angle"),
        (["render", f"--posture={POSE}", "--color", "mauve-ish", "--out", "x.png"], "unknown colour"),
        (["run", "--t", "0"], "t .*>= 1"),
        (["run", "--rule", "nope"], "unknown association rule"),
        (["run", "--encoder", "nope"], "unknown encoder"),
    ],
)
def test_bad_options_fail_with_a_message(argv, message, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and __import__("re").search(message, err)
    assert not (tmp_path / "runs").exists(), "nothing may be written before the options are valid"


def test_postures_file_with_nine_angles(tmp_path, capsys) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[0] * 9]))
    assert main(["run", "--postures", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "has 9 angles" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_dataset_command_reports_targets(tmp_path, capsys, small_ik_batches) -> None:
    out = tmp_path / "d.npz"
    assert main(["dataset", "--out", str(out), "--n", "40", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    assert "wrist targets, reached" in text and out.is_file()
    assert main(["dataset", "--out", str(out), "--n", "40"]) != 0


def test_encode_prints_dimension_and_speed(tmp_path, capsys) -> None:
    path = tmp_path / "i.png"
    Image.fromarray(np.full((64, 64, 3), 200, np.uint8)).save(path)
    assert main(["encode", str(path), "--encoder", "pixels:8"]) == 0
    assert "192 features per image" in capsys.readouterr().out


@pytest.mark.e2e
def test_run_then_repeat_from_its_config(tmp_path, capsys) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[-60, 90, 0, 50, 0, -30, 30, 0, 45, 0]]))
    first, again = tmp_path / "a", tmp_path / "b"
    common = [
        "--no-progress",
        "--encoder",
        "pixels:8",
        "--rule",
        "cosine",
        "--d",
        "0.05",
        "--t",
        "4",
        "--step-deg",
        "8",
    ]
    assert main(["run", "--postures", str(path), "--out", str(first), *common]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("NMAE ") and "over 1 postures (t=4, d=0.05, eps=0.2, rule=cosine, encoder=pixels:8)" in last
    saved = json.loads((first / "metrics.json").read_text())
    assert f"; mean error {saved['mae_deg']:.2f} deg projected over" in last  # user postures have no raw error
    assert main(["run", "--config", str(first / "config.json"), "--out", str(again), "--no-progress"]) == 0
    a, b = (json.loads((p / "metrics.json").read_text()) for p in (first, again))
    for timing in ("seconds_phase1", "seconds_phase2"):
        a.pop(timing), b.pop(timing)
    assert a == b
    assert main(["run", "--resume", str(first)]) == 2
    assert "finished run" in capsys.readouterr().err


@pytest.mark.e2e
def test_a_run_in_scenes_saves_them_and_repeats_bit_for_bit(tmp_path, capsys) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[-60, 90, 0, 50, 0, -30, 30, 0, 45, 0], [-20, 40, 10, 80, 0, -70, 120, 20, 30, 0]]))
    first, again = tmp_path / "a", tmp_path / "b"
    scenes = ["--scene", "dim", "--twin-scene", "room:background=brick,light=0.6,noise=0.02,occlusion=0.05"]
    fast = ["--no-progress", "--encoder", "pixels:8", "--rule", "cosine", "--d", "0.05", "--t", "4", "--step-deg", "8"]
    assert main(["run", "--postures", str(path), "--out", str(first), *fast, *scenes]) == 0
    config = json.loads((first / "config.json").read_text())
    assert config["phase1"]["scene"] == "dim"
    assert config["phase2"]["scene"] == "room:background=brick,light=0.6,noise=0.02,occlusion=0.05"
    assert main(["run", "--config", str(first / "config.json"), "--out", str(again), "--no-progress"]) == 0
    a, b = (json.loads((p / "metrics.json").read_text()) for p in (first, again))
    for timing in ("seconds_phase1", "seconds_phase2"):
        a.pop(timing), b.pop(timing)
    assert a == b


def test_render_shows_a_scene(tmp_path, capsys) -> None:
    plain, scene = tmp_path / "plain.png", tmp_path / "scene.png"
    assert main(["render", f"--posture={POSE}", "--out", str(plain)]) == 0
    assert (
        main(["render", f"--posture={POSE}", "--scene", "outdoor", "--background", "brick", "--out", str(scene)]) == 0
    )
    with Image.open(plain) as a, Image.open(scene) as b:
        assert np.asarray(a)[0, 0].tolist() == [255, 255, 255]  # the twin's white: the mirror's own
        assert np.asarray(a).shape == np.asarray(b).shape and not np.array_equal(np.asarray(a), np.asarray(b))
