"""``mirror-imitation live``: one clear error line before anything is written, and a small sim-clock run."""

import json
import socket

import numpy as np
import pytest

from mirror_imitation.cli import main
from mirror_imitation.core.memory import AssociativeMemory

SMALL = ["--clock", "sim", "--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--no-showcase", "-q"]


def _error(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--joint-speed", "0"], "live.joint_speed (--joint-speed) must be > 0, got 0.0"),
        (["--joint-speed", "-5"], "must be > 0, got -5.0"),
        (["--duration", "0"], "live.duration (--duration) must be > 0"),
        (["--hold", "nan"], "live.hold_s (--hold) must be a finite number, got nan"),
        (["--hold", "1e300"], "live.hold_s (--hold) must be <= 60 (from above 0 to 60), got 1e+300"),
        (["--frame-step", "1e300"], "live.frame_step_deg (--frame-step) must be <= 180 (from 0 to 180)"),
        (["--joint-speed", "1e300"], "live.joint_speed (--joint-speed) must be <= 1000 (from 0.1 to 1000)"),
        (["--still-threshold", "300"], "(--still-threshold) must be <= 255 (from above 0 to 255), got 300.0"),
        (["--memory", "nowhere.npz"], "memory file not found"),
        (["--resume", "x"], "cannot be resumed"),
        (["--source", "radio"], "--source"),
        (["--serve", "--port", "70000"], "--port must be in 0..65535"),
        (["--focus", "oracle"], "needs the renderer's masks, which live frames do not carry"),
        (
            ["--encoder", "selfmodel:embed", "--per-arm", "--posture-model", "identity"],
            "the live mode does not train a self-model",
        ),
        (["--perception-batch", "0"], "live.perception_batch (--perception-batch) must be >= 1, got 0"),
        (["--perception-batch", "-1"], "must be >= 1, got -1"),
        (["--perception-batch", "1000000000"], "live.perception_batch (--perception-batch) must be <= 64"),
    ],
)
def test_bad_input_is_one_error_line_and_no_folder(tmp_path, capsys, extra, message) -> None:
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), *extra]) == 2
    assert message in _error(capsys)
    assert not out.exists()


def test_a_perception_batch_that_is_no_number_is_a_usage_error(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stopped:
        main(["live", *SMALL, "--out", str(out), "--perception-batch", "x"])
    assert stopped.value.code == 2 and "argument --perception-batch: invalid int value: 'x'" in capsys.readouterr().err
    assert not out.exists()


def test_a_busy_port_is_an_error_before_anything_is_written(tmp_path, capsys) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        out = tmp_path / "out"
        assert main(["live", *SMALL, "--out", str(out), "--serve", "--port", str(port)]) == 2
    line = _error(capsys)
    assert f"127.0.0.1:{port}" in line and "choose another --port" in line
    assert not out.exists()


def test_a_memory_of_another_key_dimension_is_refused(tmp_path, capsys) -> None:
    memory = AssociativeMemory(384, 2, capacity=5, encoder="dinov2-vits14[cls]")
    memory.add(np.ones(384, np.float32), np.zeros(2))
    memory.save(tmp_path / "m.npz")
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), "--memory", str(tmp_path / "m.npz")]) == 2
    line = _error(capsys)
    assert "dimension 384" in line and "dimension 768" in line
    assert not out.exists()


@pytest.mark.parametrize("meta", ["[1, 2]", '"text"', "[" * 100_000])
def test_a_memory_whose_metadata_is_no_object_is_refused(tmp_path, capsys, meta: str) -> None:
    path = tmp_path / "m.npz"
    np.savez(path, keys=np.zeros((1, 768), np.float32), values=np.zeros((1, 2)), meta=np.array([meta]))
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), "--memory", str(path)]) == 2
    assert "m.npz is not a valid memory file" in _error(capsys)
    assert not out.exists()


def test_an_existing_folder_is_never_overwritten(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["live", *SMALL, "--out", str(out)]) == 2
    line = _error(capsys)
    assert "never overwritten" in line and "cannot be resumed" in line
    assert "--resume" not in line, "a live run cannot be resumed: its error must not suggest it"
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.e2e
def test_live_prints_its_summary(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["live", *SMALL, "--joint-speed", "180", "--hold", "0.3", "--out", str(out)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("NMAE ") and "5 pairs" in last and "status done" in last and str(out) in last


def test_live_runs_behind_a_running_motion_focus(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["live", *SMALL, "--focus", "motion:warmup=6", "--joint-speed", "180", "--hold", "0.3"]
    assert main([*argv, "--out", str(out)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert "5 pairs" in last and "status done" in last
    memory = AssociativeMemory.load(out / "memory.npz")
    assert memory.encoder == "pixels:16|focus=motion:crop=0,open=3,threshold=25,warmup=6"


@pytest.mark.e2e
def test_the_paper_preset_runs_live_with_a_perception_batch(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = ["live", "--clock", "sim", "--preset", "paper", "--t", "10", "--n-test", "2", "--no-showcase", "-q"]
    assert main([*argv, "--perception-batch", "4", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["live"]["status"] == "done" and metrics["live"]["complete"]
    assert metrics["pairs"] == 10 and 0 <= metrics["nmae_percent"] < 100
    assert json.loads((out / "live.json").read_text())["perception_batch"] == 4
    perception = {a["agent"]: a for a in metrics["live"]["agents"]}["perception"]
    assert perception["latency_ms"] > 100.0, "some step encoded a batch and was charged more than one image"
    assert metrics["live"]["perceived_frames"] > perception["steps"], "some step encoded more than one frame"


@pytest.mark.parametrize(
    ("value_dim", "scale", "message"),
    [(3, 1.0, "values of dimension 3, but this run's posture model gives 2"), (2, 1e308, "cannot turn into postures")],
)
def test_a_memory_whose_values_the_posture_model_cannot_take_is_refused_before_anything_is_written(
    tmp_path, capsys, value_dim: int, scale: float, message: str
) -> None:
    memory = AssociativeMemory(768, value_dim, capacity=5, encoder="pixels:16")
    for i in range(3):
        memory.add(np.full(768, i, np.float32), np.full(value_dim, scale * (i - 1)))
    memory.save(tmp_path / "m.npz")
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), "--memory", str(tmp_path / "m.npz")]) == 2
    assert message in _error(capsys)
    assert not out.exists()
