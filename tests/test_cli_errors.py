"""Bad input as a new user types it: each gives one clear ``error:`` line, loses nothing, and hangs never."""

import json
import os
import re
import shutil
import struct
import subprocess
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mirror_imitation.apps.run.folder import locked
from mirror_imitation.cli import join_negative_values, main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import Pipeline

NEG = "-40,60,20,80,0,-10,120,-20,30,0"
FAST = ["--no-progress", "--encoder", "pixels:8", "--rule", "cosine", "--d", "0.05", "--t", "3", "--step-deg", "8"]


@pytest.fixture
def postures(tmp_path: Path) -> Path:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[-60, 90, 0, 50, 0, -30, 30, 0, 45, 0]]))
    return path


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    """An empty folder that cannot be written: chmod for a user, a read-only tmpfs for root (who ignores modes)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    mount = ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)]
    if shutil.which("mount") is None or subprocess.run(mount, capture_output=True).returncode != 0:
        pytest.skip("running as root without mount: no way to make a read-only folder")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], pattern: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and re.search(pattern, err), err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("form", ["separate", "equals"])
def test_a_negative_first_angle_works_with_or_without_equals(form: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "n.png"
    posture = ["--posture", NEG] if form == "separate" else [f"--posture={NEG}"]
    assert main(["render", *posture, "--out", str(out)]) == 0
    assert "posture -40, 60, 20, 80" in capsys.readouterr().out
    assert join_negative_values(["--camera-offset", "-0.1,0,0", "--t", "-3"]) == [
        "--camera-offset=-0.1,0,0",
        "--t",
        "-3",
    ]


def test_render_writes_the_format_its_name_asks_for(tmp_path: Path, capsys) -> None:
    assert main(["render", f"--posture={NEG}", "--out", str(tmp_path / "x.jpg")]) == 0
    with Image.open(tmp_path / "x.jpg") as image:
        assert image.format == "JPEG"
    _fails(["render", f"--posture={NEG}", "--out", str(tmp_path / "x.xyz")], capsys, r"one of \.bmp.*\.png")
    _fails(["render", f"--posture={NEG}", "--out", str(tmp_path)], capsys, "is a folder")


def test_a_view_that_misses_the_robot_is_reported(tmp_path: Path, capsys) -> None:
    assert main(["render", f"--posture={NEG}", "--camera-offset", "0,5,0", "--out", str(tmp_path / "m.png")]) == 0
    assert "not in view" in capsys.readouterr().err


def test_encode_names_a_truncated_image_and_refuses_huge_pixels(tmp_path: Path, capsys) -> None:
    good = tmp_path / "i.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(good)
    cut = tmp_path / "cut.png"
    cut.write_bytes(good.read_bytes()[:200])
    _fails(["encode", str(cut), "--encoder", "pixels:8"], capsys, r"cut\.png could not be read as an image")
    _fails(["encode", str(good), "--encoder", "pixels:100000"], capsys, "from 1 to 512")


def _png_header(path: Path, width: int, height: int) -> Path:
    """A PNG file that claims ``width`` x ``height`` pixels (PIL reads the size from its header alone)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")
    )
    return path


@pytest.mark.parametrize("side, pattern", [(20_000, "over 179 megapixels"), (12_000, "12000x12000, 144 megapixels")])
@pytest.mark.parametrize("where", ["encode", "background", "twin-scene"])
def test_an_image_too_large_is_refused_in_one_line(
    tmp_path: Path, capsys, postures: Path, side: int, pattern: str, where: str
) -> None:
    big = _png_header(tmp_path / "big.png", side, side)
    out = tmp_path / "o"
    argv = {
        "encode": ["encode", str(big), "--encoder", "pixels:8"],
        "background": ["run", "--postures", str(postures), "--out", str(out), *FAST, "--background", str(big)],
        "twin-scene": [
            "run",
            "--postures",
            str(postures),
            "--out",
            str(out),
            *FAST,
            "--twin-scene",
            f"room:background={big}",
        ],
    }[where]
    err = _fails(argv, capsys, rf"big\.png is too large an image \({pattern}\); give one of at most 50 megapixels")
    assert "DecompressionBomb" not in err and "warn" not in err
    assert not out.exists()


