"""``mirror-imitation track`` end to end: a tiny sweep through the batch run and the live session."""

import json

import numpy as np
import pytest

from mirror_imitation.cli import main
from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF

pytestmark = pytest.mark.e2e

TINY = ["--encoder", "pixels:16", "--t", "20", "--steps", "2", "--max-frames", "120"]
"""Two values a joint (the fewest ``--steps`` takes): 16 swept postures, each compared between the two paths."""


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--steps", "1"], "--steps"),
        (["--steps", "10000"], "--steps"),
        (["--hold", "0"], "--hold"),
        (["--hold", "1e300"], "track.hold_s (--hold) must be <= 60 (from above 0 to 60), got 1e+300"),
        (["--joint-speed", "1e300"], "(--joint-speed) must be <= 1000 (from 0.1 to 1000)"),
        (["--postures", "p.json"], "drop --postures"),
    ],
)
def test_bad_input_is_one_error_line_before_anything_is_written(extra, message, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["track", *TINY, *extra, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and message in lines[0]
    assert not out.exists()


def test_a_tiny_sweep_is_tracked_in_both_paths_with_the_same_answers(tmp_path, capsys) -> None:
    out = tmp_path / "track"
    argv = ["track", *TINY, "--hold", "0.3", "--joint-speed", "180", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| twin joint | imitator joint | batch slope | batch r | live slope | live r |" in printed
    data = json.loads((out / "tracking.json").read_text())
    assert data["steps"] == 2 and data["mirror"] is True
    sweep = json.loads((out / "sweep.json").read_text())
    assert len(sweep) == 8 * 2
    assert (out / "batch" / "metrics.json").is_file() and (out / "live" / "metrics.json").is_file()
    batch, live = data["paths"]["batch"], data["paths"]["live"]
    names = [JOINT_NAMES[j] for j in MOVING_DOF]
    assert list(batch["joints"]) == list(live["joints"]) == list(live["answered"]) == names
    for name in names:
        row = batch["joints"][name]
        assert row["imitator_joint"] == JOINT_NAMES[(JOINT_NAMES.index(name) + 5) % 10]
        assert len(row["swept_deg"]) == len(row["answers_deg"]) == 2 and np.isfinite(row["slope"])
        assert row["r"] is None or -1 - 1e-9 <= row["r"] <= 1 + 1e-9
    # The same memory and the same image (focus included) give the same answer in both paths.
    assert live["answered_vs_batch_max_deg"] == 0.0
    assert live["answered"] == batch["joints"]
    assert live["status"] == "done"


def test_the_live_sweep_of_a_self_model_reads_the_model_its_batch_run_kept(tmp_path, monkeypatch) -> None:
    """The live mode refused a self-model key, so ``track`` of ``imitate-self`` ran only with ``--no-live``;
    its live path now names the batch run's folder, which keeps the model (``live --self-model``)."""
    from mirror_imitation.apps import track
    from mirror_imitation.apps.live import app
    from mirror_imitation.apps.live.settings import LiveConfig
    from mirror_imitation.experiment.config import ExperimentConfig
    from mirror_imitation.experiment.tracking import sweep

    seen = {}

    def fake_run_live(config, live, out, **kwargs):
        seen["live"] = live
        raise RuntimeError("stop here")

    monkeypatch.setattr(app, "run_live", fake_run_live)
    config = ExperimentConfig.from_preset("imitate-self")
    memory = tmp_path / "batch" / "memory.npz"
    with pytest.raises(RuntimeError, match="stop here"):
        track._live(config, LiveConfig(clock="sim"), tmp_path / "live", sweep(2), memory, {})
    assert seen["live"].self_model == str(tmp_path / "batch") and seen["live"].memory == str(memory)
