"""``mirror-imitation live``: a live run into a results folder, optionally shown on a dashboard.

Everything that can fail is checked before the folder is made: the options,
the files the run reads (and a saved ``--memory``'s key dimension), the port
of the dashboard (bound at once). The folder then holds, as the batch run's
does, ``config.json`` (the experiment's knobs: ``run --config`` repeats the
batch run with them), ``live.json`` (the live knobs), ``memory.npz``,
``phase1.npz``, ``metrics.json`` (the batch metrics over the postures shown,
plus ``live``: the status, the lag, the frames per movement, each agent's
rate and latency), ``timeline.npz`` (the imitation error over time) and the
figures. The folder is locked while the run writes into it; Ctrl-C stops the
run and writes what it had.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.live.outcome import LiveOutcome, score
from mirror_imitation.apps.live.session import LiveSession, load_memory
from mirror_imitation.apps.live.settings import LiveConfig, ServeOptions
from mirror_imitation.apps.live.sources import SourceSpec
from mirror_imitation.apps.live.topics import PHASE
from mirror_imitation.apps.live.why import THUMBNAILS_FILE, save_thumbnails
from mirror_imitation.apps.run.folder import (
    CONFIG_FILE,
    LOCK_FILE,
    MEMORY_FILE,
    METRICS_FILE,
    PHASE1_FILE,
    check_new_out,
    locked,
)
from mirror_imitation.apps.run.selfmodel import FoundModel, find_selfmodel
from mirror_imitation.children import Terminated
from mirror_imitation.core.joints import nmae_per_posture
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import Pipeline, build
from mirror_imitation.experiment.provenance import PROVENANCE_KEY, run_provenance
from mirror_imitation.perception.focus import parse_focus
from mirror_imitation.sim.camera import Camera

log = logging.getLogger(__name__)

LIVE_FILE = "live.json"
TIMELINE_FILE = "timeline.npz"
SOURCE_FILE = "source.npz"
PROGRESS_S = 10.0
"""Seconds of real time between two progress lines in the log."""


@dataclass
class LiveReport:
    """What :func:`run_live` did: the folder, the metrics written and the outcome."""

    out: Path
    metrics: dict[str, Any]
    outcome: LiveOutcome
    interrupt: KeyboardInterrupt | None = None
    """What stopped an interrupted run (a ``Terminated`` for SIGTERM)."""


def _with_memory_settings(config: ExperimentConfig, pipe: Pipeline, live: LiveConfig) -> tuple[Pipeline, Any]:
    if live.memory is None:
        return pipe, None
    memory = load_memory(live.memory, pipe)
    m = memory.metadata()
    changed = config.override({"t": m["capacity"], "d": m["d"], "eps": m["eps"], "rule": m["rule"]})
    if changed != config:
        log.info("the memory section of config.json follows the saved memory %s", live.memory)
    return replace(pipe, config=changed), memory


def _selfmodel(config: ExperimentConfig, live: LiveConfig) -> FoundModel | None:
    """The self-model a self-model key reads (a batch run's; the live mode trains none), or ``None`` for a
    frozen key; ``--self-model`` without a self-model key is refused."""
    if not config.uses_selfmodel:
        if live.self_model is not None:
            raise ValueError(
                f"--self-model names the self-model of a learned key, but this run's key is "
                f"{config.perception.encoder}: give --encoder selfmodel:embed (or --preset imitate-self) too"
            )
        return None
    return find_selfmodel(config, live.self_model)


def fit_selfmodel(pipe: Pipeline, found: FoundModel) -> None:
    """Fit the pipeline's self-model key with a batch run's model (``found``), and say so in the log."""
    from mirror_imitation.perception.selfmodel_cache import model_report

    encoder = pipe.selfmodel_encoder
    if encoder is None:
        raise ValueError(f"the key {pipe.config.perception.encoder} is not a self-model's; it takes no model")
    encoder.fit(found.model)
    pipe.selfmodel_report = {**model_report(found.model), "source": found.source}
    answer = "its own joints answer" if pipe.config.selfmodel.answer == "direct" else "the memory of its keys answers"
    log.info("the self-model %s from %s (%s)", found.model.identity, found.source, answer)


def run_live(
    config: ExperimentConfig,
    live: LiveConfig,
    out: str | Path,
    *,
    serve: ServeOptions | None = None,
    source: SourceSpec | None = None,
    announce: Any = None,
    rerun: str | Path | None = None,
) -> LiveReport:
    """Run the live mode into folder ``out`` (new or empty); serve the dashboard if ``serve`` is given.

    ``source`` (a webcam or a video) replaces the twin in phase 2. ``announce(text)``
    is told the dashboard's address and when the run is over. ``rerun`` also
    writes a Rerun recording of the run to that ``.rrd`` file (checked first).
    """
    tell = announce or (lambda text: print(text, file=sys.stderr))
    if rerun is not None:
        from mirror_imitation.apps.run.rerun_log import check_rerun_log

        rerun = check_rerun_log(rerun)
    if live.game and (source is None or source.kind == "twin"):
        raise ValueError("--game needs a person to watch: give --source webcam[:N] or --source video FILE")
    if parse_focus(config.perception.focus).needs_masks:
        raise ValueError(
            f"the focus {config.perception.focus!r} needs the renderer's masks, which live frames do not carry; "
            "use motion, align or saliency"
        )
    found = _selfmodel(config, live)
    out = check_new_out(out, "live")
    if serve is not None:
        from mirror_imitation.apps.live.server import require_server

        require_server()
    pipe = build(config)
    if found is not None:
        fit_selfmodel(pipe, found)
    pipe, memory = _with_memory_settings(config, pipe, live)
    frames = None
    if source is not None and source.kind != "twin":
        from mirror_imitation.apps.live.sources import FrameSource

        frames = FrameSource(source, size=Camera().size)
    sock = None
    try:
        if serve is not None:
            from mirror_imitation.apps.live.listener import bind

            sock = bind(serve.host, serve.port)
        with fileio.new_folder(out, ignore=(LOCK_FILE,)), locked(out):  # a folder left empty is removed
            environment = run_provenance(pipe.config.body.backend, pipe.encoder, pipe.codec)
            fileio.write_json(out / CONFIG_FILE, {**pipe.config.to_dict(), PROVENANCE_KEY: environment})
            fileio.write_json(out / LIVE_FILE, {**live.to_dict(), "source": (source or SourceSpec()).describe()})
            session = LiveSession(pipe, live, memory, display=serve is not None, source=frames)
            frames = None
            with interrupts(out):
                return _run(session, out, sock, serve, tell, rerun)
    finally:
        if sock is not None:
            sock.close()
        if frames is not None:
            frames.close()


def _progress(session: LiveSession, every_s: float, stop: threading.Event) -> None:
    """Log where the run is every ``every_s`` seconds of real time, until ``stop``."""
    board = session.board
    while not stop.wait(every_s):
        if board.value(PHASE, 1) == 1:
            log.info(
                "phase 1 (t = %.1f s): %d of %d pairs",
                session.runner.now(),
                len(session.memory),
                session.memory.capacity,
            )
        else:
            shown = len(session.driver.taken)
            log.info("phase 2 (t = %.1f s): %d of %d postures shown", session.runner.now(), shown, session.sets.n_shown)


def _run(
    session: LiveSession, out: Path, sock: Any, serve: ServeOptions | None, tell: Any, rerun: Path | None = None
) -> LiveReport:
    server = None
    stop = threading.Event()
    threading.Thread(target=_progress, args=(session, PROGRESS_S, stop), name="live-progress", daemon=True).start()
    try:
        if sock is not None and serve is not None:
            from mirror_imitation.apps.live.server import Dashboard, DashboardServer

            server = DashboardServer(sock, serve.host)
            dashboard = Dashboard(session)
            server.start(dashboard)
            tell(f"dashboard: {server.url}")
        outcome = session.run()
        metrics = write_results(out, session.pipe, outcome)
        if rerun is not None and _record(rerun, session, outcome) is not None:
            tell(f"Rerun recording: {rerun} (open it with: rerun {rerun})")
        if server is not None:
            server.dashboard.status = f"{outcome.status}: results in {out}"  # type: ignore[union-attr]
            if serve is not None and serve.stay and outcome.status != "interrupted":
                tell(f"the run is over ({outcome.status}); the dashboard stays at {server.url} until Ctrl-C")
                _wait_for_interrupt()
        return LiveReport(out, metrics, outcome, session.interrupt)
    finally:
        stop.set()
        if server is not None:
            server.stop()
        session.close()


def _record(path: Path, session: LiveSession, outcome: LiveOutcome) -> Path | None:
    """Write the Rerun recording of a finished live run (its bodies render the frames again); None if the disk
    would not take it (one warning)."""
    from mirror_imitation.apps.run.rerun_log import Trace, shown_of, write_rerun_log

    return write_rerun_log(
        path,
        learner=session.learner,
        twin=None if session.twin is None else session.twin.body,
        record=outcome.record,
        shown=shown_of(
            outcome.sets, outcome.imitations, outcome.memory if session.association.direct is None else None
        ),
        trace=Trace(outcome.trace_t, outcome.trace_target, outcome.trace_imitator),
        application="mirror-imitation-live",
    )


def _wait_for_interrupt() -> None:
    try:
        while True:
            threading.Event().wait(0.5)
    except KeyboardInterrupt:
        return


@contextmanager
def interrupts(out: Path) -> Iterator[None]:
    """Ctrl-C and SIGTERM raise KeyboardInterrupt (SIGTERM: ``Terminated``) in the main thread, even where the
    shell ignored SIGINT; only the first: one more while the run stops and writes what it had is only told to
    wait, so a repeated Ctrl-C loses none of the results."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping: list[int] = []

    def stop(signum: int, frame: object) -> None:
        if stopping:
            log.warning("stopping: the results are being written into %s; wait for the last line", out)
            return
        stopping.append(signum)
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])