def test_an_infinite_step_fails_at_once_instead_of_hanging(tmp_path: Path, capsys, postures: Path) -> None:
    out = tmp_path / "inf"
    _fails(["run", "--step-deg", "inf", "--postures", str(postures), "--out", str(out), *FAST[:-2]], capsys, "step_deg")
    assert not out.exists()


@pytest.mark.parametrize(
    "command, extra, pattern",
    [
        ("run", ["--step-deg", "1e-300"], r"step_deg \(--step-deg\) must be in \[0\.01, 360\] degrees"),
        (
            "live",
            ["--clock", "sim", "--joint-speed", "1e-300"],
            r"live\.joint_speed \(--joint-speed\) must be >= 0\.1, got 1e-300",
        ),
        ("run", ["--seed", "-1"], r"phase1\.seed \(--seed\) must be >= 0, got -1"),
        ("run", ["--test-seed", "-1"], r"phase2\.test_seed \(--test-seed\) must be >= 0"),
    ],
)
def test_a_crawling_step_or_a_negative_seed_names_its_option_before_the_folder_is_made(
    command: str, extra: list[str], pattern: str, tmp_path: Path, capsys, postures: Path
) -> None:
    out = tmp_path / "o"
    argv = [command, "--postures", str(postures), "--out", str(out), *FAST, *extra]
    _fails(argv, capsys, pattern)
    assert not out.exists()


def test_the_frame_cap_bounds_the_finest_step(tmp_path: Path, capsys, postures: Path) -> None:
    """0.01 degree a frame: a movement is thousands of postures, but only the 30 frames allowed are made."""
    out = tmp_path / "fine"
    argv = ["run", "--postures", str(postures), "--out", str(out), *FAST[:-2], "--step-deg", "0.01"]
    assert main([*argv, "--max-frames", "30", "--t", "5"]) == 0
    assert json.loads((out / "metrics.json").read_text())["frames"] == 30
    assert "safety cap of 30 frames" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, pattern",
    [
        (["--pooling", "grid:0"], "grid:G"),
        (["--encoder", "dinov2-vits14", "--pooling", "grid:100"], "grid:100 asks for more cells"),
        (["--encoder", "dinov2-vits14", "--pooling", "bodygrid:0"], r"bodygrid:G \(e\.g\. bodygrid:2\)"),
        (["--encoder", "dinov2-vits14", "--pooling", "bodygrid:x"], r"bodygrid:G .*got bodygrid:x"),
        (["--encoder", "dinov2-vits14", "--pooling", "body:3"], r"'body' takes no ':arg'"),
        (["--encoder", "dinov2-vits14", "--pooling", "bodygrid:17"], "bodygrid:17 asks for more cells.*G <= 16"),
        (["--pooling", "body"], r"'pixels' has no token pooling 'body'"),
        (["--t", "6000"], r"--max-frames"),
        (["--t", "1000000"], r"--t.*at most"),
        (["--body", "nope"], "unknown body backend"),
        (["--twin-scene", "kitchen"], r"unknown scene 'kitchen'; scenes: clean, cluttered, dim, outdoor, room, shaky"),
        (["--scene", "room:light=9"], r"phase1\.scene \(--scene\): scene light must be in \[0, 2\]"),
        (["--twin-scene", "room:background=lava"], r"unknown background 'lava'.*brick"),
        (["--twin-scene", "room:glow=1"], r"unknown scene key 'glow'.*; keys: background"),
        (["--twin-scene", "room:background=/no/such/wall.png"], "background image file not found"),
        (["--background", "lava"], r"unknown background 'lava'"),
        (["--latent-dim", "0"], r"latent dimension k \(--latent-dim\) must be a whole number from 1 to 10, got 0"),
        (["--latent-dim", "11"], "from 1 to 10, got 11"),
        (["--per-arm"], "needs a posture model with one block per arm"),
        (["--posture-model", "identity", "--latent-dim", "3"], "the identity posture model has its own latent"),
    ],
)
def test_late_checks_run_before_the_folder_is_made(
    extra: list[str], pattern: str, tmp_path: Path, capsys, postures: Path
) -> None:
    out = tmp_path / "late"
    _fails(["run", "--postures", str(postures), "--out", str(out), *FAST, *extra], capsys, pattern)
    assert not out.exists()


