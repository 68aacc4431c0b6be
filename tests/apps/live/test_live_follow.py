"""The dashboard's user drags the twin's right elbow; the imitator's left elbow follows (simulated clock).

Issue 22 saw the imitator's elbow read 45.0 whatever the elbow was set to: the twin's frames were focused
by a running median of its last frames, so a twin that held a posture became its own background. The
simulated cameras' focus is now fitted from the batch run's warm-ups; this drives a session as the page
does (:meth:`~mirror_imitation.apps.live.server.Dashboard.command`) at set clock times
(:mod:`~mirror_imitation.apps.live.drag`, as ``benchmarks/bench_elbow.py`` measures it).
"""

import numpy as np
import pytest

from mirror_imitation.apps.live.drag import drag
from mirror_imitation.apps.live.session import LiveConfig, LiveSession, load_memory
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytestmark = pytest.mark.e2e

ELBOWS = (30.0, 70.0, 105.0)
EACH_S = 4.0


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
    try:
        followed = drag(session, "r_elbow", ELBOWS, EACH_S)
    finally:
        session.close()
    assert followed.twin == pytest.approx(list(ELBOWS))
    assert bool(np.all(np.diff(followed.imitator) > 0)) or followed.slope > 0.5, followed
    assert followed.why == "right arm"  # the why-panel: the memory answered, arm by arm
