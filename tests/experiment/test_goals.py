"""The babbling policy (mirror_imitation.experiment.goals): goals of every kind, any posture model, paths."""

import numpy as np
import pytest

from mirror_imitation.core.joints import REST_POSTURE, as_postures, mirror_posture
from mirror_imitation.experiment.goals import (
    BabblingPolicy,
    GoalChooser,
    babble,
    babble_with_goals,
    frame_goals,
    latent_path,
)
from mirror_imitation.posture.codec import IdentityCodec, PostureCodec
from mirror_imitation.sim.pybullet_icub import PyBulletICub


def _stream(body: PyBulletICub, codec: PostureCodec, seed: int, step: float, path: str = "joint", **kw: object):
    chooser = GoalChooser(codec, np.random.default_rng(seed), **kw)  # type: ignore[arg-type]
    return babble(body, BabblingPolicy(chooser, step, path))


def _repertoire(n: int = 50, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    postures = np.tile(REST_POSTURE, (n, 1))
    postures[:, [0, 1, 3, 5, 6, 8]] += rng.uniform(0, 30, (n, 6))
    return as_postures(postures)


def test_latent_goals_match_the_seed_and_the_codec_dimension() -> None:
    for codec in (PostureCodec.default(), IdentityCodec()):
        a = GoalChooser(codec, np.random.default_rng(3))
        b = GoalChooser(codec, np.random.default_rng(3))
        goals = [a.next(REST_POSTURE) for _ in range(5)]
        again = [b.next(REST_POSTURE) for _ in range(5)]
        for g, h in zip(goals, again, strict=True):
            assert g.latent.shape == (codec.latent_dim,)
            np.testing.assert_array_equal(g.posture, h.posture)
            np.testing.assert_array_equal(g.posture, codec.decode(g.latent))


def test_first_latents_come_before_the_drawn_goals(codec: PostureCodec) -> None:
    first = np.array([[0.5, -0.5], [-0.2, 0.1]])
    chooser = GoalChooser(codec, np.random.default_rng(0), first=first)
    np.testing.assert_array_equal(chooser.next(REST_POSTURE).latent, first[0])
    np.testing.assert_array_equal(chooser.next(REST_POSTURE).latent, first[1])
    drawn = chooser.next(REST_POSTURE).latent
    np.testing.assert_array_equal(drawn, np.random.default_rng(0).uniform(-1, 1, 2))


def test_repertoire_and_cover_goals_are_repertoire_postures_for_an_identity_model() -> None:
    codec, repertoire = IdentityCodec(), _repertoire()
    for kind in ("postures", "cover"):
        chooser = GoalChooser(codec, np.random.default_rng(1), kind=kind, repertoire=repertoire, cover=4)
        postures = chooser.postures(REST_POSTURE, 6)
        assert postures.shape == (6, 10)
        assert all(any(np.array_equal(p, r) for r in repertoire) for p in postures)


def test_cover_goals_spread_over_the_repertoire(codec: PostureCodec) -> None:
    rng = np.random.default_rng(4)
    repertoire = np.tile(REST_POSTURE, (200, 1))
    repertoire[:, :4] += rng.uniform(0, 20, (200, 4))  # many postures near rest ...
    repertoire[:5, :4] = [[-90.0, 150.0, 70.0, 100.0]] * 5  # ... and a few far away
    chooser = GoalChooser(codec, np.random.default_rng(0), kind="cover", repertoire=repertoire, cover=32)
    assert any(np.array_equal(p, repertoire[0]) for p in chooser.postures(REST_POSTURE, 10))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "nowhere"}, "goal kind must be one of latent, postures, cover"),
        ({"kind": "postures"}, "postures goals need a repertoire"),
        ({"kind": "cover", "repertoire": np.zeros((3, 10)), "cover": 1}, "at least 2 candidates"),
        ({"latent_range": float("nan")}, "latent_range must be a positive"),
    ],
)
def test_bad_choosers_say_what_to_give(codec: PostureCodec, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GoalChooser(codec, np.random.default_rng(0), **kwargs)


def test_a_policy_refuses_an_unknown_path_or_a_bad_step(codec: PostureCodec) -> None:
    chooser = GoalChooser(codec, np.random.default_rng(0))
    with pytest.raises(ValueError, match="path must be one of joint, latent"):
        BabblingPolicy(chooser, 3.0, "spiral")
    with pytest.raises(ValueError, match="step_deg"):
        BabblingPolicy(chooser, 0.0)


def test_latent_path_moves_along_the_manifold_in_small_steps(codec: PostureCodec) -> None:
    start, goal = np.array([-0.9, -0.9]), np.array([0.9, 0.8])
    path = latent_path(codec, start, goal, step_deg=3.0)
    np.testing.assert_array_equal(path[-1], as_postures(codec.decode(goal))[0])
    steps = np.abs(np.diff(np.vstack([as_postures(codec.decode(start)), path]), axis=0)).max(axis=1)
    assert steps[:-1].min() >= 3.0 and steps.max() < 6.0
    on_manifold = codec.project(path)
    assert np.abs(on_manifold - path).mean() < 2.0  # measured 0.97 degrees: G(H(G(z))) ~ G(z)


def test_babbling_goals_stay_in_the_latent_range(codec: PostureCodec) -> None:
    with PyBulletICub() as robot:
        stream = _stream(robot, codec, 0, 5.0, path="latent", latent_range=0.3)
        postures = np.stack([next(stream) for _ in range(80)])
    latents = codec.encode(postures[40:])
    assert np.abs(latents).max() < 0.6, "goals drawn in [-0.3, 0.3]^2 keep the path near the centre"


def test_babbling_never_stalls_when_goals_go_nowhere(codec: PostureCodec) -> None:
    with PyBulletICub() as robot:
        stream = _stream(robot, codec, 0, 5.0, latent_range=1e-300)
        postures = np.stack([next(stream) for _ in range(200)])
    assert len(postures) == 200 and np.abs(np.diff(postures[-50:], axis=0)).max() == 0.0


def test_babbling_towards_given_goal_postures_reaches_them(codec: PostureCodec) -> None:
    goals = np.array([[-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0]])
    with PyBulletICub() as body:
        stream = _stream(body, codec, 0, 10.0, kind="postures", repertoire=goals)
        postures = [next(stream) for _ in range(30)]
    assert any(np.array_equal(p, goals[0]) for p in postures)


def test_cover_babbling_depends_only_on_the_seed() -> None:
    codec, repertoire = IdentityCodec(), _repertoire(100, seed=2)

    def visited(seed: int) -> list[np.ndarray]:
        with PyBulletICub() as body:
            stream = _stream(body, codec, seed, 40.0, kind="cover", repertoire=repertoire, cover=8)
            return [next(stream) for _ in range(40)]

    assert all(np.array_equal(a, b) for a, b in zip(visited(0), visited(0), strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(visited(0), visited(1), strict=True))


def _policy(codec: PostureCodec, seed: int = 0) -> BabblingPolicy:
    return BabblingPolicy(GoalChooser(codec, np.random.default_rng(seed)), 6.0)


def test_frame_goals_replay_the_goal_each_frame_heads_for(codec: PostureCodec) -> None:
    with PyBulletICub() as body:
        pairs = babble_with_goals(body, _policy(codec))
        stream = [next(pairs) for _ in range(41)]
        postures = np.stack([p for p, _ in stream[:40]])
        body.set_posture(REST_POSTURE)
        goals = frame_goals(body, _policy(codec), postures)
        assert np.array_equal(body.posture, REST_POSTURE)  # put back where it was
        flipped = np.stack([postures, mirror_posture(postures)], axis=1).reshape(-1, 10)[:79]
        flip_goals = frame_goals(body, _policy(codec), flipped, flip=True)
        shuffled = postures.copy()
        shuffled[[3, 4]] = shuffled[[4, 3]]
        assert frame_goals(body, _policy(codec), shuffled) is None  # not the policy's stream
    assert stream[0][1] is None and goals is not None and goals.shape == (40, 10)
    assert np.allclose(goals, as_postures([np.ravel(g.posture) for _, g in stream[1:]]))
    assert flip_goals is not None and np.array_equal(flip_goals[0::2], goals)
    assert np.array_equal(flip_goals[1::2], mirror_posture(goals)[:39])
