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

import json
import logging
import sys
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.runfolder import (
    CONFIG_FILE,
    MEMORY_FILE,
    METRICS_FILE,
    PHASE1_FILE,
    PHASE2_FILE,
    check_new_out,
    locked,
    resume_command,
)
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import memory_identity, phase1_json, saved_memory_identity
from mirror_imitation.experiment.goals import frame_goals
from mirror_imitation.experiment.keycache import cache_usable
from mirror_imitation.experiment.phase1 import Phase1Event, Phase1Record
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.pipeline import Pipeline, build
from mirror_imitation.experiment.provenance import PROVENANCE_KEY, run_provenance
from mirror_imitation.experiment.results import RunResult
from mirror_imitation.sim import Body

if TYPE_CHECKING:
    from mirror_imitation.experiment.overlap import Workers

log = logging.getLogger(__name__)


class RunInterrupted(Exception):
    """A run was stopped (Ctrl-C) before it finished; ``out`` can be resumed."""

    def __init__(self, out: Path) -> None:
        super().__init__(f"interrupted; finish the run with: {resume_command('run', out)}")
        self.out = out


class _Bars:
    """tqdm progress bars on stderr (or nothing)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled

    def bar(self, total: int, desc: str, unit: str) -> Any:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not self.enabled, leave=True)


def _save_phase1(out: Path, pipe: Pipeline, learner: Body, memory: AssociativeMemory, record: Phase1Record) -> None:
    """The memory, and the record with each frame's babbling goal (``goals``, replayed; for ``export``)."""
    memory.save(out / MEMORY_FILE)
    config = pipe.config
    extra = {"config": np.array(phase1_json(config))}
    goals = frame_goals(learner, pipe.babbling_policy(), record.postures, config.phase1.flip)
    if goals is None:
        log.warning("the babbling goals of phase 1 could not be replayed; an export of %s will lack them", out)
    else:
        extra["goals"] = goals
    record.save(out / PHASE1_FILE, **extra)


