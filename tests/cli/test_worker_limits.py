"""Worker counts have an upper limit: a few a core, said in one ``error:`` line before anything starts."""

import os
from pathlib import Path

import pytest

from mirror_imitation.cli import main
from mirror_imitation.experiment.workercount import WORKERS_PER_CORE, check_workers

LIMIT = WORKERS_PER_CORE * (os.cpu_count() or 1)


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["run", "--encoder", "pixels:8", "--render-workers", str(LIMIT + 1)], "--render-workers"),
        (["bench", "--bodies", "pybullet", "--workers", f"0,{LIMIT + 1}"], "bench --workers"),
        (["bench", "--bodies", "pybullet", "--run-workers", "200000"], "bench --run-workers"),
        (["study", "--grid", "t=3,5", "--set", "encoder=pixels:8", "--workers", "200"], "study --workers"),
        (
            ["study", "--grid", "t=3,5", "--set", "encoder=pixels:8", "--backend", "ray", "--workers", "200"],
            "study --workers",
        ),
    ],
)
def test_too_many_workers_is_one_error_line_naming_the_limit(
    argv: list[str], option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out if argv[0] != "bench" else tmp_path / "bench.json")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and option in errors[0] and f"at most {LIMIT}" in errors[0], errors
    assert not out.exists() and not (tmp_path / "bench.json").exists()


def test_the_limit_itself_is_accepted() -> None:
    check_workers(LIMIT, "--render-workers")
    with pytest.raises(ValueError, match=">= 0"):
        check_workers(-1, "--render-workers")
