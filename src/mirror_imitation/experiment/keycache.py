"""The key cache: phase-1 frames and the twin's keys, by content, shared by ``run`` and studies.

A phase-1 key is a pure function of (posture, scene, camera, encoder,
pooling), and the babbling stream is a pure function of (seed, step, path,
latent range, mirror, present-test, VAE, body). So the first N frames of a
stream, as (posture, value, key), serve every run and study cell that shares
those settings, whatever its t, d, eps, rule or calibration. Likewise the
twin's keys for the test sets serve every config that shares (test set, twin
appearance and view, encoder, pooling, VAE, body).

Each recording is named by the hash of everything that determines it
(:func:`~mirror_imitation.experiment.config.identity.stream_spec`,
:func:`~mirror_imitation.experiment.config.identity.twin_spec`) and written atomically as one
``.npz`` under ``<cache>/recordings/``. A recording is read only when it is
whole and its own (:mod:`.recordfiles`: its digest, headers and spec); one
whose arrays have the wrong shapes, or postures or values that are not
finite, is named in a warning and recorded again. Keys are kept as the
encoder gave them, finite or not, so a replay meets the same bad keys as the
run that recorded them (:mod:`.badkeys`).
A phase-1 stream is open-ended (frames until the memory holds t pairs), so a
recording holds the first N frames and is extended when a run needs more
(see :class:`StreamFrames`).
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import closing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import N_DOF
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import stream_file, stream_spec, twin_file, twin_spec
from mirror_imitation.experiment.frames import Frame
from mirror_imitation.experiment.recordfiles import finite, read_recording, rejected, write_recording

log = logging.getLogger(__name__)


def recordings_dir() -> Path:
    """The folder of the recordings inside the package's cache."""
    return fileio.cache_dir() / "recordings"


def _spec_text(spec: dict[str, Any]) -> str:
    return json.dumps(spec, sort_keys=True)


@dataclass(frozen=True)
class StreamRecording:
    """The first frames of one babbling stream: postures (N, 10), values (N, k), keys (N, n), the
    ``encoder`` name that made the keys and, behind a focus, each frame's keep fraction (N,)."""

    postures: np.ndarray
    values: np.ndarray
    keys: np.ndarray
    encoder: str
    keep: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.postures)

    def frame(self, i: int) -> Frame:
        """Recorded frame ``i``."""
        keep = None if self.keep is None else float(self.keep[i])
        return Frame(i, self.postures[i], self.values[i], self.keys[i], keep)

    def frames(self) -> list[Frame]:
        """The recorded frames, in order, as :class:`Frame` objects for the phase-1 step."""
        return [self.frame(i) for i in range(len(self))]

    def head(self, n: int) -> StreamRecording:
        """The first ``n`` frames."""
        keep = None if self.keep is None else self.keep[:n]
        return StreamRecording(self.postures[:n], self.values[:n], self.keys[:n], self.encoder, keep)


@dataclass(frozen=True)
class TwinRecording:
    """The twin's keys for each test set, by set key (showcase first), and behind a focus each
    image's keep fraction."""

    keys: dict[str, np.ndarray]
    keep: dict[str, np.ndarray] | None = None
    alignment: dict[str, float] | None = None
    """How ``align`` aligned the twin's stream (see :meth:`~mirror_imitation.perception.fitted.FittedFocus.alignment`)."""


def stream_path(config: ExperimentConfig) -> Path:
    """Where the stream recording of a config lives."""
    return recordings_dir() / stream_file(config)


def twin_path(config: ExperimentConfig) -> Path:
    """Where the twin recording of a config lives."""
    return recordings_dir() / twin_file(config)


