"""The user agent on the simulated clock: the twin takes what the page sets; nothing set, nothing changes."""

import json

import numpy as np
import pytest

from mirror_imitation.apps.live.app import run_live
from mirror_imitation.apps.live.commands import CommandError
from mirror_imitation.apps.live.server import Dashboard
from mirror_imitation.apps.live.session import LiveConfig, LiveSession, load_memory
from mirror_imitation.apps.live.topics import LEARNER, TWIN, USER_TWIN
from mirror_imitation.apps.live.why import THUMBNAILS_FILE
from mirror_imitation.core.joints import JOINT_NAMES
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytestmark = pytest.mark.e2e

ELBOW = JOINT_NAMES.index("r_elbow")


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", t=8, n_test=2, dataset_n=240)
    out = tmp_path_factory.mktemp("user") / "a"
    run_live(config, LiveConfig(clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False), out, announce=print)
    return build(config), out


def _session(pipe, out, display: bool, duration: float = 600.0) -> LiveSession:
    live = LiveConfig(
        clock="sim", joint_speed=90.0, hold_s=0.5, showcase=False, memory=str(out / "memory.npz"), duration=duration
    )
    return LiveSession(pipe, live, load_memory(out / "memory.npz", pipe), display=display)


def test_phase_1_keeps_a_thumbnail_per_stored_pair(learned) -> None:
    _, out = learned
    with np.load(out / THUMBNAILS_FILE) as z:
        assert z["thumbnails"].shape == (8, 56, 56, 3) and z["thumbnails"].std() > 0


def test_without_commands_the_dashboard_changes_nothing(learned) -> None:
    pipe, out = learned
    plain, shown = _session(pipe, out, display=False), _session(pipe, out, display=True)
    try:
        a, b = plain.run(), shown.run()
    finally:
        plain.close()
        shown.close()
    assert a.status == b.status == "done"
    assert np.array_equal(a.trace_imitator, b.trace_imitator) and np.array_equal(a.trace_t, b.trace_t)
    assert np.array_equal(
        np.stack([i.taken for i in a.imitations.values()]), np.stack([i.taken for i in b.imitations.values()])
    )
    assert shown.user.applied == 0 and shown.board.value(USER_TWIN) is None


def test_a_joint_set_on_the_page_moves_the_twin_and_the_test_postures_wait(learned) -> None:
    pipe, out = learned
    session = _session(pipe, out, display=True, duration=5.0)
    dashboard = Dashboard(session)
    try:
        answer = dashboard.command(json.dumps({"cmd": "joints", "degrees": {"r_elbow": 999}}).encode())
        assert answer["clamped"] == ["r_elbow"] and answer["degrees"]["r_elbow"] == pytest.approx(105.8)
        outcome = session.run()
        message = dashboard.message({})
    finally:
        session.close()
    assert outcome.status == "duration" and not outcome.imitations  # the driver held off: nothing scored
    assert session.board.value(TWIN.posture).posture[ELBOW] == pytest.approx(105.8)
    assert message["twin"][ELBOW] == pytest.approx(105.8) and message["user"]["held"]
    assert message["imitator"] == [round(float(a), 2) for a in session.board.value(LEARNER.posture).posture]
    assert len(message["error_series"]) > 10
    why = message["why"]
    assert why and why[0]["label"] == "both arms" and 0 < sum(p["weight"] for p in why[0]["pairs"]) <= 1 + 1e-9
    assert all(p["thumb"].startswith("data:image/jpeg") for p in why[0]["pairs"])
    with pytest.raises(CommandError, match="run is over") as err:
        dashboard.command(b'{"cmd": "random"}')
    assert err.value.status == 409
