"""One run of the experiment into a results folder: config, memory, metrics, figures.

The folder holds ``config.json`` (written first: the resolved config, seed and
package version, and beside them the provenance: software versions and model-file
hashes), ``phase1.npz`` and ``memory.npz`` (after phase 1; ``phase1.npz`` also holds
each frame's babbling goal), ``phase2.npz`` (what the twin showed and the imitator
took) and ``metrics.json`` (after phase 2) and the figures; ``export`` renders the
frames of both phases again from these. Every file is written
atomically; an existing non-empty folder is never overwritten, and a folder
is locked while a run writes into it. Everything that can be checked before
the run starts (the options, the files it reads, the postures it will show,
the simulator's cache) is checked before the folder is made. An interrupted
run is finished with :func:`run_experiment` ``resume=True``: phase 1 is
skipped if its memory was saved for the same phase-1 settings, and refused if
``config.json`` was changed since.
"""

from __future__ import annotations

import errno
import json
import logging
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.run.folder import (
    CONFIG_FILE,
    LOCK_FILE,
    MEMORY_FILE,
    METRICS_FILE,
    PHASE1_FILE,
    check_new_out,
    locked,
    resume_command,
)
from mirror_imitation.apps.run.sinks import Figures, Metrics, ProgressBars, RerunLog, RunFolder
from mirror_imitation.core.joints import N_DOF
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.badkeys import counts_from_json
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import memory_identity, phase1_json, saved_memory_identity
from mirror_imitation.experiment.keycache import cache_usable
from mirror_imitation.experiment.loop import RunSink
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.experiment.pipeline import Pipeline, build
from mirror_imitation.experiment.provenance import PROVENANCE_KEY, run_provenance
from mirror_imitation.experiment.results import RunResult
from mirror_imitation.npzread import check_rows, read_npz
from mirror_imitation.posture.codec import MAX_LATENT_DIM

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import RenderWorkersOrCount

log = logging.getLogger(__name__)


class RunInterrupted(Exception):
    """A run was stopped (Ctrl-C) before it finished; ``out`` can be resumed."""

    def __init__(self, out: Path) -> None:
        super().__init__(f"interrupted; finish the run with: {resume_command('run', out)}")
        self.out = out


def _changed(saved: dict[str, Any], now: dict[str, Any]) -> list[str]:
    return [
        f"{s}.{k}: {saved.get(s, {}).get(k)!r} -> {v!r}"
        for s, sec in now.items()
        for k, v in sec.items()
        if saved.get(s, {}).get(k) != v
    ]


def _load_phase1(out: Path, config: ExperimentConfig, pipe: Pipeline) -> tuple[AssociativeMemory, Phase1Record] | None:
    """The saved phase 1 of an interrupted run, if whole; refuses one made with other phase-1 settings."""
    if not (out / MEMORY_FILE).is_file() or not (out / PHASE1_FILE).is_file():
        return None
    try:
        z = _read_phase1(out / PHASE1_FILE, config, pipe)
        cap_hit, seconds = z["info"]
        record = Phase1Record(
            z["postures"],
            z["values"],
            z["kept"],
            bool(cap_hit),
            float(seconds),
            z.get("keys"),
            z.get("focus_keep"),
            counts_from_json(z["bad_keys"]) if "bad_keys" in z else None,
        )
        saved = json.loads(str(z["config"])) if "config" in z else None
        memory = AssociativeMemory.load(out / MEMORY_FILE)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        log.warning("the saved phase 1 in %s is damaged (%s); running phase 1 again", out, err)
        return None
    if saved is not None and saved != json.loads(phase1_json(config)):
        changes = "; ".join(_changed(saved, config.phase1_dict()))
        raise ValueError(
            f"{out / CONFIG_FILE} was changed after phase 1 ran ({changes}); restore it, or repeat the run with "
            f"--config {out / CONFIG_FILE} --out NEW"
        )
    m = config.memory
    same = saved_memory_identity(memory) == memory_identity(config, pipe.key_name, pipe.encoder.dim)
    if not same or int(record.kept.sum()) != len(memory):
        raise ValueError(
            f"the saved memory of {out} (rule={memory.rule}, d={memory.d}, eps={memory.eps}, t={memory.capacity}, "
            f"encoder={memory.encoder}) does not match {CONFIG_FILE} (rule={m.rule}, d={m.d}, eps={m.eps}, t={m.t}, "
            f"encoder={pipe.key_name}); restore the config or start a new run"
        )
    return memory, record


