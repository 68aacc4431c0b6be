"""The Rerun log of a run (``run --rerun FILE.rrd``, ``live --rerun FILE.rrd``): a file for the Rerun viewer.

(Rerun calls such a file a recording; here "recording" is kept for the key cache's recordings, see
:mod:`mirror_imitation.experiment.keycache`.) The log holds, on the ``frame`` timeline (phase 1, one step per
mirror frame): ``mirror/image``, ``learner/joints/<joint>`` (degrees),
``memory/pairs`` and ``memory/kept`` (1 when the frame's pair was stored) and
``memory/value/<i>`` (the frame's posture feature); on the ``posture``
timeline (phase 2, one step per posture shown): ``twin/image``,
``twin/joints/<joint>``, ``imitator/image``, ``imitator/joints/<joint>``,
``imitator/answer/<i>`` (the memory's answer) and ``imitation/nmae`` (percent,
against the target); for a live run also, on the ``clock`` timeline
(seconds), ``clock/twin/<joint>``, ``clock/imitator/<joint>`` and
``clock/nmae``. Images are rendered again from the recorded postures (a
posture gives the same pixels in any process) and stored as JPEG. The
learner, the imitator and the twin are also 3-D bodies, the iCub's URDF
moved by their joints at every step, and a blueprint lays the viewer out
(:mod:`~mirror_imitation.apps.run.rerun_bodies`).

rerun-sdk is an optional extra (``viz``); :func:`check_rerun_log` says how to
install it, and refuses a path that cannot be written or already exists, before a
run starts. The file is written beside its destination and renamed into place
when whole; a recording that cannot be written (a full disk) is one warning,
and the run's own results stand.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import JOINT_NAMES, nmae_per_posture
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.sim import Body

JPEG_QUALITY = 85

log = logging.getLogger(__name__)


def check_rerun_log(path: str | os.PathLike[str]) -> Path:
    """The recording's path, once rerun-sdk is installed and the path can be written (nothing is written).

    Raises:
        ModuleNotFoundError: rerun-sdk is missing (the message says how to install it).
        ValueError: a folder, a name without ``.rrd``, a missing folder or one this user cannot write.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise ValueError(f"the Rerun recording {p} is a folder; name a file such as {p / 'run.rrd'}")
    if p.suffix != ".rrd":
        raise ValueError(f"a Rerun recording is a .rrd file, got {p}")
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"the folder {folder} of the Rerun recording does not exist; create it or choose another file")
    try:
        fileio.probe_writable(p)
    except OSError as err:
        raise ValueError(
            f"cannot write the Rerun recording {p} ({err.strerror or err}); choose a file in a writable folder"
        ) from None
    if p.exists() or p.is_symlink():
        raise ValueError(
            f"the Rerun recording {p} already exists; remove it or choose another file (nothing is overwritten)"
        )
    if importlib.util.find_spec("rerun") is None:
        raise ModuleNotFoundError(
            "a Rerun recording needs rerun-sdk: install the viz extra, pip install -e '.[viz]' (or pip install rerun-sdk)"
        )
    return p


@dataclass(frozen=True)
class Shown:
    """Phase 2 of one test set: the postures the twin ``shown``, the ``target``, what the imitator ``taken``
    and the memory's ``answers``."""

    name: str
    shown: np.ndarray
    target: np.ndarray
    taken: np.ndarray
    answers: np.ndarray
    weights: np.ndarray | None = None
    """Why each answer: the memory's attention weights over its stored pairs (N, t), when known."""


FULL_BYTES = 1 << 20
"""Below this many free bytes a recording that could not be written is blamed on a full disk."""


@dataclass(frozen=True)
class Trace:
    """A live run's imitation over clock time ``t``: the twin's ``target`` and the ``imitator``'s posture."""

    t: np.ndarray
    target: np.ndarray
    imitator: np.ndarray


class _Log:
    """A recording stream saving to a file, with the helpers this module logs through."""

    def __init__(self, path: Path, application: str) -> None:
        os.environ.setdefault("RUST_LOG", "off")  # Rerun's own coloured log lines: its failures are reported once
        import rerun as rr

        self.rr = rr
        self.stream = rr.RecordingStream(application)
        self.stream.save(str(path))
        self.bodies: Any = None

    def time(self, timeline: str, step: int | None = None, seconds: float | None = None) -> None:
        if seconds is not None:
            self.stream.set_time(timeline, duration=float(seconds))
        else:
            self.stream.set_time(timeline, sequence=int(step or 0))

    def image(self, entity: str, pixels: np.ndarray) -> None:
        self.stream.log(entity, self.rr.Image(np.ascontiguousarray(pixels)).compress(jpeg_quality=JPEG_QUALITY))

    def scalar(self, entity: str, value: float) -> None:
        self.stream.log(entity, self.rr.Scalars(float(value)))

    def joints(self, entity: str, posture: np.ndarray) -> None:
        for name, angle in zip(JOINT_NAMES, np.asarray(posture, dtype=np.float64), strict=True):
            self.scalar(f"{entity}/{name}", angle)

    def bars(self, entity: str, values: np.ndarray) -> None:
        self.stream.log(entity, self.rr.BarChart(np.asarray(values, dtype=np.float64)))

    def vector(self, entity: str, values: Iterable[float]) -> None:
        for i, value in enumerate(values):
            self.scalar(f"{entity}/{i}", value)

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()


