"""The typed result of a run: metrics per test set, per-posture errors, timings, provenance.

:meth:`RunResult.metrics` writes the keys of ``metrics.json`` (schema
version :data:`SCHEMA_VERSION`):

- for the main test set (``heldout`` or ``postures``): ``nmae_percent``,
  ``nmae_moving_percent`` (8 moving DoF), ``nmae_raw_percent`` (against the
  twin's actual babbling posture, held-out only) and
  ``nmae_mean_baseline_percent`` (always answering the mean stored value);
- the same for every other set with the set's key after ``nmae_``
  (``nmae_showcase_percent``, ...);
- ``errors_<key>_percent``: each posture's 10-DoF NMAE, rounded to 4 decimals;
- in physical units (:mod:`~mirror_imitation.experiment.errors`), for the main set:
  ``mae_deg`` and ``mae_moving_deg`` (the mean absolute joint error in degrees over
  the 10 DoF and the 8 moving ones), ``mae_joints_deg`` (each named joint's),
  ``hand_right_mm`` and ``hand_left_mm`` (each hand's mean position error in
  millimetres, by forward kinematics), and against the raw postures (held-out
  only) ``mae_raw_deg``, ``hand_right_raw_mm``, ``hand_left_raw_mm``; every other
  set has the same keys with its key after ``mae_`` / ``hand_<side>_``
  (``mae_showcase_deg``, ``hand_right_showcase_mm``, ...);
- ``n_postures`` (of the main set), ``pairs``, ``frames``, ``frame_cap_hit``,
  ``seconds_phase1``, ``seconds_phase2``, ``encoder``, ``key_dim``,
  ``package_version``, ``config_hash`` and ``schema_version``;
- ``d_calibrated``: the scale phase 2 used, when the robot calibrated it itself;
- ``twin_fit`` (only with a twin of another shape whose body fits the iCub's
  postures, ``--twin-body mujoco-humanoid``): the twin ``body``, the ``postures``
  it showed, the ``bound_deg``, how many fitted worse (``over_bound``) and the
  ``median_deg`` and ``max_deg`` fit error;
- ``provenance`` (written by ``run`` and ``live``): the versions of the software and the sha256
  of each model file the run read (see :mod:`~mirror_imitation.experiment.provenance`);
- ``focus`` (only with a focus other than ``none``): per stream, ``phase1`` (the
  frames phase 1 saw) and ``phase2`` (every image the twin showed), the
  ``frames`` focused, how many kept no pixel (``empty``) or every pixel
  (``full``: also every frame of a stream whose warm-up saw nothing move, which
  falls back to the unfocused image), and ``mean_keep``, the mean share of the
  pixels kept; behind ``align``, ``phase2.align``: the twin stream's shift
  ``dy``, ``dx`` (pixels), the ``peak`` correlation that found it, and
  ``unaligned`` (1: the peak was weaker than ``min_peak``, so no shift);
- ``key_quality``: how well the keys carry the pose, whatever the readout, on
  the main set: ``rank_correlation`` (key distances against posture distances
  over the stored pairs), ``nearest_key_nmae_percent`` and
  ``joint_oracle_nmae_percent`` (see :mod:`~mirror_imitation.experiment.keyquality`);
- ``bad_keys``: per stream, ``phase1`` (the frames phase 1 saw) and ``phase2``
  (every image the twin showed), the keys checked (``frames``), how many were
  ``non_finite`` (phase 1 did not store their pairs; phase 2 answered them with
  the mean stored posture), how many ``constant`` (every feature of a key, or of
  an arm's part, the same number), and ``all_identical`` (1: every finite key of
  the stream the same); a stream with a bad key is named in one warning (see
  :mod:`~mirror_imitation.experiment.badkeys`);
- ``postures_clamped`` (only with a ``--postures`` file): how many of its ``postures`` had angles
  outside the joints' ranges and how many ``angles``; the twin took them clamped into the ranges
  (:func:`~mirror_imitation.experiment.testsets.out_of_range`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from mirror_imitation import __version__
from mirror_imitation.core.joints import MOVING_DOF, as_postures, nmae_per_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.badkeys import bad_key_metrics
from mirror_imitation.experiment.errors import HANDS, PoseErrors, pose_errors
from mirror_imitation.experiment.keyquality import key_quality
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import BODIES

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
"""Version of the ``metrics.json`` keys (see the module docstring)."""


@dataclass(frozen=True)
class TestSetResult:
    """The imitation error on one test set, in percent NMAE (10 DoF unless said)."""

    key: str
    errors_percent: tuple[float, ...]
    nmae_percent: float
    nmae_moving_percent: float
    nmae_raw_percent: float | None
    mean_baseline_percent: float
    pose: PoseErrors | None = None
    pose_raw: PoseErrors | None = None

    def pose_metrics(self, sfx: str) -> dict[str, Any]:
        """The ``metrics.json`` keys in degrees and millimetres (``sfx``: ``""`` for the main set, else ``_<key>``)."""
        out: dict[str, Any] = {}
        if self.pose is not None:
            out[f"mae{sfx}_deg"] = self.pose.mae_deg
            out[f"mae{sfx}_moving_deg"] = self.pose.mae_moving_deg
            out[f"mae{sfx}_joints_deg"] = self.pose.joints()
            out.update({f"hand_{hand}{sfx}_mm": mm for hand, mm in zip(HANDS, self.pose.hand_mm, strict=True)})
        if self.pose_raw is not None:
            out[f"mae{sfx}_raw_deg"] = self.pose_raw.mae_deg
            out.update({f"hand_{hand}{sfx}_raw_mm": mm for hand, mm in zip(HANDS, self.pose_raw.hand_mm, strict=True)})
        return out


@dataclass(frozen=True)
class Timings:
    """Wall-clock seconds of the two phases."""

    phase1_s: float
    phase2_s: float


@dataclass(frozen=True)
class Provenance:
    """What made the numbers: the encoder's name and key dimension, the package, the config's hash."""

    encoder: str
    key_dim: int
    package_version: str
    config_hash: str


@dataclass(frozen=True)
class RunResult:
    """Everything a run measured."""

    main: str
    sets: dict[str, TestSetResult]
    pairs: int
    frames: int
    frame_cap_hit: bool
    timings: Timings
    provenance: Provenance
    calibrated_scale: float | None = None
    focus: dict[str, dict[str, float]] | None = None
    twin_fit: dict[str, Any] | None = None
    key_quality: dict[str, float] | None = None
    bad_keys: dict[str, dict[str, int]] | None = None
    """Per stream, how many keys were not finite or constant (:func:`~mirror_imitation.experiment.badkeys.bad_key_metrics`)."""
    postures_clamped: dict[str, int] | None = None
    """With a postures file, how many of its postures and angles were out of range (clamped)."""
    environment: dict[str, Any] | None = None
    """The run's software versions and model-file hashes (:func:`~mirror_imitation.experiment.provenance.run_provenance`)."""
    selfmodel: dict[str, Any] | None = None
    """With a self-model: its errors on its own training and held-out mirror frames, its seconds and ms a frame."""

    @property
    def headline(self) -> TestSetResult:
        """The result on the main test set."""
        return self.sets[self.main]

    @property
    def n_postures(self) -> int:
        """The number of postures of the main test set."""
        return len(self.headline.errors_percent)

    def metrics(self) -> dict[str, Any]:
        """The ``metrics.json`` content (see the module docstring for every key)."""
        out: dict[str, Any] = {}
        for key, res in self.sets.items():
            prefix = "nmae" if key == self.main else f"nmae_{key}"
            out[f"{prefix}_percent"] = res.nmae_percent
            out[f"{prefix}_moving_percent"] = res.nmae_moving_percent
            out[f"errors_{key}_percent"] = list(res.errors_percent)
            if res.nmae_raw_percent is not None:
                out[f"{prefix}_raw_percent"] = res.nmae_raw_percent
            out[f"{prefix}_mean_baseline_percent"] = res.mean_baseline_percent
            out.update(res.pose_metrics("" if key == self.main else f"_{key}"))
        out.update(
            n_postures=self.n_postures,
            pairs=self.pairs,
            frames=self.frames,
            frame_cap_hit=self.frame_cap_hit,
            seconds_phase1=round(self.timings.phase1_s, 2),
            seconds_phase2=round(self.timings.phase2_s, 2),
            encoder=self.provenance.encoder,
            key_dim=self.provenance.key_dim,
            package_version=self.provenance.package_version,
            config_hash=self.provenance.config_hash,
            schema_version=SCHEMA_VERSION,
        )
        if self.calibrated_scale is not None:
            out["d_calibrated"] = self.calibrated_scale
        if self.focus is not None:
            out["focus"] = self.focus
        if self.twin_fit is not None:
            out["twin_fit"] = self.twin_fit
        if self.key_quality is not None:
            out["key_quality"] = self.key_quality
        if self.bad_keys is not None:
            out["bad_keys"] = self.bad_keys
        if self.postures_clamped is not None:
            out["postures_clamped"] = self.postures_clamped
        if self.environment is not None:
            out["provenance"] = self.environment
        if self.selfmodel is not None:
            out["selfmodel"] = self.selfmodel
        return out


