"""End to end: live runs on the simulated clock with the real simulator, encoders, VAE and memory."""

import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.live.app import run_live
from mirror_imitation.apps.live.session import LiveConfig
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytestmark = pytest.mark.e2e

SMALL = dict(t=5, n_test=2, dataset_n=240)
LIVE = LiveConfig(clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False)
REAL_TIME = ("seconds_phase1", "seconds_phase2")
REAL_LIVE = ("real_seconds", "agents")
GOLDEN_LIVE = Path(__file__).resolve().parents[2] / "data" / "golden_live.json"
"""What the sim-clock run of :func:`pixels_run` gave (``python tests/apps/live/test_live_session.py`` records it)."""
PINNED = ("nmae_percent", "nmae_moving_percent", "nmae_raw_percent", "errors_heldout_percent")
PINNED_COUNTS = ("pairs", "frames", "frame_cap_hit", "n_postures", "encoder", "key_dim")
PINNED_LIVE = ("movements", "frames_per_movement_mean", "phase1_clock_seconds", "dropped_frames", "lag_s")
"""Of the run's ``live`` block, what the simulated clock makes repeatable (not its real seconds nor agent rates)."""
CASE = "paper-pixels16-sim"


def _strip(metrics: dict) -> dict:
    out = {k: v for k, v in metrics.items() if k not in REAL_TIME}
    out["live"] = {k: v for k, v in metrics["live"].items() if k not in REAL_LIVE}
    return out


def _memory(out) -> AssociativeMemory:
    return AssociativeMemory.load(out / "memory.npz")


def _pixels_config() -> ExperimentConfig:
    return ExperimentConfig.from_preset("paper", encoder="pixels:16", **SMALL)


def _pinned(metrics: dict) -> dict:
    """The metrics of a sim-clock run that :data:`GOLDEN_LIVE` records."""
    out = {k: metrics[k] for k in (*PINNED, *PINNED_COUNTS)}
    out.update({f"live.{k}": metrics["live"][k] for k in PINNED_LIVE})
    return out


@pytest.fixture(scope="module")
def pixels_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "a"
    config = _pixels_config()
    report = run_live(config, LIVE, out, announce=lambda text: None)
    return config, out, report


def test_a_live_run_writes_its_results_folder(pixels_run) -> None:
    config, out, report = pixels_run
    for name in ("config.json", "live.json", "memory.npz", "phase1.npz", "metrics.json", "timeline.npz"):
        assert (out / name).is_file(), name
    assert (out / "fig1_pairs.png").is_file() and (out / "phase2_error.png").is_file()
    assert ExperimentConfig.from_dict(json.loads((out / "config.json").read_text())) == config
    saved = json.loads((out / "live.json").read_text())
    assert saved.pop("source") == "twin" and LiveConfig(**saved) == LIVE
    metrics = json.loads((out / "metrics.json").read_text())
    live = metrics["live"]
    assert live["status"] == "done" and live["complete"]
    assert metrics["pairs"] == 5 and metrics["n_postures"] == 2
    assert metrics["provenance"]["versions"]["pybullet"] and "vae_decoder" in metrics["provenance"]["models"]
    assert json.loads((out / "config.json").read_text())["provenance"] == metrics["provenance"]
    assert 0 <= metrics["nmae_percent"] < 100 and np.isfinite(metrics["nmae_raw_percent"])
    assert live["frames_per_movement_mean"] >= 1 and live["movements"] >= 1
    assert live["lag_s"] is not None and 0 <= live["lag_s"] <= 5
    assert live["frame_to_goal_latency_ms"] > 0
    agents = {a["agent"]: a for a in live["agents"]}
    assert {"learner-body", "mirror-camera", "perception", "association", "babbling", "twin-driver"} <= set(agents)
    assert agents["perception"]["latency_ms"] == pytest.approx(5.0)
    assert agents["mirror-camera"]["rate_hz"] == pytest.approx(1 / 0.055, rel=0.01)
    with np.load(out / "timeline.npz") as z:
        assert len(z["t"]) > 10 and z["target"].shape == z["imitator"].shape == (len(z["t"]), 10)
        assert np.all(np.diff(z["t"]) > 0) and np.isfinite(z["nmae_percent"]).all()
    with np.load(out / "phase1.npz") as z:
        assert int(z["kept"].sum()) == 5 and len(z["kept"]) == metrics["frames"]


def test_the_simulated_clock_run_gives_the_recorded_numbers(pixels_run, golden) -> None:
    """Counts exactly, floats within 1e-5 relative of the recorded file (the rule of tests/experiment/test_golden.py:
    exact on one machine, which the next test checks by running twice; the last bits may differ on another CPU)."""
    live_golden = type(golden)(GOLDEN_LIVE)
    spec = live_golden.cases[CASE]
    assert spec["overrides"] == {"encoder": "pixels:16", **SMALL}
    assert {k: v for k, v in asdict(LIVE).items() if k in spec["live"]} == spec["live"]  # a new setting may be added
    config, out, report = pixels_run
    problems = live_golden.mismatches(CASE, _pinned(report.metrics))
    assert not problems, "\n".join(problems)


def test_the_simulated_clock_makes_a_live_run_repeatable(pixels_run, tmp_path) -> None:
    config, out, report = pixels_run
    again = run_live(config, LIVE, tmp_path / "b", announce=lambda text: None)
    first, second = _memory(out), _memory(tmp_path / "b")
    assert np.array_equal(first.keys, second.keys) and np.array_equal(first.values, second.values)
    assert _strip(again.metrics) == _strip(report.metrics)
    with np.load(out / "timeline.npz") as a, np.load(tmp_path / "b" / "timeline.npz") as b:
        assert np.array_equal(a["imitator"], b["imitator"])