def write_results(out: Path, pipe: Pipeline, outcome: LiveOutcome) -> dict[str, Any]:
    """Write the memory, phase-1 record, timeline, metrics and figures of a live run into ``out``."""
    record = outcome.record
    if len(outcome.memory):
        outcome.memory.save(out / MEMORY_FILE)
        if len(outcome.thumbnails) == len(outcome.memory):
            save_thumbnails(out / THUMBNAILS_FILE, outcome.thumbnails)
    record.save(out / PHASE1_FILE)
    error = nmae_per_posture(outcome.trace_imitator, outcome.trace_target) if len(outcome.trace_t) else np.zeros(0)
    fileio.write_npz(
        out / TIMELINE_FILE,
        t=outcome.trace_t,
        target=outcome.trace_target,
        imitator=outcome.trace_imitator,
        nmae_percent=error,
    )
    if outcome.source != "twin":
        fileio.write_npz(
            out / SOURCE_FILE,
            frame_index=outcome.source_index,
            postures=outcome.source_postures,
            latents=outcome.source_latents,
        )
    result = score(pipe, outcome)
    metrics: dict[str, Any] = result.metrics() if result is not None else {"pairs": len(outcome.memory)}
    if pipe.selfmodel_report is not None:
        metrics["selfmodel"] = pipe.selfmodel_report
    metrics["live"] = outcome.live_metrics()
    metrics[PROVENANCE_KEY] = run_provenance(pipe.config.body.backend, pipe.encoder, pipe.codec)
    fileio.write_json(out / METRICS_FILE, metrics)
    _figures(out, outcome)
    return metrics


