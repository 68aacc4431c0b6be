"""The stages ``mirror-imitation bench`` times, each for every option, interleaved round after round.

Every function takes the options to compare and returns JSON-ready rows. A
row of a stage that encodes carries ``limit_ms`` (ms an image the compute
limit allows, see :mod:`~mirror_imitation.apps.bench.limits`) and
``ratio_to_limit`` (the median round's time over the limit's time for the
same images; ``best_ratio_to_limit`` for the best round, like for like with
the limit, which is a best too). The encoders are built once and shared by
the stages, so each stage meets them warm.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation.apps.bench.limits import limit_ms, median_ms, ratio
from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser
from mirror_imitation.experiment.overlap import RenderWorkers
from mirror_imitation.experiment.phase1 import run_phase1
from mirror_imitation.experiment.phase2 import twin_keys
from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.vit_onnx import OnnxEncoder, SessionSettings
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera

SESSION_SETTINGS = (
    SessionSettings(),
    SessionSettings(threads=1),
    SessionSettings(threads=2),
    SessionSettings(optimization="extended"),
    SessionSettings(optimization="basic"),
    SessionSettings(arena=False),
    SessionSettings(parallel=True, inter_threads=2),
    SessionSettings(spinning=False),
)
"""The onnxruntime settings compared: the defaults, then one change at a time."""


def random_postures(n: int, seed: int = 0) -> np.ndarray:
    """``n`` postures uniform in the paper's ranges (wrist_prosup at 0, as in babbling)."""
    rng = np.random.default_rng(seed)
    postures = rng.uniform(PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1], size=(n, len(PAPER_RANGES_DEG)))
    postures[:, [4, 9]] = 0.0
    return postures


def _limited(row: dict[str, Any], runs_s: list[float], images: int, per_image: float | None) -> dict[str, Any]:
    """``row`` with the limit's ms an image and the median and best ratios to it."""
    return row | {
        "limit_ms": per_image,
        "ratio_to_limit": ratio(statistics.median(runs_s), images, per_image),
        "best_ratio_to_limit": ratio(min(runs_s), images, per_image),
    }


def bench_render(bodies: Sequence[str], postures: np.ndarray, repeats: int) -> tuple[list[dict[str, Any]], np.ndarray]:
    """ms a frame per body backend (mirror camera), wall clock and this process's CPU time (a renderer's own
    threads included), interleaved; also the first backend's images."""
    built = {name: make_body(name, Appearance(), Camera(mirror=True)) for name in bodies}
    runs: dict[str, list[float]] = {name: [] for name in built}
    cpu_runs: dict[str, list[float]] = {name: [] for name in built}
    images: list[np.ndarray] = []
    try:
        first = next(iter(built.values()))
        for p in postures:
            first.set_posture(p)
            images.append(first.render())
        for _ in range(repeats):
            for name, body in built.items():

                def frames(body: Any = body) -> None:
                    for p in postures:
                        body.set_posture(p)
                        body.render()

                cpu = time.process_time()
                runs[name].append(median_ms(frames, 1)[0] / len(postures))
                cpu_runs[name].append(1000.0 * (time.process_time() - cpu) / len(postures))
    finally:
        for body in built.values():
            body.close()
    rows = [
        {
            "body": n,
            "ms_per_frame": statistics.median(r),
            "cpu_ms_per_frame": statistics.median(cpu_runs[n]),
            "runs_ms": r,
        }
        for n, r in runs.items()
    ]
    return rows, np.stack(images)


def bench_encode(
    encoders: Mapping[tuple[str, int], ImageEncoder], images: np.ndarray, limits: dict[str, float], repeats: int
) -> list[dict[str, Any]]:
    """ms an image per (encoder spec, batch size), interleaved rounds, with the ratio to the compute limit and
    the CPU time an image takes (every onnxruntime thread's)."""
    runs: dict[tuple[str, int], list[float]] = {key: [] for key in encoders}
    cpu_runs: dict[tuple[str, int], list[float]] = {key: [] for key in encoders}
    for _ in range(repeats):
        for key, encoder in encoders.items():
            cpu = time.process_time()
            runs[key].append(median_ms(lambda e=encoder: e.encode(images), 1)[0] / 1000.0)
            cpu_runs[key].append(1000.0 * (time.process_time() - cpu) / len(images))
    rows = []
    for (spec, batch), r in runs.items():
        encoder = encoders[spec, batch]
        gmac, per_image = limit_ms(spec, encoder, limits)
        row = {
            "encoder": spec,
            "name": encoder.name,
            "batch": batch,
            "runs_per_call": int(getattr(encoder, "batch_size", batch)),
            "ms_per_image": 1000.0 * statistics.median(r) / len(images),
            "cpu_ms_per_image": statistics.median(cpu_runs[spec, batch]),
            "runs_ms": [1000.0 * s / len(images) for s in r],
            "gmac": gmac,
            "best_ms_per_image": 1000.0 * min(r) / len(images),
        }
        rows.append(_limited(row, r, len(images), per_image))
    return rows


