"""An export refuses what it cannot write faithfully: one ``error:`` line, and nothing left behind."""

import errno
import fcntl
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mirror_imitation.apps.live.app import run_live
from mirror_imitation.apps.live.session import LiveConfig
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig

pytestmark = pytest.mark.e2e

SMALL = dict(encoder="pixels:16", t=4, n_test=2, dataset_n=240, max_frames=40, step_deg=8.0)


@pytest.fixture(scope="module")
def backdrop_run(tmp_path_factory):
    """A small run whose twin stands before an image file (a wall in its world)."""
    root = tmp_path_factory.mktemp("refusals")
    picture = root / "wall.png"
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(picture)
    config = ExperimentConfig.from_preset("paper", twin_scene=f"clean:background={picture}", **SMALL)
    run_experiment(config, root / "run", progress=False)
    return root / "run", picture


def _refused(capsys, run: Path, out: Path, *words: str) -> str:
    assert main(["export", str(run), "--lerobot", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    for word in words:
        assert word in err[0], (word, err[0])
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.tmp")]
    return err[0]


def _copy(run: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(run, tmp_path / "copy"))


def test_a_non_empty_out_or_a_file_is_refused_and_kept(backdrop_run, tmp_path, capsys) -> None:
    run, _ = backdrop_run
    out = tmp_path / "full"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    _refused(capsys, run, out, "not empty", "never overwrites")
    assert [p.name for p in out.iterdir()] == ["mine.txt"]
    (tmp_path / "file").write_text("x")
    _refused(capsys, run, tmp_path / "file", "is a file")
    with pytest.raises(SystemExit) as stop:
        main(["export", str(run)])
    assert stop.value.code == 2 and "required: --lerobot" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        ("metrics", ("not a finished run", "metrics.json")),
        ("phase2", ("not a finished run", "phase2.npz")),
        ("truncated", ("phase1.npz is damaged",)),
        ("edited", ("config.json was changed after the run",)),
        ("old", ("holds no babbling goals", "--config")),
        ("petabytes", ("phase1.npz is damaged", "postures.npy declares shape")),
        ("too many", ("phase1.npz is damaged", "kept declares shape (41,)", "at most 40 rows")),
        ("1e300", ("phase1.npz is damaged", "postures hold 1e+300 deg", "outside its range")),
        ("nan", ("phase2.npz is damaged", "heldout.taken hold numbers that are not finite")),
    ],
)
def test_an_incomplete_damaged_or_edited_run_is_refused(
    backdrop_run, tmp_path, capsys, rewrite_npz, damage, words
) -> None:
    copy = _copy(backdrop_run[0], tmp_path)
    if damage == "metrics":
        (copy / "metrics.json").unlink()
    elif damage == "phase2":
        (copy / "phase2.npz").unlink()
    elif damage == "truncated":
        data = (copy / "phase1.npz").read_bytes()
        (copy / "phase1.npz").write_bytes(data[: len(data) // 2])
    elif damage == "edited":
        config = json.loads((copy / "config.json").read_text())
        config["memory"]["t"] = 3
        (copy / "config.json").write_text(json.dumps(config))
    elif damage == "old":  # a run folder made before export existed: phase1.npz without the goals
        with np.load(copy / "phase1.npz") as z:
            kept = {k: z[k] for k in z.files if k != "goals"}
        np.savez(copy / "phase1.npz", **kept)
    elif damage == "petabytes":  # a crafted header: before, "Unable to allocate 71.1 PiB"
        rewrite_npz(copy / "phase1.npz", postures=(10**9, 10**7))
    elif damage == "too many":  # consistent headers, more frames than the run's max_frames (40) could see
        rewrite_npz(copy / "phase1.npz", kept=np.zeros(41, bool))
    elif damage == "1e300":  # before, written as inf into observation.state
        with np.load(copy / "phase1.npz") as z:
            postures = z["postures"].copy()
        postures[1, 0] = 1e300
        rewrite_npz(copy / "phase1.npz", postures=postures)
    else:  # before, refused seconds later, by the dataset writer, without naming the file
        with np.load(copy / "phase2.npz") as z:
            taken = z["heldout.taken"].copy()
        taken[0, 3] = np.nan
        rewrite_npz(copy / "phase2.npz", **{"heldout.taken": taken})
    _refused(capsys, copy, tmp_path / "out", *words)
    assert not (tmp_path / "out").exists()


def test_a_deleted_backdrop_file_is_named(backdrop_run, tmp_path, capsys) -> None:
    run, picture = backdrop_run
    moved = picture.with_name("moved.png")
    picture.rename(moved)
    try:
        _refused(capsys, run, tmp_path / "out", str(picture), "cannot render")
    finally:
        moved.rename(picture)
    assert main(["export", str(run), "--lerobot", str(tmp_path / "out")]) == 0  # with the file back, it exports
    assert "LeRobot v3.0 datasets in" in capsys.readouterr().out


def test_a_live_folder_says_what_it_lacks(tmp_path, capsys) -> None:
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", t=4, n_test=2, dataset_n=240)
    live = LiveConfig(clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False)
    run_live(config, live, tmp_path / "live", announce=lambda text: None)
    _refused(capsys, tmp_path / "live", tmp_path / "out", "is a live run", "babbling goal", "phase2.npz")


def test_a_killed_exports_temporary_folders_are_removed_by_the_next(backdrop_run, tmp_path, capsys) -> None:
    """``kill -9`` mid-export left ``.OUT.tmp.*`` for good; a folder still being written (locked) is kept."""
    run, _ = backdrop_run
    out = tmp_path / "E"
    killed = tmp_path / ".E.tmp.k1ll3d"
    (killed / "mirror").mkdir(parents=True)
    (killed / "mirror" / "part.parquet").write_bytes(b"half")
    busy = tmp_path / ".E.tmp.bu5y"
    busy.mkdir()
    other = tmp_path / ".F.tmp.n0tm1ne"
    other.mkdir()
    with open(busy / ".export.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        assert main(["export", str(run), "--lerobot", str(out)]) == 0
    assert "LeRobot v3.0 datasets in" in capsys.readouterr().out
    assert not killed.exists() and busy.is_dir() and other.is_dir()
    assert not (out / ".export.lock").exists()


def test_a_full_disk_names_the_file_of_the_export_not_its_temporary_folder(
    backdrop_run, tmp_path, capsys, monkeypatch
) -> None:
    """Before: ``cannot use .E.tmp.2ocqwjmd/...`` (or no file at all)."""
    from mirror_imitation.apps import export

    def full(root: Path, **kwargs: object) -> None:
        (root / "meta").mkdir(parents=True)
        raise OSError(errno.ENOSPC, "No space left on device", str(root / "meta" / "info.json"))

    monkeypatch.setattr(export, "write_dataset", full)
    out = tmp_path / "E"
    line = _refused(capsys, backdrop_run[0], out, f"{out / 'mirror' / 'meta' / 'info.json'}", "free some disk space")
    assert ".tmp." not in line and not out.exists()


def test_a_path_that_is_not_utf8_is_refused_before_any_work(backdrop_run, tmp_path, capsys) -> None:
    """Before: a surrogate error from the dataset writer, seconds later."""
    out = Path(os.fsdecode(bytes(tmp_path) + b"/E\xff"))
    _refused(capsys, backdrop_run[0], out, "is not a UTF-8 path", "--lerobot")