def _stream_problem(data: Mapping[str, np.ndarray], key_dim: int | None, encoder: str | None) -> str | None:
    """What makes a loaded stream file unusable (said after "the recording PATH"), or ``None``."""
    missing = [k for k in ("postures", "values", "keys", "encoder") if k not in data]
    if missing:
        return f"lacks {', '.join(missing)}"
    postures, values, keys = data["postures"], data["values"], data["keys"]
    if postures.ndim != 2 or postures.shape[1] != N_DOF:
        return f"holds postures of shape {postures.shape}, not (N, {N_DOF})"
    n = len(postures)
    for name, array in (("values", values), ("keys", keys)):
        if array.ndim != 2 or len(array) != n:
            return f"holds {name} of shape {array.shape} for {n} postures"
    if key_dim is not None and keys.shape[1] != key_dim:
        return f"holds keys of width {keys.shape[1]}, but its encoder makes keys of width {key_dim}"
    if encoder is not None and str(data["encoder"]) != encoder:
        return f"was made by encoder {str(data['encoder'])!r}, not {encoder!r}"
    if not finite(postures, values):
        return "is damaged (it holds postures or values that are not finite)"
    if keys.dtype.kind != "f":
        return f"holds keys of type {keys.dtype}, not floating-point numbers"
    return None


def load_stream(
    config: ExperimentConfig, at_least: int = 0, key_dim: int | None = None, *, encoder: str | None = None
) -> StreamRecording | None:
    """The cached stream recording of a config if it is sound (keys ``key_dim`` wide and made by
    ``encoder``, when given) and holds at least ``at_least`` frames."""
    path = stream_path(config)
    data = read_recording(path, _spec_text(stream_spec(config)))
    if data is None:
        return None
    problem = _stream_problem(data, key_dim, encoder)
    if problem is not None:
        rejected(path, problem)
        return None
    if len(data["postures"]) < at_least:
        return None
    return StreamRecording(data["postures"], data["values"], data["keys"], str(data["encoder"]), data.get("keep"))


def write_stream(config: ExperimentConfig, recording: StreamRecording) -> None:
    """Write a config's stream recording (atomically, replacing a shorter one)."""
    write_recording(
        stream_path(config),
        postures=recording.postures,
        values=recording.values,
        keys=recording.keys,
        encoder=np.array(recording.encoder),
        spec=np.array(_spec_text(stream_spec(config))),
        **({} if recording.keep is None else {"keep": recording.keep}),
    )


def _twin_problem(keys: Mapping[str, np.ndarray], shown: Mapping[str, int] | None, key_dim: int | None) -> str | None:
    """What makes a loaded twin file unusable for test sets of ``shown`` postures each (by set key), or ``None``."""
    if not keys:
        return "holds no keys"
    for name, array in keys.items():
        if array.ndim != 2:
            return f"holds keys/{name} of shape {array.shape}, not (N, width)"
        if key_dim is not None and array.shape[1] != key_dim:
            return f"holds keys/{name} of width {array.shape[1]}, but its encoder makes keys of width {key_dim}"
        if array.dtype.kind != "f":
            return f"holds keys/{name} of type {array.dtype}, not floating-point numbers"
    widths = {array.shape[1] for array in keys.values()}
    if len(widths) > 1:
        return f"holds keys of several widths {sorted(widths)}"
    for name, n in (shown or {}).items():
        if name not in keys:
            return f"lacks the keys of the test set {name!r}"
        if len(keys[name]) != n:
            return f"holds {len(keys[name])} keys for the test set {name!r} of {n} postures"
    return None


def load_twin(
    config: ExperimentConfig, shown: Mapping[str, int] | None = None, key_dim: int | None = None
) -> TwinRecording | None:
    """The cached twin keys of a config's test sets, if recorded and sound (and, when given, for test
    sets of ``shown`` postures each, by set key, with keys ``key_dim`` wide)."""
    path = twin_path(config)
    data = read_recording(path, _spec_text(twin_spec(config)))
    if data is None:
        return None
    keys = {k.removeprefix("keys/"): v for k, v in data.items() if k.startswith("keys/")}
    problem = _twin_problem(keys, shown, key_dim)
    if problem is not None:
        rejected(path, problem)
        return None
    keep = {k.removeprefix("keep/"): v for k, v in data.items() if k.startswith("keep/")}
    alignment = json.loads(str(data["alignment"])) if "alignment" in data else None
    return TwinRecording(keys, keep or None, alignment)


def write_twin(config: ExperimentConfig, recording: TwinRecording) -> None:
    """Write a config's twin recording (atomically)."""
    arrays = {f"keys/{k}": v for k, v in recording.keys.items()}
    arrays |= {f"keep/{k}": v for k, v in (recording.keep or {}).items()}
    if recording.alignment is not None:
        arrays["alignment"] = np.array(json.dumps(recording.alignment, sort_keys=True))
    write_recording(twin_path(config), spec=np.array(_spec_text(twin_spec(config))), **arrays)