def _save_phase2(out: Path, pipe: Pipeline, imitations: dict[str, Imitation]) -> None:
    """What the twin showed and the imitator answered, per test set (``<key>.shown``, ``.target``, ``.raw``,
    ``.taken``, ``.answers``; ``sets`` in order, ``main``): ``export`` renders phase 2 again from it."""
    arrays: dict[str, np.ndarray] = {"sets": np.array(list(pipe.test_sets)), "main": np.array(pipe.test_sets.main)}
    for key, ts in pipe.test_sets.items():
        arrays |= {f"{key}.shown": ts.shown, f"{key}.target": ts.target}
        arrays |= {f"{key}.taken": imitations[key].taken, f"{key}.answers": imitations[key].answers}
        if ts.raw is not None:
            arrays[f"{key}.raw"] = ts.raw
    fileio.write_npz(out / PHASE2_FILE, **arrays)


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
        with np.load(out / PHASE1_FILE, allow_pickle=False) as z:
            cap_hit, seconds = z["info"]
            record = Phase1Record(
                np.array(z["postures"]),
                np.array(z["values"]),
                np.array(z["kept"]),
                bool(cap_hit),
                float(seconds),
                np.array(z["keys"]) if "keys" in z.files else None,
                np.array(z["focus_keep"]) if "focus_keep" in z.files else None,
            )
            saved = json.loads(str(z["config"])) if "config" in z.files else None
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


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    progress: bool = True,
    resume: bool = False,
    render_workers: Workers = 0,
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
            (:mod:`~mirror_imitation.apps.recording`; checked before anything is written).

    Raises:
        RunInterrupted: Ctrl-C; the folder can be resumed.
    """
    if rerun is not None:
        from mirror_imitation.apps.recording import check_recording

        rerun = check_recording(rerun)
    out = Path(out) if resume else check_new_out(out, "run")
    cache = cache and cache_usable()
    with _render_pool(render_workers, config.body.backend) as workers:
        pipe = build(config)
        out.mkdir(parents=True, exist_ok=True)
        with locked(out):
            try:
                return _run(pipe, out, progress, resume, workers, cache, rerun)
            except KeyboardInterrupt:
                raise RunInterrupted(out) from None


@contextmanager
def _render_pool(render_workers: Workers, backend: str) -> Iterator[Workers]:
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
    render_workers: Workers,
    cache: bool,
    rerun: Path | None = None,
) -> RunResult:
    config = pipe.config
    environment = run_provenance(config.body.backend, pipe.encoder, pipe.codec)
    if not resume:
        fileio.write_json(out / CONFIG_FILE, {**config.to_dict(), PROVENANCE_KEY: environment})
    bars = _Bars(progress)
    learner = pipe.learner()
    cached_twin = cache and rerun is None and pipe.cached_twin_keys() is not None  # a Rerun recording draws the twin
    twin = None if cached_twin else pipe.twin()  # built now: it checks the simulator's cache before phase 1
    if not isinstance(render_workers, int):
        for body, backend in ((learner, config.body.backend), (twin, config.body.twin_backend)):
            if body is not None:
                render_workers.view_of(body, backend)  # the workers build their bodies while this process goes on
    try:
        saved = _load_phase1(out, config, pipe) if resume else None
        if saved is not None:
            memory, record = saved
        else:
            memory = pipe.new_memory()
            with bars.bar(config.memory.t, "phase 1: mirror", "pair") as bar:

                def tick(event: Phase1Event) -> None:
                    if event.kept:
                        bar.update(1)

                record = pipe.phase1(learner, memory, [tick], render_workers, cache)
            _save_phase1(out, pipe, learner, memory, record)
        if record.cap_hit:
            log.warning(
                "phase 1 stopped at the safety cap of %d frames with %d of %d pairs",
                config.phase1.max_frames,
                len(memory),
                config.memory.t,
            )
        reader, calibrated = pipe.for_phase2(memory, record)
        with bars.bar(pipe.test_sets.n_shown, "phase 2: twin", "posture") as bar:
            imitations, seconds2 = pipe.phase2(learner, reader, bar.update, render_workers, cache, twin)
        result = replace(pipe.score(memory, record, imitations, seconds2, calibrated), environment=environment)
        _save_phase2(out, pipe, imitations)
        _figures(out, pipe, memory, record, imitations)
        fileio.write_json(out / METRICS_FILE, result.metrics())
        if rerun is not None:
            from mirror_imitation.apps.recording import shown_of, write_recording

            shown = shown_of(pipe.test_sets, imitations)
            if write_recording(rerun, learner=learner, twin=twin, record=record, shown=shown) is not None:
                log.info("Rerun recording: %s (open it with: rerun %s)", rerun, rerun)
        return result
    finally:
        learner.close()
        if twin is not None:
            twin.close()


def _figures(
    out: Path, pipe: Pipeline, memory: AssociativeMemory, record: Phase1Record, imitations: dict[str, Imitation]
) -> None:
    from mirror_imitation.figures import PostureRenderer, plot_imitations, plot_pairs, plot_phase2_latents

    config, sets = pipe.config, pipe.test_sets
    plot_pairs(record.values, record.kept, out / "fig1_pairs.png")
    show = sets["showcase"]
    main = sets[sets.main]
    first = slice(0, 8)
    twin_body = config.body.twin_backend
    with PostureRenderer(config.body.backend) as render, PostureRenderer(twin_body) as twin_render:
        twin = None if twin_body == config.body.backend else twin_render
        plot_imitations(
            show.shown,
            imitations["showcase"].taken,
            show.target,
            out / "fig2_showcase.png",
            twin_color=config.phase2.color,
            mirror=config.phase1.mirror,
            body=config.body.backend,
            render=render,
            twin_render=twin,
        )
        plot_imitations(
            main.shown[first],
            imitations[sets.main].taken[first],
            main.target[first],
            out / "fig2_heldout.png",
            twin_color=config.phase2.color,
            mirror=config.phase1.mirror,
            body=config.body.backend,
            title=f"The first {len(main.shown[first])} {main.name} postures",
            raw=None if main.raw is None else main.raw[first],
            render=render,
            twin_render=twin,
        )
    target_latents = pipe.codec.encode(sets[sets.main].target)
    plot_phase2_latents(memory.values, target_latents, imitations[sets.main].answers, out / "phase2_latents.png")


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