MAX_TEXT = 1 << 14
"""The most 8-byte units a text member of ``phase1.npz`` (its config, its bad-key counts) may declare."""


def _read_phase1(path: Path, config: ExperimentConfig, pipe: Pipeline) -> dict[str, np.ndarray]:
    """The arrays of a saved ``phase1.npz``, their declared sizes checked against the run's first (frames at
    most ``max_frames``, rows of a posture's, a value's, a key's width), so a crafted header allocates nothing."""
    rows = {"postures": N_DOF, "goals": N_DOF, "values": MAX_LATENT_DIM, "kept": 1, "focus_keep": 1}
    widths = {**rows, "keys": pipe.encoder.dim, "info": 1, "config": MAX_TEXT, "bad_keys": MAX_TEXT}
    check_rows(path, config.phase1.max_frames, "a run's phase 1 sees (its max_frames)", widths)
    return read_npz(path, widths)


class DiskFull(ValueError):
    """The disk filled up during a run whose folder can be resumed once space is freed."""

    def __init__(self, out: Path, err: OSError) -> None:
        where = f" {err.filename}" if err.filename else ""
        super().__init__(
            f"cannot write{where}: {err.strerror or err}; free some disk space, then finish the run with: "
            f"{resume_command('run', out)}"
        )


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    progress: bool = True,
    resume: bool = False,
    render_workers: RenderWorkersOrCount = 0,
    cache: bool = False,
    rerun: str | Path | None = None,
) -> RunResult:
    """Run both phases into folder ``out``; return the result (also written to ``metrics.json``).

    Args:
        config: the resolved configuration.
        out: results folder; must be new or empty unless ``resume``.
        progress: show progress bars on stderr.
        resume: ``out`` holds this config from an interrupted run; reuse its phase 1 if saved.
        render_workers: processes that render the images of both phases while this one encodes
            (0: render here); the results are the same bit for bit.
        cache: read and write the key cache (see :mod:`~mirror_imitation.experiment.keycache`):
            phase-1 frames and twin keys already made for the same stream and twin are not made
            again; the results are the same bit for bit. A cache that cannot be written is
            left out, with one warning, before any work.
        rerun: also write a Rerun recording of the run to this ``.rrd`` file
            (:mod:`~mirror_imitation.apps.run.rerun_log`; checked before anything is written).

    Raises:
        RunInterrupted: Ctrl-C; the folder can be resumed.
        DiskFull: the disk filled up once the folder could be resumed (it says how).
    """
    if rerun is not None:
        from mirror_imitation.apps.run.rerun_log import check_rerun_log

        rerun = check_rerun_log(rerun)
    out = Path(out) if resume else check_new_out(out, "run")
    cache = cache and cache_usable()
    with _render_pool(render_workers, config.body.backend) as workers:
        pipe = build(config)
        with fileio.new_folder(out, ignore=(LOCK_FILE,)), locked(out):  # a folder left empty is removed
            try:
                return _run(pipe, out, progress, resume, workers, cache, rerun)
            except KeyboardInterrupt:
                raise RunInterrupted(out) from None
            except OSError as err:
                if err.errno in (errno.ENOSPC, errno.EDQUOT) and (out / CONFIG_FILE).is_file():
                    raise DiskFull(out, err) from None
                raise


