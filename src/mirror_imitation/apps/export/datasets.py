"""The two LeRobot datasets of a run: the babbling at the mirror, and the trials with the twin.

The phases see different things and record different things, and a LeRobot
dataset has one set of features for all its frames, so a run is exported as
two datasets side by side (``OUT/mirror`` and ``OUT/twin``).

``mirror`` (phase 1) is **one episode per run**: the babbling is one
continuous movement with no reset between goals (each movement starts where
the last one ended), and a movement can be a single frame long, which LeRobot
cannot use as an episode. Each frame has:

- ``observation.images.mirror``: what the robot saw in the mirror (video);
- ``observation.state``: its 10 joints (named as in the URDF, degrees);
- ``action``: the babbling goal it is heading for (10 joints, degrees);
  ``goal_index`` numbers the movements, so a user can cut them apart;
- ``posture_value``: the posture model's value H(posture) of the frame;
- ``kept``: whether the pair (key, value) was stored in the memory;
- ``flipped`` (runs with ``flip`` only): the frame is the flipped view of the one before.

``twin`` (phase 2) is **one episode per test set** (``showcase``, then the
held-out or the user's postures): a trial is one image, and a one-frame
episode is refused by LeRobot. Each frame is one trial:

- ``observation.images.twin``: the twin as the imitator saw it (video);
- ``observation.twin_state``: the twin's joints (degrees);
- ``action``: the imitator's answer, the posture it took, G(A(F(image)));
- ``target``: the posture it should have taken (the mirror image of the twin's);
- ``answer_value``: the memory's answer A(F(image)) in the posture model's space;
- ``error.nmae_percent``, ``error.mae_deg``, ``error.hand_mm`` (right, left):
  the trial's error against ``target`` (NMAE, mean absolute joint error, hand position error).
"""

from __future__ import annotations

import numpy as np

from mirror_imitation.apps.export.lerobot import Episode, Feature
from mirror_imitation.apps.export.rerender import mirror_frames, render
from mirror_imitation.apps.export.runread import RunRecord
from mirror_imitation.core.joints import JOINT_NAMES, nmae_per_posture
from mirror_imitation.experiment.errors import HANDS, hand_errors_mm, joint_errors_deg
from mirror_imitation.sim import Body

MIRROR_TASK = "babble in front of a mirror and associate what is seen with the posture felt"
TWIN_TASK = "imitate the twin robot facing you, as a mirror image"
ROBOT_TYPE = "icub"


def _vector(key: str, names: list[str] | tuple[str, ...]) -> Feature:
    return Feature(key, "float32", (len(names),), list(names))


def _scalar(key: str, dtype: str = "float32") -> Feature:
    return Feature(key, dtype, (1,))


def _value_names(dim: int, prefix: str) -> list[str]:
    return [f"{prefix}_{i}" for i in range(dim)]


def _movements(goals: np.ndarray) -> np.ndarray:
    """The movement number of each frame: it grows by one wherever the goal changes."""
    change = np.any(goals[1:] != goals[:-1], axis=1)
    return np.concatenate([[0], np.cumsum(change)]).astype(np.int64)


def mirror_dataset(record: RunRecord, learner: Body, size: int) -> tuple[list[Feature], list[Episode]]:
    """The features and the one episode of phase 1 (frames rendered lazily by ``learner``)."""
    flip = record.config.phase1.flip
    dim = record.values.shape[1]
    features = [
        Feature("observation.images.mirror", "video", (size, size, 3), ["height", "width", "channels"]),
        _vector("observation.state", JOINT_NAMES),
        _vector("action", JOINT_NAMES),
        _vector("posture_value", _value_names(dim, "value")),
        _scalar("kept", "bool"),
        _scalar("goal_index", "int64"),
    ]
    columns = {
        "observation.state": record.postures,
        "action": record.goals,
        "posture_value": record.values,
        "kept": record.kept.astype(bool),
        "goal_index": _movements(record.goals),
    }
    if flip:
        features.append(_scalar("flipped", "bool"))
        columns["flipped"] = np.arange(len(record.kept)) % 2 == 1
    videos = {"observation.images.mirror": mirror_frames(learner, record.postures, flip)}
    return features, [Episode(MIRROR_TASK, columns, videos)]


def twin_dataset(record: RunRecord, twin: Body, size: int) -> tuple[list[Feature], list[Episode]]:
    """The features and the episodes (one per test set) of phase 2 (images rendered lazily by ``twin``)."""
    dim = record.sets[0].answers.shape[1]
    features = [
        Feature("observation.images.twin", "video", (size, size, 3), ["height", "width", "channels"]),
        _vector("observation.twin_state", JOINT_NAMES),
        _vector("action", JOINT_NAMES),
        _vector("target", JOINT_NAMES),
        _vector("answer_value", _value_names(dim, "value")),
        _scalar("error.nmae_percent"),
        _scalar("error.mae_deg"),
        _vector("error.hand_mm", HANDS),
    ]
    episodes = []
    for s in record.sets:
        columns = {
            "observation.twin_state": s.shown,
            "action": s.taken,
            "target": s.target,
            "answer_value": np.nan_to_num(s.answers),
            "error.nmae_percent": nmae_per_posture(s.taken, s.target),
            "error.mae_deg": joint_errors_deg(s.taken, s.target).mean(axis=1),
            "error.hand_mm": hand_errors_mm(s.taken, s.target),
        }
        episodes.append(Episode(TWIN_TASK, columns, {"observation.images.twin": render(twin, s.shown)}))
    return features, episodes
