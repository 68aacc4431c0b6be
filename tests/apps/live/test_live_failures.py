"""A failing agent is reported by name (log, metrics, dashboard) and the run stops with what it had."""

import json
import logging

import numpy as np
import pytest

from mirror_imitation.apps.live.app import write_results
from mirror_imitation.apps.live.server import Dashboard
from mirror_imitation.apps.live.session import LiveConfig, LiveSession
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytestmark = pytest.mark.e2e


class BreaksAfter:
    """The real encoder for ``n`` images, then ``error`` (a camera unplugged, Ctrl-C)."""

    def __init__(self, encoder, n: int, error: BaseException) -> None:
        self.encoder, self.n, self.error = encoder, n, error
        self.name, self.dim = encoder.name, encoder.dim

    def encode(self, images):
        if self.n == 0:
            raise self.error
        self.n -= 1
        return self.encoder.encode(images)


@pytest.fixture(scope="module")
def pipe():
    return build(ExperimentConfig.from_preset("paper", encoder="pixels:16", t=20, n_test=2, dataset_n=240))


def _session(pipe, error: BaseException) -> LiveSession:
    session = LiveSession(pipe, LiveConfig(clock="sim", showcase=False, frame_step_deg=0.0))  # every frame offered
    session.perception.encoder = BreaksAfter(pipe.encoder, 8, error)
    return session


def test_a_failing_agent_stops_the_run_and_is_named_everywhere(pipe, tmp_path, caplog) -> None:
    session = _session(pipe, OSError("camera unplugged"))
    dashboard = Dashboard(session)
    with caplog.at_level(logging.ERROR, logger="mirror_imitation"):
        outcome = session.run()
    try:
        assert outcome.status == "failed"
        assert outcome.failures == [{"agent": "perception", "error": "OSError: camera unplugged"}]
        assert any("agent perception failed" in r.getMessage() for r in caplog.records)
        message = dashboard.message({})
        assert message["status"] == "failed" and message["errors"][0]["agent"] == "perception"
        assert len(message["points"]) == 8 and message["pairs"] == len(outcome.memory) >= 1
        metrics = write_results(tmp_path, pipe, outcome)
    finally:
        session.close()
    assert metrics["live"]["status"] == "failed" and metrics["pairs"] == len(outcome.memory)
    assert json.loads((tmp_path / "metrics.json").read_text())["live"]["failures"][0]["agent"] == "perception"
    assert np.array_equal(AssociativeMemory.load(tmp_path / "memory.npz").keys, outcome.memory.keys)
    with np.load(tmp_path / "phase1.npz") as z:
        assert len(z["kept"]) == 8


def test_ctrl_c_stops_the_run_with_what_it_had(pipe, tmp_path) -> None:
    session = _session(pipe, KeyboardInterrupt())
    outcome = session.run()
    session.close()
    assert outcome.status == "interrupted" and not outcome.complete
    assert len(outcome.record.kept) == 8 and len(outcome.memory) == int(outcome.record.kept.sum())