def test_phase_2_starts_from_a_saved_memory(pixels_run, tmp_path) -> None:
    config, out, report = pixels_run
    live = LiveConfig(clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False, memory=str(out / "memory.npz"))
    again = run_live(config, live, tmp_path / "p2", announce=lambda text: None)
    assert again.metrics["frames"] == 0 and again.metrics["live"]["phase1_clock_seconds"] == 0
    assert again.metrics["pairs"] == 5 and again.metrics["live"]["complete"]
    assert np.array_equal(_memory(tmp_path / "p2").keys, _memory(out).keys)


def test_the_duration_stops_a_run_with_what_it_had(tmp_path) -> None:
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", **SMALL)
    live = LiveConfig(clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False, duration=0.3)
    report = run_live(config, live, tmp_path / "d", announce=lambda text: None)
    assert report.metrics["live"]["status"] == "duration" and not report.metrics["live"]["complete"]
    assert "nmae_percent" not in report.metrics
    assert json.loads((tmp_path / "d" / "metrics.json").read_text())["live"]["status"] == "duration"


def test_a_live_run_with_the_default_vit(tmp_path) -> None:
    config = ExperimentConfig.from_preset("paper", t=5, n_test=1, dataset_n=240)
    fast = LiveConfig(clock="sim", joint_speed=180.0, hold_s=0.2, showcase=False)
    report = run_live(config, fast, tmp_path / "vit", announce=lambda text: None)
    assert report.metrics["encoder"].startswith("dinov2-vits14") and report.metrics["key_dim"] == 384
    assert report.metrics["pairs"] == 5 and report.metrics["live"]["complete"]
    assert 0 <= report.metrics["nmae_percent"] < 100
    agents = {a["agent"]: a for a in report.metrics["live"]["agents"]}
    assert agents["perception"]["latency_ms"] == pytest.approx(100.0)
    assert report.metrics["live"]["dropped_frames"] > 0


def test_a_live_run_writes_a_rerun_recording(tmp_path) -> None:
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")
    from rerun.chunk import RrdReader

    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", **SMALL)
    rrd = tmp_path / "live.rrd"
    report = run_live(config, LIVE, tmp_path / "r", announce=lambda text: None, rerun=rrd)
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    with np.load(tmp_path / "r" / "timeline.npz") as z:
        samples = len(z["t"])
    assert rows["/mirror/image"] == report.metrics["frames"]
    assert rows["/twin/image"] == rows["/imitation/nmae"] == report.metrics["n_postures"]
    assert rows["/clock/nmae"] == rows["/clock/imitator/r_elbow"] == samples > 10
    assert rows["/imitator/why/weights"] == rows["/imitator/why/top_pair"] == report.metrics["n_postures"]


@pytest.mark.parametrize("preset", ["best", "imitate"])
def test_every_preset_family_runs_live_on_the_sim_clock(preset, tmp_path) -> None:
    """Each stored pair's key is that of its posture rendered again (the image and the posture are of one instant),
    and phase 1 offers the memory frames --step-deg apart, and the arm still at the end of each movement."""
    config = ExperimentConfig.from_preset(preset, **SMALL)
    report = run_live(config, LIVE, tmp_path / preset, announce=lambda text: None)
    metrics = report.metrics
    assert metrics["live"]["status"] == "done" and metrics["live"]["complete"], metrics["live"]["failures"]
    assert metrics["pairs"] == 5 and np.isfinite(metrics["nmae_raw_percent"])
    memory = _memory(tmp_path / preset)
    assert memory.values.shape == (5, 8 if preset == "imitate" else 2)
    with np.load(tmp_path / preset / "phase1.npz") as z:
        postures, kept = z["postures"], z["kept"]
    steps = np.abs(np.diff(postures, axis=0)).max(axis=1)
    assert np.all(steps > 0), "the arm still at a goal is offered once"
    shorter = int(np.sum(steps < config.phase1.step_deg))
    assert shorter <= metrics["live"]["movements"], "frames --step-deg apart, and one at the end of each movement"
    if preset == "imitate":  # 20 degrees between frames, more than the arm moves between two frames at 90 deg/s
        assert metrics["live"]["skipped_frames"] > 0
    pipe = build(config)
    learner = pipe.learner()
    try:
        encoder = pipe.stream_encoder(pipe.learner_focus(learner))
        for posture, key in zip(postures[kept], memory.keys, strict=True):
            learner.set_posture(posture)
            again = encoder.encode(learner.render()[None])[0]
            np.testing.assert_allclose(key, again, rtol=1e-5, atol=1e-6, err_msg="a pair's image and posture differ")
    finally:
        learner.close()


def _record() -> None:
    """Run the sim-clock case on this machine and write :data:`GOLDEN_LIVE` again (after a change meant to move it)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from conftest import instruction_set  # type: ignore[import-not-found]
    from mirror_imitation.fileio import write_bytes

    with tempfile.TemporaryDirectory() as tmp:
        report = run_live(_pixels_config(), LIVE, Path(tmp) / "a", announce=lambda text: None)
    case = {"preset": "paper", "overrides": {"encoder": "pixels:16", **SMALL}, "live": asdict(LIVE)}
    data = {"recorded_on": instruction_set(), "cases": {CASE: {**case, "metrics": _pinned(report.metrics)}}}
    write_bytes(GOLDEN_LIVE, (json.dumps(data, indent=1) + "\n").encode())
    print(CASE, {k: report.metrics[k] for k in ("nmae_percent", "nmae_raw_percent", "pairs", "frames")})


if __name__ == "__main__":
    _record()