def _figures(out: Path, outcome: LiveOutcome) -> None:
    from mirror_imitation.figures import plot_pairs

    if len(outcome.record.kept):
        plot_pairs(outcome.record.values, outcome.record.kept, out / "fig1_pairs.png")
    if len(outcome.trace_t):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(outcome.trace_t, nmae_per_posture(outcome.trace_imitator, outcome.trace_target), lw=1)
        ax.set_xlabel("clock time (s)")
        ax.set_ylabel("NMAE to the twin's target (%)")
        ax.set_title("imitation error over time (phase 2)")
        fig.tight_layout()
        fileio.save_figure(out / "phase2_error.png", lambda p: fig.savefig(p, dpi=100))
        plt.close(fig)


def summary_line(report: LiveReport) -> str:
    """The last line ``live`` prints."""
    m, live = report.metrics, report.metrics["live"]
    nmae = f"NMAE {m['nmae_percent']:.2f}% over {m['n_postures']} postures" if "nmae_percent" in m else "no NMAE"
    lag = "-" if live["lag_s"] is None else f"{live['lag_s']:.2f} s"
    return (
        f"{nmae}; {m['pairs']} pairs, {live['frames_per_movement_mean']} frames per movement, lag {lag}, "
        f"status {live['status']}; results in {report.out}"
    )