def bench_sessions(
    spec: str, encoder: OnnxEncoder, images: np.ndarray, limits: dict[str, float], repeats: int
) -> list[dict[str, Any]]:
    """ms an image of one ONNX encoder under each of :data:`SESSION_SETTINGS`, and whether its keys change."""
    reference = encoder.encode(images)
    runs: dict[SessionSettings, list[float]] = {s: [] for s in SESSION_SETTINGS}
    same: dict[SessionSettings, bool] = {}
    try:
        for settings in SESSION_SETTINGS:
            encoder.reopen(settings)
            same[settings] = bool(np.array_equal(encoder.encode(images), reference))
        for _ in range(repeats):
            for settings in SESSION_SETTINGS:
                encoder.reopen(settings)
                encoder.encode(images[:1])
                runs[settings].append(median_ms(lambda: encoder.encode(images), 1)[0] / 1000.0)
    finally:
        encoder.reopen(SessionSettings())
    _, per_image = limit_ms(spec, encoder, limits)
    return [
        _limited(
            {
                "encoder": spec,
                "batch": encoder.batch_size,
                "settings": s.label(),
                "ms_per_image": 1000.0 * statistics.median(r) / len(images),
                "same_keys": same[s],
            },
            r,
            len(images),
            per_image,
        )
        for s, r in runs.items()
    ]


def bench_codec_and_query(
    codec: PostureCodec, postures: np.ndarray, rules: Sequence[str], t: int, repeats: int
) -> dict[str, Any]:
    """ms of H on one posture, G on one latent, and one memory read at t pairs per rule."""
    reps = max(20, 10 * repeats)
    latents = codec.encode(postures)
    value_ms, _ = median_ms(lambda: codec.encode(postures[:1]), reps)
    decode_ms, _ = median_ms(lambda: codec.decode(latents[:1]), reps)
    rng = np.random.default_rng(0)
    keys = rng.standard_normal((t + 1, 384)).astype(np.float32)
    query = []
    for rule in rules:
        memory = AssociativeMemory(384, codec.latent_dim, rule=rule, d=0.05 if rule != "dot" else "sqrt", capacity=t)
        for k in keys[:-1]:
            memory.add(k, rng.uniform(-1, 1, codec.latent_dim))
        memory.query(keys[-1])
        ms, _ = median_ms(lambda m=memory: m.query(keys[-1]), reps)
        query.append({"rule": rule, "t": t, "dim": 384, "ms": ms})
    return {"value_ms": value_ms, "decode_ms": decode_ms, "query": query}


def bench_phase1(
    bodies: Sequence[str],
    encoders: Mapping[str, ImageEncoder],
    workers: Sequence[int],
    codec: PostureCodec,
    frames: int,
    limits: dict[str, float],
    repeats: int,
    pools: Mapping[tuple[str, int], RenderWorkers] | None = None,
) -> list[dict[str, Any]]:
    """Phase 1 end to end (babbling, rendering, encoding, H, the memory's decision) per body, encoder and
    render-worker count: frames a second and the ratio to the limit for the frames encoded.

    ``pools``: running render pools by (body, worker count), used (as ``run`` uses its pool) instead of
    starting workers inside the timed phase."""
    settings = [(b, e, w) for b in bodies for e in encoders for w in workers]
    runs: dict[tuple[str, str, int], list[float]] = {key: [] for key in settings}
    seen: dict[tuple[str, str, int], int] = {}
    for _ in range(repeats):
        for body_name, spec, n_workers in settings:
            encoder = encoders[spec]
            body = make_body(body_name, Appearance(), Camera(mirror=True))
            memory = AssociativeMemory(encoder.dim, codec.latent_dim, rule="cosine", d=0.05, capacity=frames + 1)
            try:
                record = run_phase1(
                    body,
                    encoder,
                    codec,
                    memory,
                    policy=BabblingPolicy(GoalChooser(codec, np.random.default_rng(0)), step_deg=3.0),
                    max_frames=frames,
                    render_workers=(pools or {}).get((body_name, n_workers), n_workers),
                    backend=body_name,
                )
            finally:
                body.close()
            runs[body_name, spec, n_workers].append(record.seconds)
            seen[body_name, spec, n_workers] = len(record.kept)
    rows = []
    for (b, e, w), r in runs.items():
        n = seen[b, e, w]
        row = {"body": b, "encoder": e, "render_workers": w, "frames": n, "frames_per_s": n / statistics.median(r)}
        row["runs_frames_per_s"] = [n / s for s in r]
        rows.append(_limited(row, r, n, limit_ms(e, encoders[e], limits)[1]))
    return rows


