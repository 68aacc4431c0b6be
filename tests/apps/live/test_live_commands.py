"""The page's commands, read and checked: clamped joints, unknown or malformed commands, size."""

import json

import numpy as np
import pytest

from mirror_imitation.apps.live.commands import MAX_BODY_BYTES, CommandError, parse_command, random_posture
from mirror_imitation.core.joints import JOINT_NAMES, MOVING_DOF, PAPER_RANGES_DEG, REST_POSTURE

SHOWCASE = np.tile(REST_POSTURE, (8, 1))


def _parse(obj, raw: bytes | None = None):
    body = raw if raw is not None else json.dumps(obj).encode()
    return parse_command(body, base=REST_POSTURE, showcase=SHOWCASE, rng=np.random.default_rng(0))


def test_joints_start_from_the_twin_and_out_of_range_values_are_clamped_and_named() -> None:
    command = _parse({"cmd": "joints", "degrees": {"r_elbow": 500, "l_shoulder_roll": 20}})
    i, j = JOINT_NAMES.index("r_elbow"), JOINT_NAMES.index("l_shoulder_roll")
    assert command.posture[i] == PAPER_RANGES_DEG[i, 1] and command.posture[j] == 20
    others = [k for k in range(10) if k not in (i, j)]
    assert np.array_equal(command.posture[others], REST_POSTURE[others])
    answer = command.answer()
    assert answer["clamped"] == ["r_elbow"] and answer["degrees"]["r_elbow"] == pytest.approx(105.8)


def test_random_postures_stay_in_the_papers_ranges_with_still_wrists() -> None:
    rng = np.random.default_rng(1)
    postures = np.stack([random_posture(rng) for _ in range(200)])
    lo, hi = PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1]
    assert np.all(postures >= lo) and np.all(postures <= hi)
    assert np.all(postures[:, [4, 9]] == 0) and postures[:, MOVING_DOF].std(axis=0).min() > 5


@pytest.mark.parametrize(
    ("obj", "raw", "status", "words"),
    [
        ({"cmd": "dance"}, None, 400, "unknown command 'dance'"),
        (None, b"{not json", 400, "JSON object"),
        ([1, 2], None, 400, '"cmd" string'),
        ({"cmd": "joints", "degrees": {"knee": 3}}, None, 400, "unknown joint 'knee'"),
        ({"cmd": "joints", "degrees": {"r_elbow": "high"}}, None, 400, "finite number"),
        ({"cmd": "joints", "degrees": {"r_elbow": float("nan")}}, None, 400, "finite number"),
        (None, b'{"cmd": "joints", "degrees": {"r_elbow": 1' + b"0" * 400 + b"}}", 400, "finite number"),
        ({"cmd": "showcase", "index": 8}, None, 400, "0..7"),
        ({"cmd": "scene"}, None, 400, "at least one of"),
        ({"cmd": "scene", "camera_offset": [0, 0]}, None, 400, "3 numbers"),
        (None, b"[" * (MAX_BODY_BYTES + 1), 413, "at most"),
        (None, b"[" * 4000, 400, "JSON object"),
    ],
)
def test_bad_commands_are_refused_with_a_status_and_one_line(obj, raw, status, words) -> None:
    with pytest.raises(CommandError, match=words) as err:
        _parse(obj, raw)
    assert err.value.status == status and "\n" not in str(err.value)


def test_a_scene_offset_is_clamped() -> None:
    command = _parse({"cmd": "scene", "color": "blue", "camera_offset": [0, 0.5, -0.01]})
    assert command.scene == {"phase2.color": "blue", "phase2.camera_offset": (0.0, 0.2, -0.01)}
    assert command.clamped == ("camera_offset.y",)


class BrokenLook:
    """A twin look whose rebuild fails (a renderer that cannot start)."""

    def check(self, changes) -> None:
        return None

    def change(self, changes) -> None:
        raise RuntimeError("the render process did not start")


def test_a_look_the_renderer_cannot_build_is_reported_and_the_run_goes_on() -> None:
    from mirror_imitation.apps.live.topics import USER_TWIN
    from mirror_imitation.apps.live.user import UserAgent

    user = UserAgent(BrokenLook(), period=0.05)
    user.submit(_parse({"cmd": "scene", "color": "blue"}))
    out = user.step(None, 0.0, None)
    assert "render process did not start" in out[USER_TWIN]["error"] and out[USER_TWIN]["scene"] == {}
    assert user.step(None, 0.1, None) is None  # nothing queued: nothing written


class CountingLook:
    """A twin look that counts its rebuilds."""

    def __init__(self) -> None:
        self.changes: list[dict] = []

    def check(self, changes) -> None:
        return None

    def change(self, changes) -> None:
        self.changes.append(dict(changes))


def test_a_flood_of_scene_commands_rebuilds_the_twin_once_and_the_latest_scene_wins() -> None:
    from mirror_imitation.apps.live.topics import TWIN, USER_TWIN
    from mirror_imitation.apps.live.user import UserAgent

    look = CountingLook()
    user = UserAgent(look, period=0.05)
    colors = ["blue", "green", "red"] * 33 + ["yellow"]
    for i, color in enumerate(colors):
        user.submit(_parse({"cmd": "scene", "color": color}))
        if i == 50:
            user.submit(_parse({"cmd": "scene", "background": "brick"}))
    user.submit(_parse({"cmd": "joints", "degrees": {"r_elbow": 40}}))
    user.submit(_parse({"cmd": "release"}))
    out = user.step(None, 0.0, None)
    assert look.changes == [{"phase2.color": "yellow", "phase2.background": "brick"}]
    assert out[USER_TWIN]["applied"] == len(colors) + 3 and out[USER_TWIN]["held"] is False
    assert TWIN.goal not in out  # the release came last
    user.submit(_parse({"cmd": "release"}))
    user.submit(_parse({"cmd": "joints", "degrees": {"r_elbow": 40}}))
    out = user.step(None, 0.1, None)
    assert out[USER_TWIN]["held"] is True and TWIN.goal in out and len(look.changes) == 1