def cache_usable() -> bool:
    """Whether recordings can be written into the cache; if not, one warning says the run goes without it.

    Checked by writing a probe file (permission bits say little to root, and
    nothing about a read-only file system).
    """
    folder = recordings_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fileio.remove_stale_temps(folder)  # what a writer killed mid-write left
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe."):
            pass
    except OSError as err:
        log.warning(
            "the key cache %s cannot be written (%s); this run goes without it: every frame is rendered and encoded",
            folder,
            err.strerror or err,
        )
        return False
    return True


def cache_report() -> dict[str, float]:
    """How many recordings the cache holds and their size in MB."""
    files = list(recordings_dir().glob("*.npz")) if recordings_dir().is_dir() else []
    return {"recordings": len(files), "megabytes": round(sum(f.stat().st_size for f in files) / 1e6, 2)}


Observer = Callable[[Iterator[np.ndarray], int], Iterator[Frame]]
"""``observe(postures, limit)``: the frames of rendering and encoding up to ``limit`` postures of a stream."""


class StreamFrames:
    """A config's phase-1 frames: the recorded ones first, then new ones; :meth:`save` extends the recording.

    The babbling stream is walked through the recorded part without
    rendering (it moves the body and is checked against the recorded
    postures: a recording that does not match its stream is named and made
    again), so it continues from where the recording ends, exactly as an
    uncached run's would.
    """

    def __init__(self, config: ExperimentConfig, key_dim: int, encoder: str) -> None:
        self.config = config
        self.encoder = encoder
        self.recorded = load_stream(config, 0, key_dim, encoder=encoder)
        self.new: list[Frame] = []
        self.reused = 0

    def frames(self, start: Callable[[], Iterator[np.ndarray]], observe: Observer, limit: int) -> Iterator[Frame]:
        """Up to ``limit`` frames; ``start()`` begins the babbling stream (from the body's first posture)."""
        stream, used = start(), 0
        if self.recorded is not None:
            used = min(len(self.recorded), limit)
            differs = self._first_difference(stream, used)
            if differs is not None:
                rejected(
                    stream_path(self.config),
                    f"does not match its babbling stream from frame {differs} on (made by another version?)",
                )
                self.recorded, used = None, 0
                stream = start()
        self.reused = used
        for i in range(used):
            yield self.recorded.frame(i)  # type: ignore[union-attr]
        if used == limit:
            return
        with closing(observe(stream, limit - used)) as fresh:
            for frame in fresh:
                frame = replace(frame, index=frame.index + used)
                self.new.append(frame)
                yield frame

    def _first_difference(self, stream: Iterator[np.ndarray], n: int) -> int | None:
        """Walk ``stream`` through the first ``n`` recorded frames; the first frame whose posture differs, if any."""
        step = 2 if self.config.phase1.flip else 1
        postures = self.recorded.postures  # type: ignore[union-attr]
        for i in range(0, n, step):
            if not np.array_equal(next(stream, None), postures[i]):
                return i
        return None

    def recording(self) -> StreamRecording | None:
        """The recorded frames with the new ones after them (whole flip pairs only), or ``None`` if nothing new."""
        if not self.new:
            return None
        new = self.new[: len(self.new) - len(self.new) % 2] if self.config.phase1.flip else self.new
        if not new:
            return None
        arrays = [np.stack([getattr(f, name) for f in new]) for name in ("posture", "value", "key")]
        keep = None if new[0].keep is None else np.array([f.keep for f in new])
        if self.recorded is not None:
            old = (self.recorded.postures, self.recorded.values, self.recorded.keys)
            arrays = [np.concatenate([a, b]) for a, b in zip(old, arrays, strict=True)]
            if keep is not None and self.recorded.keep is not None:
                keep = np.concatenate([self.recorded.keep, keep])
        return StreamRecording(*arrays, self.encoder, keep)

    def save(self) -> StreamRecording | None:
        """Write the extended recording if there are new frames; the recording written, if any."""
        rec = self.recording()
        if rec is not None:
            write_stream(self.config, rec)
        return rec
