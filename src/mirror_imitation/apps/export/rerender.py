"""The frames of a run rendered again from its saved postures and config, and checked against the run.

An image is a pure function of (body backend, appearance, camera, scene,
posture) (see :mod:`mirror_imitation.sim.painter`), so the mirror frames of
phase 1 and the twin's images of phase 2 come back bit for bit from the
postures a run saved. The learner and the twin are built by the functions
the run built them with (:func:`~mirror_imitation.experiment.parts.learner_body`,
:func:`~mirror_imitation.experiment.parts.twin_body`: the twin of
``body.twin_backend``, its colour, background, view offset and ``phase2.scene``). With ``flip`` every odd frame
is the left-right flip of the frame before it.

:func:`check_frames` proves it for the run at hand before an export writes
anything: the first kept mirror frame, encoded again, must give the key the
memory stored, and the twin's first image must give the answer the memory gave
(when the run had no focus and no self-calibration, which change the keys).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from mirror_imitation.apps.export.runread import RunRecord
from mirror_imitation.experiment.badkeys import finite_answers
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.parts import learner_body, twin_body
from mirror_imitation.perception.focus import parse_focus
from mirror_imitation.sim import Body
from mirror_imitation.sim.scene import Scene, parse_scene


def check_scene_files(config: ExperimentConfig) -> None:
    """Refuse a run whose scene can no longer be rendered: an image-file background that is gone (named)."""
    p1, p2 = config.phase1, config.phase2
    for where, scene in (("phase 1", parse_scene(p1.scene)), ("phase 2", parse_scene(p2.scene))):
        try:
            scene.check_files()
        except (OSError, ValueError) as err:
            raise FileNotFoundError(f"cannot render the run's {where} frames again: {err}") from None
    try:
        Scene(background=p2.background).check_files()
    except (OSError, ValueError) as err:
        raise FileNotFoundError(f"cannot render the twin's images again: {err}") from None


@contextmanager
def opened(body: Body) -> Iterator[Body]:
    """``body``, closed when done."""
    try:
        yield body
    finally:
        body.close()


def render(body: Body, postures: np.ndarray) -> Iterator[np.ndarray]:
    """``body``'s image in each posture, one at a time."""
    for posture in postures:
        body.set_posture(posture)
        yield body.render()


def mirror_frames(body: Body, postures: np.ndarray, flip: bool) -> Iterator[np.ndarray]:
    """Phase 1's frames: the learner's mirror image of each frame's posture (with ``flip``, odd frames flipped)."""
    if not flip:
        yield from render(body, postures)
        return
    for i, image in enumerate(render(body, postures[0::2])):
        yield image
        if 2 * i + 1 < len(postures):
            yield np.ascontiguousarray(image[:, ::-1])


def check_frames(record: RunRecord) -> list[str]:
    """Check that re-rendered frames give what the run computed; what was checked (empty: nothing could be).

    Raises:
        ValueError: a frame renders differently now (another simulator, scene or model).
    """
    config = record.config
    if parse_focus(config.perception.focus).name != "none":
        return []
    from mirror_imitation.experiment.parts import build_encoder

    if config.uses_selfmodel:
        from mirror_imitation.apps.run.selfmodel import run_encoder

        encoder = run_encoder(record.folder, config)  # the run's copy of its self-model, else the cache's
        if encoder is None:
            return []
    else:
        encoder = build_encoder(config)
    done = []
    kept = np.flatnonzero(record.kept)
    if config.phase1.flip:
        kept = kept[kept % 2 == 0]  # a flipped frame is keyed by the flipped encoder
    if len(kept):
        frame = int(kept[0])
        with opened(learner_body(config)) as learner:
            image = next(render(learner, record.postures[frame : frame + 1]))
        slot = int(record.kept[:frame].sum())
        if not np.array_equal(encoder.encode(image[None])[0], record.memory.keys[slot]):
            raise ValueError(
                f"phase-1 frame {frame} of {record.folder} renders differently now: its key is not the one the run "
                "stored (another simulator version or scene?); the export would not show what the robot saw"
            )
        done.append(f"phase-1 frame {frame} encodes to its stored key")
    if config.memory.calibrate == "none" and config.selfmodel.answer == "memory":
        shown = record.sets[0]
        with opened(twin_body(config)) as twin:
            image = next(render(twin, shown.shown[:1]))
        answer, _ = finite_answers(record.memory, encoder.encode(image[None]))  # as phase 2 answered it
        if not np.allclose(answer[0], shown.answers[0], rtol=0, atol=1e-6):
            raise ValueError(
                f"the twin's first {shown.key} image of {record.folder} renders differently now: the memory's "
                "answer to it is not the one the run recorded (another simulator version or scene?)"
            )
        done.append(f"the twin's first {shown.key} image gives the recorded answer")
    return done