def bench_phase2(
    bodies: Sequence[str],
    encoders: Mapping[str, ImageEncoder],
    workers: Sequence[int],
    postures: np.ndarray,
    limits: dict[str, float],
    repeats: int,
    pools: Mapping[tuple[str, int], RenderWorkers] | None = None,
) -> list[dict[str, Any]]:
    """Phase 2's twin (rendering and encoding each test posture) per body, encoder and render-worker count
    (``pools`` as for :func:`bench_phase1`)."""
    settings = [(b, e, w) for b in bodies for e in encoders for w in workers]
    runs: dict[tuple[str, str, int], list[float]] = {key: [] for key in settings}
    for _ in range(repeats):
        for body_name, spec, n_workers in settings:
            twin = make_body(body_name, Appearance(), Camera())
            try:
                start = time.perf_counter()
                workers = (pools or {}).get((body_name, n_workers), n_workers)
                twin_keys(twin, postures, encoders[spec], render_workers=workers, backend=body_name)
                runs[body_name, spec, n_workers].append(time.perf_counter() - start)
            finally:
                twin.close()
    rows = []
    for (b, e, w), r in runs.items():
        row = {"body": b, "encoder": e, "render_workers": w, "postures": len(postures)}
        row |= {"postures_per_s": len(postures) / statistics.median(r), "runs_s": r}
        rows.append(_limited(row, r, len(postures), limit_ms(e, encoders[e], limits)[1]))
    return rows


def bench_run(
    preset: str, overrides: dict[str, Any], workers: int, limits: dict[str, float], encoder: ImageEncoder
) -> dict[str, Any]:
    """One whole ``run`` of ``preset`` (without the key cache, into a temporary folder): its phases and wall
    clock, each with the ratio to the limit for the images it encoded."""
    from mirror_imitation.apps.run.batch import run_experiment
    from mirror_imitation.experiment.config import ExperimentConfig

    config = ExperimentConfig.from_preset(preset, **overrides)
    spec = config.perception.encoder
    per_image = limit_ms(spec, encoder, limits)[1]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        result = run_experiment(config, Path(tmp) / "run", progress=False, render_workers=workers)
        wall = time.perf_counter() - start
    metrics = result.metrics()  # every frame is one image encoded (a flipped view is one too)
    frames, shown = int(metrics["frames"]), result.n_postures + len(metrics["errors_showcase_percent"])
    s1, s2 = float(metrics["seconds_phase1"]), float(metrics["seconds_phase2"])
    return {
        "preset": preset,
        "overrides": overrides,
        "encoder": spec,
        "render_workers": workers,
        "frames": frames,
        "twin_postures": shown,
        "limit_ms": per_image,
        "phase1_s": s1,
        "phase1_frames_per_s": frames / s1,
        "phase1_ratio_to_limit": ratio(s1, frames, per_image),
        "phase2_s": s2,
        "phase2_postures_per_s": shown / s2,
        "phase2_ratio_to_limit": ratio(s2, shown, per_image),
        "wall_s": wall,
        "ratio_to_limit": ratio(wall, frames + shown, per_image),
        "nmae_percent": metrics["nmae_percent"],
    }


def start_pools(bodies: Sequence[str], workers: Sequence[int]) -> dict[tuple[str, int], RenderWorkers]:
    """A running render pool per (body, worker count > 0), every worker started with the mirror's and the
    twin's bodies built (as ``run`` starts its pool before the pipeline); close each when done."""
    pools: dict[tuple[str, int], RenderWorkers] = {}
    try:
        for name in bodies:
            views = [make_body(name, Appearance(), Camera(mirror=True)), make_body(name, Appearance(), Camera())]
            try:
                for n in sorted({w for w in workers if w > 0}):
                    pools[name, n] = pool = RenderWorkers(n, name)
                    for body in views:
                        pool.view_of(body)
                    pool.wait()
            finally:
                for body in views:
                    body.close()
    except BaseException:
        for pool in pools.values():
            pool.close()
        raise
    return pools


def overlap_bound(
    render_row: Mapping[str, Any], encode_row: Mapping[str, Any], workers: int, cores: int
) -> float | None:
    """The best ``ratio_to_limit`` a phase can reach with these stage costs (``None`` if not counted).

    Without a worker the render and the encode take turns: (render + encode)
    wall time. With ``workers`` they overlap, so a frame takes at least the
    encoder's wall time, the render's wall time over the workers, and the CPU
    time both need over the ``cores``.
    """
    limit = encode_row.get("limit_ms")
    if not limit:
        return None
    render, encode = float(render_row["ms_per_frame"]), float(encode_row["ms_per_image"])
    if workers == 0:
        return (render + encode) / limit
    cpu = float(render_row["cpu_ms_per_frame"]) + float(encode_row["cpu_ms_per_image"])
    return max(encode, render / workers, cpu / cores) / limit
