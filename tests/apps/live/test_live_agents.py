"""The agents without the simulator: the body's joint speed, the babbling goals."""

import numpy as np
import pytest

from mirror_imitation.apps.live.agents import BodyAgent
from mirror_imitation.apps.live.blackboard import Blackboard
from mirror_imitation.apps.live.clock import SimClock
from mirror_imitation.apps.live.messages import Goal
from mirror_imitation.apps.live.topics import LEARNER
from mirror_imitation.core.joints import REST_POSTURE


def test_the_body_moves_at_its_joint_speed_and_says_when_it_arrived() -> None:
    clock = SimClock()
    board = Blackboard(clock)
    body = BodyAgent("learner", REST_POSTURE, speed=30.0, period=0.1, phases=frozenset({1}))
    first = body.step(board, 0.0, None)
    assert first[LEARNER.arrived] == 0 and not first[LEARNER.posture].moving
    goal_posture = REST_POSTURE.copy()
    goal_posture[1] += 30.0  # a 30 degree move of one joint: one second at 30 deg/s
    goal = board.write(LEARNER.goal, Goal.to(goal_posture))
    postures, arrived_at = [], None
    for tick in range(1, 20):
        out = body.step(board, tick * 0.1, None)
        if out is None:
            break
        postures.append(out[LEARNER.posture].posture)
        if LEARNER.arrived in out:
            arrived_at = tick * 0.1
            assert out[LEARNER.arrived] == goal.seq
    steps = np.diff(np.stack([REST_POSTURE, *postures]), axis=0)
    assert np.abs(steps).max() <= 3.0 + 1e-9  # 30 deg/s for 0.1 s
    assert arrived_at == pytest.approx(1.0)
    assert np.allclose(postures[-1], goal_posture)
    assert body.step(board, 2.5, None) is None  # at rest until a new goal


@pytest.mark.parametrize("kind", ["latent", "cover"])
def test_live_babbling_draws_the_batch_runs_goals_for_any_posture_model(kind) -> None:
    from mirror_imitation.apps.live.agents import BabblingAgent
    from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser
    from mirror_imitation.posture.codec import IdentityCodec

    codec = IdentityCodec()
    rng = np.random.default_rng(7)
    repertoire = np.tile(REST_POSTURE, (30, 1)) + rng.uniform(0, 20, (30, 10)) * (np.arange(10) % 5 != 4)

    def chooser() -> GoalChooser:
        return GoalChooser(codec, np.random.default_rng(3), kind=kind, repertoire=repertoire, cover=4)

    agent = BabblingAgent(BabblingPolicy(chooser(), step_deg=20.0), cost=0.001)
    board = Blackboard(SimClock())
    expected = chooser()
    for _ in range(4):
        seen = board.write("phase1.seen", 0 if board.read("learner.goal") is None else board.read("learner.goal").seq)
        out = agent.step(board, 0.0, seen)
        goal = board.write("learner.goal", out["learner.goal"])
        want = expected.next(REST_POSTURE)
        np.testing.assert_array_equal(goal.value.posture, want.posture)
        assert goal.value.latent.shape == (codec.latent_dim,)
    assert agent.trigger_for(1) == "phase1.seen", "the arm holds at its goal until phase 1 saw it there"
    stale = board.write("phase1.seen", board.read("learner.goal").seq - 1)
    assert agent.step(board, 0.0, stale) is None, "a frame of the goal before is no reason to move on"
