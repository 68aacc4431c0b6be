"""The eye knob (``--eye``): both phases' cameras shift sideways, and every recording it changes is named by it."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import (
    config_hash,
    selfimages_file,
    stream_file,
    twin_file,
)
from mirror_imitation.experiment.parts import learner_body, twin_body
from mirror_imitation.sim.camera import MAX_EYE_M


def _config(**overrides: object) -> ExperimentConfig:
    return ExperimentConfig.from_preset("imitate-self", body="mujoco-icub", **overrides)


def test_the_eye_shifts_the_mirror_view_to_its_side_and_the_twin_view_to_the_other() -> None:
    c = _config(eye=0.034, camera_offset=(0.0, 0.05, 0.01))
    learner, twin = learner_body(c), twin_body(c)
    try:
        assert learner.camera.offset == (0.0, 0.034, 0.0) and learner.camera.mirror
        assert twin.camera.offset == pytest.approx((0.0, 0.05 - 0.034, 0.01)) and not twin.camera.mirror
    finally:
        learner.close()
        twin.close()


def test_another_eye_sees_another_image() -> None:
    images = []
    for eye in (0.0, 0.034):
        body = learner_body(_config(eye=eye))
        try:
            images.append(body.render().astype(np.int16))
        finally:
            body.close()
    assert np.abs(images[0] - images[1]).mean() > 0.5


def test_the_eye_names_the_recordings_it_changes_and_no_others() -> None:
    centre, eye = _config(), _config(eye=-0.034)
    for name in (config_hash, stream_file, twin_file, selfimages_file):
        assert name(centre) != name(eye), name.__name__
    assert config_hash(_config(eye=0.0)) == config_hash(centre)  # at 0 the knob is left out: old names hold


@pytest.mark.parametrize("eye", [MAX_EYE_M + 0.01, float("nan"), "left", True])
def test_an_eye_out_of_reach_is_refused_in_one_line(eye: object) -> None:
    with pytest.raises(ValueError, match=r"body\.eye \(--eye\)"):
        _config(eye=eye)