def test_too_many_test_postures_fail_before_the_folder_is_made(tmp_path: Path, capsys) -> None:
    config = tmp_path / "c.json"
    data = ExperimentConfig.from_preset("paper", encoder="pixels:8", t=3, n_test=100_000, dataset_n=240).to_dict()
    config.write_text(json.dumps(data))
    _fails(["run", "--config", str(config), "--out", str(tmp_path / "o"), "--no-progress"], capsys, "n_test=100000")
    assert not (tmp_path / "o").exists()


def test_out_must_name_a_usable_folder(tmp_path: Path, capsys, postures: Path) -> None:
    _fails(["run", "--postures", str(postures), "--out", "", *FAST], capsys, "--out is empty")
    regular = tmp_path / "f.txt"
    regular.write_text("x")
    _fails(["run", "--postures", str(postures), "--out", str(regular), *FAST], capsys, "is a file, not a folder")


def test_an_unusable_cache_says_so_before_phase_1(tmp_path: Path, capsys, postures: Path, monkeypatch) -> None:
    blocker = tmp_path / "cache"
    blocker.mkdir()
    (blocker / "urdf").write_text("a file where the cache wants a folder")
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(blocker))
    out = tmp_path / "ro"
    _fails(
        ["run", "--postures", str(postures), "--out", str(out), "--color", "blue", *FAST], capsys, r"cannot use .*urdf"
    )
    assert not (out / "phase1.npz").exists(), "the simulator's cache is checked before phase 1 runs"


def test_hand_edited_config_files_fail_clearly(tmp_path: Path, capsys) -> None:
    path = tmp_path / "c.json"
    for text, pattern in (
        (json.dumps([1, 2]), "JSON object"),
        (json.dumps({"eps": "abc"}), "eps must be a finite number"),
        ('{"eps": 1' + "0" * 400 + "}", "eps must be a finite number, got an integer of about 401 digits"),
        ("[" * 100_000, r"c\.json is not valid JSON \(nested too deeply"),
        ('{"eps": 1' + "0" * 5000 + "}", r"c\.json holds an integer of 5001 digits, more than can be read \(4300\)"),
    ):
        path.write_text(text)
        err = _fails(["run", "--config", str(path), "--out", str(tmp_path / "x")], capsys, pattern)
        assert "set_int_max_str_digits" not in err
    path.write_bytes('{"preset": "paper", "note": "café"}'.encode("latin-1"))
    err = _fails(["run", "--config", str(path), "--out", str(tmp_path / "x")], capsys, r"c\.json is not UTF-8 text")
    assert "codec" not in err and "save it as UTF-8" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.e2e