def keep_stats(keep: np.ndarray) -> dict[str, float]:
    """How a focus did on one stream: frames, frames it emptied or kept whole, the mean share kept."""
    keep = np.asarray(keep, dtype=np.float64)
    return {
        "frames": int(len(keep)),
        "empty": int((keep == 0).sum()),
        "full": int((keep == 1).sum()),
        "mean_keep": round(float(keep.mean()), 6) if len(keep) else float("nan"),
    }


def focus_stats(record: Phase1Record, imitations: dict[str, Imitation]) -> dict[str, dict[str, float]] | None:
    """The ``focus`` metrics of a run (``None`` when no stream was focused)."""
    twin = [i.keep for i in imitations.values() if i.keep is not None]
    if record.focus_keep is None and not twin:
        return None
    out = {}
    if record.focus_keep is not None:
        out["phase1"] = keep_stats(record.focus_keep)
    if twin:
        out["phase2"] = keep_stats(np.concatenate(twin))
        alignment = next((i.alignment for i in imitations.values() if i.alignment is not None), None)
        if alignment is not None:
            out["phase2"]["align"] = alignment  # type: ignore[assignment]
    return out


def score_test_sets(
    sets: TestSets, imitations: dict[str, Imitation], memory: AssociativeMemory, codec: PostureCodec
) -> dict[str, TestSetResult]:
    """The NMAE of each test set's imitation, per posture and overall, with the mean-answer baseline."""
    mean_answer = as_postures(codec.decode(memory.values.mean(axis=0)))
    results = {}
    for key, ts in sets.items():
        taken = imitations[key].taken
        per = nmae_per_posture(taken, ts.target)
        baseline = nmae_per_posture(np.broadcast_to(mean_answer, ts.target.shape), ts.target)
        results[key] = TestSetResult(
            key=key,
            errors_percent=tuple(round(float(e), 4) for e in per),
            nmae_percent=float(per.mean()),
            nmae_moving_percent=float(nmae_per_posture(taken, ts.target, MOVING_DOF).mean()),
            nmae_raw_percent=None if ts.raw is None else float(nmae_per_posture(taken, ts.raw).mean()),
            mean_baseline_percent=float(baseline.mean()),
            pose=pose_errors(taken, ts.target),
            pose_raw=None if ts.raw is None else pose_errors(taken, ts.raw),
        )
    return results


