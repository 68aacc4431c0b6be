"""The tool commands (mirror_imitation.cli.tools): render, dataset, train-vae, encode and bench, as a user calls them.

What their options are is pinned by tests/cli/test_options.py; here, what each command does with them and
what it refuses before it works.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mirror_imitation.cli import main
from mirror_imitation.cli.tools import DatasetOptions, EncodeOptions, RenderOptions
from mirror_imitation.experiment.config import PerceptionConfig, Phase2Config
from mirror_imitation.posture.babbling import BabblingConfig, BabblingDataset

POSE = "-60,90,0,50,0,-30,30,0,45,0"


def _error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one ``error:`` line of a refused command."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_the_tools_defaults_are_those_of_the_settings_they_stand_for() -> None:
    assert (
        RenderOptions().scene == Phase2Config().scene and RenderOptions().camera_offset == Phase2Config().camera_offset
    )
    assert DatasetOptions().n == BabblingConfig().n and DatasetOptions().seed == BabblingConfig().seed
    assert (
        EncodeOptions().encoder == PerceptionConfig().encoder and EncodeOptions().pooling == PerceptionConfig().pooling
    )


def test_render_draws_the_mirror_view_and_refuses_a_folder_or_a_name_without_an_image_type(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plain, mirrored = tmp_path / "plain.png", tmp_path / "mirror.png"
    assert main(["render", f"--posture={POSE}", "--out", str(plain)]) == 0
    assert main(["render", f"--posture={POSE}", "--mirror", "--out", str(mirrored)]) == 0
    assert "wrote" in capsys.readouterr().out
    a, b = np.asarray(Image.open(plain)), np.asarray(Image.open(mirrored))
    assert a.shape == b.shape == (224, 224, 3)
    # the mirror view is the flipped image, up to the meshes' own asymmetry
    assert np.abs(a.astype(int) - b[:, ::-1].astype(int)).mean() < np.abs(a.astype(int) - b.astype(int)).mean()
    assert "is a folder" in _error(["render", f"--posture={POSE}", "--out", str(tmp_path)], capsys)
    assert "name the image file with one of" in _error(
        ["render", f"--posture={POSE}", "--out", str(tmp_path / "r.txt")], capsys
    )
    assert not (tmp_path / "r.txt").exists()


def test_render_warns_when_the_robot_is_not_in_view(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    out = tmp_path / "away.png"
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert main(["render", f"--posture={POSE}", "--camera-offset", "0,40,0", "--out", str(out)]) == 0
    assert out.is_file()
    assert any("not in view" in r.getMessage() for r in caplog.records) or "not in view" in capsys.readouterr().err


def test_dataset_writes_its_splits_and_replaces_a_file_only_with_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], small_ik_batches: None
) -> None:
    out = tmp_path / "d.npz"
    assert main(["dataset", "--out", str(out), "--n", "48", "--seed", "2"]) == 0
    data = BabblingDataset.load(out)
    assert len(data.train) + len(data.test) <= 48 and len(data.test) <= 48 // 6 + 1
    assert data.config.seed == 2 and data.config.n_test == 8  # n/6 when --n-test is not given
    before = out.stat().st_mtime_ns
    assert "exists; choose another --out or add --force" in _error(["dataset", "--out", str(out), "--n", "48"], capsys)
    assert out.stat().st_mtime_ns == before
    assert main(["dataset", "--out", str(out), "--n", "48", "--n-test", "4", "--force"]) == 0
    assert BabblingDataset.load(out).config.n_test == 4
    assert "is a folder" in _error(["dataset", "--out", str(tmp_path), "--n", "48"], capsys)


def test_train_vae_refuses_a_file_or_a_full_folder_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "f"
    a_file.write_text("x")
    assert "is a file, not a folder" in _error(["train-vae", "--out", str(a_file)], capsys)
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    assert "is not empty; choose another --out or add --force" in _error(["train-vae", "--out", str(full)], capsys)
    assert sorted(p.name for p in full.iterdir()) == ["keep.txt"]


def test_encode_reads_every_image_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = []
    for i in range(3):
        path = tmp_path / f"i{i}.png"
        Image.fromarray(np.full((32, 48, 3), 60 * i, np.uint8)).save(path)
        paths.append(str(path))
    assert main(["encode", *paths, "--encoder", "pixels:4"]) == 0
    out = capsys.readouterr().out
    assert "encoder pixels:4: 48 features per image" in out and "over 3 image(s)" in out


def test_bench_refuses_a_folder_as_its_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "is a folder; name a file in it" in _error(["bench", "--out", str(tmp_path)], capsys)