@contextmanager
def _render_pool(render_workers: RenderWorkersOrCount, backend: str) -> Iterator[RenderWorkersOrCount]:
    """One pool of ``render_workers`` processes for both phases, started now (it starts in the background while
    the pipeline is built); a pool given is used as it is, 0 renders here."""
    from mirror_imitation.experiment.overlap import RenderWorkers

    if isinstance(render_workers, RenderWorkers) or not render_workers:
        yield render_workers
        return
    with RenderWorkers(render_workers, backend) as pool:
        yield pool


def _run(
    pipe: Pipeline,
    out: Path,
    progress: bool,
    resume: bool,
    render_workers: RenderWorkersOrCount,
    cache: bool,
    rerun: Path | None = None,
) -> RunResult:
    config = pipe.config
    environment = run_provenance(config.body.backend, pipe.encoder, pipe.codec)
    if not resume:
        fileio.write_json(out / CONFIG_FILE, {**config.to_dict(), PROVENANCE_KEY: environment})
    learner = pipe.learner()
    cached_twin = cache and rerun is None and pipe.cached_twin_keys() is not None  # a Rerun log draws the twin
    twin = None if cached_twin else pipe.twin()  # built now: it checks the simulator's cache before phase 1
    if not isinstance(render_workers, int):
        for body, backend in ((learner, config.body.backend), (twin, config.body.twin_backend)):
            if body is not None:
                render_workers.view_of(body, backend)  # the workers build their bodies while this process goes on
    try:
        saved = _load_phase1(out, config, pipe) if resume else None
        sinks: list[RunSink] = [ProgressBars(progress), RunFolder(out, pipe, learner), Figures(out, pipe), Metrics(out)]
        if rerun is not None:
            sinks.append(RerunLog(rerun, pipe, learner, twin))
        return pipe.run(
            sinks,
            learner=learner,
            twin=twin,
            render_workers=render_workers,
            cache=cache,
            saved=saved,
            environment=environment,
        )
    finally:
        learner.close()
        if twin is not None:
            twin.close()


def summary_line(result: RunResult, config: ExperimentConfig) -> str:
    """The last line ``run`` prints."""
    m, head = config.memory, result.headline
    raw = "" if head.nmae_raw_percent is None else f", raw {head.nmae_raw_percent:.2f}%"
    deg = ""
    if head.pose is not None:
        deg = f"; mean error {head.pose.mae_deg:.2f} deg projected"
        deg += "" if head.pose_raw is None else f", {head.pose_raw.mae_deg:.2f} deg raw"
    d = f"{m.d} -> {result.calibrated_scale:.4g} (calibrated)" if result.calibrated_scale is not None else m.d
    return (
        f"NMAE {head.nmae_percent:.2f}% projected{raw}{deg} over {result.n_postures} postures "
        f"(t={m.t}, d={d}, eps={m.eps}, rule={m.rule}, encoder={result.provenance.encoder})"
    )


def detail_line(result: RunResult, out: Path) -> str:
    """The line before the summary: pairs, frames, the other metrics, the folder."""
    extra = [
        f"showcase {result.sets['showcase'].nmae_percent:.2f}%",
        f"8 moving DoF {result.headline.nmae_moving_percent:.2f}%",
    ]
    return f"pairs {result.pairs} from {result.frames} frames; " + ", ".join(extra) + f"; results in {out}"


def resume_config(out: str | Path) -> ExperimentConfig:
    """The config of an interrupted run in ``out``; an error if there is none or the run finished."""
    path = Path(out)
    if not path.is_dir():
        raise FileNotFoundError(f"no run to resume: {path} is not a folder")
    if not (path / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"{path} has no {CONFIG_FILE} to resume from")
    if (path / METRICS_FILE).is_file():
        raise FileExistsError(
            f"{path} is a finished run ({METRICS_FILE} exists); repeat it with --config {path / CONFIG_FILE} --out NEW"
        )
    return ExperimentConfig.from_dict(fileio.read_json(path / CONFIG_FILE))