def provenance(encoder_name: str, key_dim: int, config_hash: str) -> Provenance:
    """The provenance of a run made by this package version."""
    return Provenance(encoder_name, key_dim, __version__, config_hash)


def make_result(
    sets: TestSets,
    imitations: dict[str, Imitation],
    memory: AssociativeMemory,
    codec: PostureCodec,
    record: Phase1Record,
    phase2_s: float,
    config_hash: str,
    calibrated_scale: float | None = None,
    twin_fit: dict[str, Any] | None = None,
) -> RunResult:
    """The typed result of a run from what its two phases produced (the memory names its encoder);
    ``twin_fit``: how a twin of another shape fitted the postures it showed (see :func:`twin_fit`)."""
    return RunResult(
        main=sets.main,
        sets=score_test_sets(sets, imitations, memory, codec),
        pairs=len(memory),
        frames=int(len(record.kept)),
        frame_cap_hit=bool(record.cap_hit),
        timings=Timings(record.seconds, phase2_s),
        provenance=provenance(memory.encoder, memory.key_dim, config_hash),
        calibrated_scale=calibrated_scale,
        focus=focus_stats(record, imitations),
        twin_fit=twin_fit,
        key_quality=main_key_quality(sets, imitations, memory, codec),
        bad_keys=run_bad_keys(record, imitations, memory),
        postures_clamped=sets[sets.main].clamped,
    )


def main_key_quality(
    sets: TestSets, imitations: dict[str, Imitation], memory: AssociativeMemory, codec: PostureCodec
) -> dict[str, float] | None:
    """How well the keys carry the pose on the main test set (:mod:`~mirror_imitation.experiment.keyquality`)."""
    queries = imitations[sets.main].queries
    if queries is None:
        return None
    ts = sets[sets.main]
    return key_quality(memory, codec, queries, ts.raw if ts.raw is not None else ts.target)


def run_bad_keys(
    record: Phase1Record, imitations: dict[str, Imitation], memory: AssociativeMemory
) -> dict[str, dict[str, int]] | None:
    """The ``bad_keys`` metrics of both streams (the twin's only when every set kept the keys it asked), each
    stream with a bad key named in one warning (:func:`~mirror_imitation.experiment.badkeys.bad_key_metrics`)."""
    queries = [i.queries for i in imitations.values()]
    twin = [q for q in queries if q is not None]
    return bad_key_metrics(record.bad_keys, twin if queries and len(twin) == len(queries) else None, memory)


def twin_fit(learner: str, twin: str, shown: list[np.ndarray]) -> dict[str, Any] | None:
    """The ``twin_fit`` metrics: how a ``twin`` body of another shape than the ``learner``'s fitted the
    postures it was ``shown`` (its body's ``fit_errors``, degrees), with a warning when some fit worse
    than its bound; ``None`` for a twin of the learner's body or one that takes the angles as they are."""
    body = BODIES.load(twin)
    errors_of = getattr(body, "fit_errors", None)
    if twin == learner or errors_of is None:
        return None
    errors = np.asarray(errors_of(np.concatenate(shown)), dtype=np.float64)
    bound = float(getattr(body, "fit_bound_deg", 0.0))
    fit = {
        "body": twin,
        "postures": int(len(errors)),
        "bound_deg": bound,
        "over_bound": int((errors > bound).sum()),
        "median_deg": round(float(np.median(errors)), 4),
        "max_deg": round(float(errors.max()), 4),
    }
    if fit["over_bound"]:
        log.warning(
            "%d of the %d postures the %s twin showed fit worse than %.1f degrees (up to %.1f); their images "
            "show another posture (counted in metrics.json: twin_fit)",
            fit["over_bound"],
            len(errors),
            twin,
            bound,
            fit["max_deg"],
        )
    return fit
