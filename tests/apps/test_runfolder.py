"""The shared results folder: new/non-empty checks, the lock, and each application's resume hint."""

from pathlib import Path

import pytest

from mirror_imitation.apps.run.folder import (
    LOCK_FILE,
    RESUME_FILES,
    check_new_out,
    locked,
    new_run_dir,
    resume_command,
)


def test_each_app_says_how_its_folder_is_finished(tmp_path: Path) -> None:
    assert resume_command("run", tmp_path) == f"mirror-imitation run --resume {tmp_path}"
    assert resume_command("study", tmp_path) == f"mirror-imitation study --resume {tmp_path}"
    assert resume_command("live", tmp_path) is None
    with pytest.raises(ValueError, match="unknown application 'game'"):
        resume_command("game", tmp_path)


@pytest.mark.parametrize(
    "app, hint",
    [("run", "run --resume"), ("study", "study --resume"), ("live", "live runs cannot be resumed")],
)
def test_a_non_empty_folder_is_refused_with_the_apps_hint(tmp_path: Path, app: str, hint: str) -> None:
    (tmp_path / RESUME_FILES.get(app, "x.txt")).write_text("x")
    with pytest.raises(FileExistsError, match="not empty") as err:
        check_new_out(tmp_path, app)
    assert hint in str(err.value)
    if app == "live":
        assert "--resume" not in str(err.value)


@pytest.mark.parametrize("app", ["run", "study"])
def test_a_folder_that_is_no_apps_folder_is_not_offered_a_resume_that_cannot_work(tmp_path: Path, app: str) -> None:
    """Before: a folder holding only a hidden file suggested ``run --resume DIR``, which then failed."""
    (tmp_path / ".DS_Store").write_text("x")
    with pytest.raises(FileExistsError, match="not empty") as err:
        check_new_out(tmp_path, app)
    assert "--resume" not in str(err.value)
    assert f"it holds .DS_Store but no {RESUME_FILES[app]}: it is not a {app} folder to resume" in str(err.value)


def test_new_and_empty_folders_are_accepted_and_nothing_is_made(tmp_path: Path) -> None:
    assert check_new_out(tmp_path / "new") == tmp_path / "new"
    assert not (tmp_path / "new").exists()
    assert check_new_out(tmp_path) == tmp_path
    with pytest.raises(ValueError, match="--out is empty"):
        check_new_out(" ")
    assert new_run_dir(tmp_path, "paper").parent == tmp_path


def test_a_second_lock_on_one_folder_fails_at_once(tmp_path: Path) -> None:
    with locked(tmp_path):
        assert (tmp_path / LOCK_FILE).is_file()
        with pytest.raises(FileExistsError, match="another run is writing"):
            with locked(tmp_path):
                pass
    with locked(tmp_path):
        pass
