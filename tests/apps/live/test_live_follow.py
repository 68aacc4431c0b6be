"""The dashboard's user drags the twin's right elbow; the imitator's left elbow follows (simulated clock).

Issue 22 saw the imitator's elbow read 45.0 whatever the elbow was set to: the twin's frames were focused
by a running median of its last frames, so a twin that held a posture became its own background. The
simulated cameras' focus is now fitted from the batch run's warm-ups; this drives a session as the page
does (:meth:`~mirror_imitation.apps.live.server.Dashboard.command`) at set clock times.
"""

import json

import numpy as np
import pytest

from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.server import Dashboard
from mirror_imitation.apps.live.session import LiveConfig, LiveSession, load_memory
from mirror_imitation.apps.live.topics import LEARNER, TWIN
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.core.joints import JOINT_NAMES, REST_POSTURE
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build
from mirror_imitation.experiment.tracking import line_fit

pytestmark = pytest.mark.e2e

R_ELBOW, L_ELBOW = JOINT_NAMES.index("r_elbow"), JOINT_NAMES.index("l_elbow")
ELBOWS = (30.0, 70.0, 105.0)
EACH_S = 4.0


class _User(Agent):
    """Sets the twin to rest, then its right elbow to each of ``ELBOWS`` for ``EACH_S`` clock seconds, and
    samples the twin's and the imitator's elbows at the end of each setting."""

    name = "test-user"
    period = 0.05
    phases = frozenset({2})
    reads = frozenset({LEARNER.posture, TWIN.posture})

    def __init__(self, dashboard: Dashboard) -> None:
        self.dashboard = dashboard
        self.sent = -2
        self.samples: dict[int, tuple[float, float]] = {}

    def step(self, board, now, trigger):
        k = int(now // EACH_S) - 1  # the first EACH_S seconds at rest
        if k != self.sent and k < len(ELBOWS):
            self.sent = k
            degrees = dict(zip(JOINT_NAMES, REST_POSTURE.tolist(), strict=True))
            if k >= 0:
                degrees["r_elbow"] = ELBOWS[k]
            self.dashboard.command(json.dumps({"cmd": "joints", "degrees": degrees}).encode())
        if 0 <= k < len(ELBOWS) and now % EACH_S > EACH_S - 0.2:
            twin, imitator = board.value(TWIN.posture), board.value(LEARNER.posture)
            self.samples[k] = (float(twin.posture[R_ELBOW]), float(imitator.posture[L_ELBOW]))
        return None


def test_the_imitator_follows_an_elbow_dragged_on_the_page(tmp_path) -> None:
    config = ExperimentConfig.from_preset(
        "imitate", t=200, encoder="pixels:32", n_test=2
    )  # t as when the following was measured
    run_experiment(config, tmp_path / "batch", progress=False, cache=True)  # the key cache: the same memory, made once
    pipe = build(config)
    memory = tmp_path / "batch" / "memory.npz"
    live = LiveConfig(
        clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False, memory=str(memory), duration=EACH_S * 4 + 0.5
    )
    session = LiveSession(pipe, live, load_memory(memory, pipe), display=True)
    user = _User(Dashboard(session))
    session.agents.append(user)
    session.runner = session._runner()
    try:
        session.run()
    finally:
        session.close()
    assert sorted(user.samples) == [0, 1, 2]
    twin = [user.samples[k][0] for k in range(3)]
    followed = [user.samples[k][1] for k in range(3)]
    assert twin == pytest.approx(list(ELBOWS))
    slope, _ = line_fit(np.array(twin), np.array(followed))
    assert bool(np.all(np.diff(followed) > 0)) or slope > 0.5, (followed, slope)