def test_resume_takes_no_other_options_and_locks_its_folder(
    tmp_path: Path, capsys, postures: Path, monkeypatch
) -> None:
    out = tmp_path / "r"

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(Pipeline, "phase1", interrupted)
    assert main(["run", "--postures", str(postures), "--out", str(out), *FAST]) == 130
    err = capsys.readouterr().err
    assert f"mirror-imitation run --resume {out}" in err and "Traceback" not in err
    _fails(
        ["run", "--resume", str(out), "--t", "5", "--color", "blue"],
        capsys,
        r"no other run options \(got --t, --color\)",
    )
    with locked(out):
        _fails(["run", "--resume", str(out), "--no-progress"], capsys, "another run is writing into")
    monkeypatch.undo()
    assert main(["run", "--resume", str(out), "--no-progress"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("NMAE ")


def test_a_background_file_that_is_no_image_fails_before_the_folder_is_made(
    tmp_path: Path, capsys, postures: Path
) -> None:
    wall = tmp_path / "wall.png"
    wall.write_text("not a picture")
    out = tmp_path / "o"
    argv = ["run", "--postures", str(postures), "--out", str(out), *FAST, "--twin-scene", f"room:background={wall}"]
    _fails(argv, capsys, r"wall\.png' is not an image")
    assert not out.exists()
    _fails(["render", f"--posture={NEG}", "--scene", "nope", "--out", str(tmp_path / "r.png")], capsys, "unknown scene")
    assert not (tmp_path / "r.png").exists()


@pytest.mark.parametrize(
    "focus, says",
    [
        ("blur", r"unknown focus 'blur'.*known: align, motion, none, oracle, saliency"),
        ("motion:speed=3", "has no parameter 'speed=3'; its parameters: warmup=, threshold=, open=, crop="),
        ("motion:threshold=300", r"threshold must be a whole number in \[1, 254\]"),
        ("motion:warmup=400", r"warm-up of 400 frames is longer than the phase-1 stream \(max_frames 300\)"),
    ],
)
def test_a_bad_focus_is_one_error_line_before_anything_is_written(focus: str, says: str, tmp_path, capsys) -> None:
    out = tmp_path / "f"
    _fails(["run", *FAST, "--max-frames", "300", "--focus", focus, "--out", str(out)], capsys, says)
    assert not out.exists()


@pytest.mark.parametrize(
    "toml, pattern",
    [
        ("seeds = [-1]\n[grid]\nt = [3]\n", r"study field 'seeds': seeds must be whole numbers >= 0, got -1"),
        ("presets = 5\n", r"study field 'presets' must be a preset name or a list of them"),
        ("fixed = 3\n", r"study field 'fixed' must be a table of knob = value"),
        ('seeds = "0-100000000"\n', r"100000001 seeds; a study takes at most 1000"),
    ],
)
def test_a_bad_study_file_fails_before_the_folder_is_made(tmp_path: Path, capsys, toml: str, pattern: str) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(toml)
    out = tmp_path / "study"
    err = _fails(["study", str(spec), "--out", str(out), "--no-progress"], capsys, pattern)
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize("content", ["{}", "[]"])
def test_resuming_a_replaced_study_file_is_a_clear_error(tmp_path: Path, capsys, content: str) -> None:
    (tmp_path / "study.json").write_text(content)
    (tmp_path / "cells").mkdir()
    _fails(["study", "--resume", str(tmp_path)], capsys, r"study\.json is not a study's record.*restore it")
    assert (tmp_path / "study.json").read_text() == content and list(tmp_path.iterdir()) != []


def test_a_read_only_cache_or_out_is_refused_before_any_work(
    tmp_path: Path, capsys, read_only: Path, monkeypatch
) -> None:
    _fails(
        ["dataset", "--out", str(read_only / "d.npz"), "--n", "240"], capsys, rf"cannot write into {read_only} .*--out"
    )
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(read_only))
    config = tmp_path / "c.json"
    config.write_text(
        json.dumps(ExperimentConfig.from_preset("paper", encoder="pixels:8", t=3, dataset_n=240).to_dict())
    )
    err = _fails(
        ["run", "--config", str(config), "--out", str(tmp_path / "o"), "--no-progress"],
        capsys,
        rf"cannot write the babbling dataset into the cache folder {read_only} .*set MIRROR_IMITATION_CACHE",
    )
    assert "building the babbling dataset" not in err, "the cache is checked before the dataset is built"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "extra, pattern",
    [
        (["--kl-weight", "nan"], r"vae\.kl_weight \(--kl-weight\) must be a finite number, got nan"),
        (["--cycle-weight", "inf"], r"vae\.cycle_weight \(--cycle-weight\) must be a finite number, got inf"),
        (["--epochs", "0"], r"vae\.epochs \(--epochs\) must be >= 1, got 0"),
    ],
)
def test_train_vae_refuses_a_weight_that_is_no_number_before_it_trains(
    extra: list[str], pattern: str, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "vae"
    _fails(["train-vae", "--out", str(out), *extra], capsys, pattern)
    assert not out.exists()


def test_bench_refuses_a_bad_preset_or_count_before_it_measures(tmp_path: Path, capsys) -> None:
    out = tmp_path / "b.json"
    _fails(["bench", "--out", str(out), "--run-preset", "nope"], capsys, r"--run-preset 'nope' is no preset")
    _fails(["bench", "--out", str(out), "--frames", "0"], capsys, r"bench\.frames \(--frames\) must be >= 1, got 0")
    assert not out.exists()