def _render(body: Body, posture: np.ndarray) -> np.ndarray:
    body.set_posture(posture)
    return body.render()


def write_rerun_log(
    path: str | os.PathLike[str],
    *,
    learner: Body,
    twin: Body | None,
    record: Phase1Record,
    shown: list[Shown],
    trace: Trace | None = None,
    application: str = "mirror-imitation",
) -> Path | None:
    """Write the run's Rerun recording to ``path`` (checked with :func:`check_rerun_log`); the path, or None
    (and one warning) if the disk would not take it.

    ``learner`` renders the mirror and the imitator, ``twin`` the twin (None: a video source, no twin image).
    """
    from mirror_imitation.apps.run.rerun_bodies import Bodies, blueprint

    dest = check_rerun_log(path)
    tmp = dest
    try:
        with fileio.atomic_path(dest, suffix=".rrd") as tmp:
            stream = _Log(tmp, application)
            try:
                stream.stream.send_blueprint(blueprint(twin is not None))
                robots = ("learner", "imitator") + (("twin",) if twin is not None else ())
                stream.bodies = Bodies(stream.stream, robots)
                _phase1(stream, learner, record)
                _phase2(stream, learner, twin, shown)
                if trace is not None:
                    _trace(stream, trace)
            finally:
                stream.close()
            if not tmp.is_file():
                raise OSError("the writer left no file")
    except (OSError, RuntimeError) as err:  # rerun's file writer stops with a RuntimeError on a full disk
        why = str(err).replace(str(tmp), str(dest))  # the file the user asked for, not its temporary twin
        if shutil.disk_usage(dest.parent).free < FULL_BYTES:
            why += f"; its disk is full: free some space on it, or choose another --rerun file than {dest}"
        log.warning("the Rerun recording %s could not be written (%s); the run's results are complete", dest, why)
        return None
    return dest


def _phase1(log: _Log, learner: Body, record: Phase1Record) -> None:
    pairs = 0
    for i, (posture, value, kept) in enumerate(zip(record.postures, record.values, record.kept, strict=True)):
        log.time("frame", step=i)
        pairs += int(kept)
        log.image("mirror/image", _render(learner, posture))
        log.joints("learner/joints", posture)
        log.bodies.pose("learner", posture)
        log.scalar("memory/pairs", pairs)
        log.scalar("memory/kept", int(kept))
        log.vector("memory/value", value)


def _phase2(log: _Log, learner: Body, twin: Body | None, shown: list[Shown]) -> None:
    step = 0
    for part in shown:
        errors = nmae_per_posture(part.taken, part.target[: len(part.taken)])
        for i, taken in enumerate(part.taken):
            log.time("posture", step=step)
            step += 1
            if twin is not None:
                log.image("twin/image", _render(twin, part.shown[i]))
                log.bodies.pose("twin", part.shown[i])
            log.joints("twin/joints", part.shown[i])
            log.image("imitator/image", _render(learner, taken))
            log.joints("imitator/joints", taken)
            log.bodies.pose("imitator", taken)
            log.vector("imitator/answer", np.nan_to_num(part.answers[i]))
            if part.weights is not None:
                log.bars("imitator/why/weights", part.weights[i])
                log.scalar("imitator/why/top_pair", float(np.argmax(part.weights[i])))
            log.scalar("imitation/nmae", errors[i])


def _trace(log: _Log, trace: Trace) -> None:
    errors = nmae_per_posture(trace.imitator, trace.target) if len(trace.t) else np.zeros(0)
    for t, target, imitator, error in zip(trace.t, trace.target, trace.imitator, errors, strict=True):
        log.time("clock", seconds=t)
        log.joints("clock/twin", target)
        log.joints("clock/imitator", imitator)
        log.scalar("clock/nmae", error)


def shown_of(sets: Any, imitations: dict[str, Any], memory: Any = None) -> list[Shown]:
    """The :class:`Shown` parts of a run from its test sets and imitations (by test-set key, showcase first);
    with the ``memory`` and the keys it was asked (``Imitation.queries``), each answer's why-weights too."""
    out = []
    for key, ts in sets.items():
        if key in imitations:
            imitation = imitations[key]
            n = len(imitation.taken)
            queries = getattr(imitation, "queries", None)
            weights = None if memory is None or queries is None or not len(queries) else memory.query(queries)[1]
            out.append(Shown(key, ts.shown[:n], ts.target[:n], imitation.taken, imitation.answers, weights))
    return out
