"""``mirror-imitation bench``: where the time of the experiment goes on this machine, and how far from the limit.

One call of :func:`run_bench` measures, side by side in one process so that
a background load hits every option alike (options are timed interleaved,
round after round, and the median of the rounds is kept):

- the compute limit of this machine as the encoders' runtime reaches it (see
  :mod:`~mirror_imitation.apps.bench.limits`), sampled at the start, middle
  and end; the best sample is the limit every ratio is stated against (the
  rate drifts on a shared machine), and every sample is kept;
- ``render``: milliseconds a frame for each body backend;
- ``encode``: milliseconds an image for each encoder at each batch size,
  with the ViT's multiply-adds and the ratio to the limit;
- ``sessions``: the first ONNX encoder under other onnxruntime settings
  (threads, graph optimisation, memory arena, execution mode, spinning);
- ``value`` / ``decode``: the posture codec H and G; ``query``: one memory read per rule;
- ``phase1``: phase 1 end to end for each body, encoder and number of render
  workers (a pool started beforehand, as ``run`` starts one): frames a
  second, ``ratio_to_limit`` and ``bound_ratio``, the best ratio the measured
  render and encode times allow (:func:`~.stages.overlap_bound`);
- ``phase2``: the twin's images rendered and encoded, likewise;
- ``run``: one whole ``run`` of a preset (no key cache): its phase 1, phase 2
  and wall clock, each with ``ratio_to_limit``;
- ``focus``: each focus's fit and milliseconds a frame, and (``focus_iou``
  scenes) its mask IoU against the renderer's (see :mod:`mirror_imitation.apps.bench.foci`).

By default every installed body backend and every encoder (each registered
one that takes no argument, and each a preset names) is measured, so one
command shows the best figure. The machine's load (``os.getloadavg``) is
recorded before and after, since the numbers mean little without it.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mirror_imitation import __version__, fileio
from mirror_imitation.apps.bench import stages
from mirror_imitation.apps.bench.config import BenchConfig
from mirror_imitation.apps.bench.foci import bench_foci, focus_lines, iou_table
from mirror_imitation.apps.bench.limits import best_limits, measure_limits, rescale_to
from mirror_imitation.perception import ImageEncoder, make_encoder
from mirror_imitation.perception.vit_onnx import OnnxEncoder
from mirror_imitation.posture.codec import PostureCodec


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    versions = {}
    for dist in ("onnxruntime", "numpy", "pybullet", "mujoco"):
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "mirror_imitation": __version__,
        "versions": versions,
        "load_before": list(os.getloadavg()),
    }


@dataclass
class BenchResult:
    """Everything one ``bench`` measured (see the module doc); :meth:`to_dict` is the JSON written."""

    config: BenchConfig
    machine: dict[str, Any]
    limits: dict[str, float]
    stages: dict[str, Any]
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        codec = self.stages["codec"]
        rest = {k: v for k, v in self.stages.items() if k != "codec"}
        return {
            "config": asdict(self.config),
            "machine": self.machine,
            "limits": self.limits,
            **rest,
            "value_ms": codec["value_ms"],
            "decode_ms": codec["decode_ms"],
            "query": codec["query"],
            "seconds": self.seconds,
            "notes": self.notes,
        }


def _encoders(config: BenchConfig, batch: int, notes: list[str]) -> dict[str, ImageEncoder]:
    """Each encoder of ``config`` built once at ``batch`` (one that cannot be built here is noted and left out)."""
    built = {}
    for spec in config.encoders:
        try:
            built[spec] = make_encoder(spec, pooling=config.pooling, batch_size=batch)
        except (ModuleNotFoundError, FileNotFoundError) as err:
            notes.append(f"encoder {spec} left out: {err}")
    if not built:
        raise ValueError(f"none of the encoders {', '.join(config.encoders)} can be built here")
    return built


def run_bench(config: BenchConfig, log: Callable[[str], None] | None = None) -> BenchResult:
    """Measure every stage for every option of ``config`` (see the module doc)."""
    say = log or (lambda _msg: None)
    start = time.perf_counter()
    config = config.resolved()
    info, notes = machine(), []
    say("measuring the compute limit (matrix products)")
    samples = [measure_limits(config.gemm_size, config.repeats)]
    limits = samples[0]  # the stages divide by the first sample; all are restated against the best at the end
    postures = stages.random_postures(config.images)
    say(f"rendering ({', '.join(config.bodies)})")
    render, images = stages.bench_render(config.bodies, postures, config.repeats)
    warm = _encoders(config, 8, notes)  # built once, shared by the stages after the encode one
    say(f"encoding ({', '.join(warm)})")
    by_batch = {(spec, batch): warm[spec] if batch == 8 else None for spec in warm for batch in config.batch_sizes}
    built = {
        key: enc or make_encoder(key[0], pooling=config.pooling, batch_size=key[1]) for key, enc in by_batch.items()
    }
    for encoder in built.values():
        encoder.encode(images[:1])
    out: dict[str, Any] = {"render": render, "encode": stages.bench_encode(built, images, limits, config.repeats)}
    onnx = [spec for spec, enc in warm.items() if isinstance(enc, OnnxEncoder) and "int8" not in spec]
    if onnx:
        say(f"onnxruntime settings ({onnx[0]})")
        out["sessions"] = stages.bench_sessions(onnx[0], warm[onnx[0]], images, limits, config.repeats)  # type: ignore[arg-type]
    samples.append(measure_limits(config.gemm_size, config.repeats))
    codec = PostureCodec.default()
    say("posture codec and memory")
    out["codec"] = stages.bench_codec_and_query(codec, postures, config.rules, config.t, config.repeats)
    say("phase 1 end to end")
    pools = stages.start_pools(config.bodies, config.workers)
    try:
        out["phase1"] = stages.bench_phase1(
            config.bodies, warm, config.workers, codec, config.frames, limits, config.repeats, pools
        )
        say("phase 2: the twin rendered and encoded")
        twin = stages.random_postures(config.twin_postures, seed=1)
        out["phase2"] = stages.bench_phase2(config.bodies, warm, config.workers, twin, limits, config.repeats, pools)
    finally:
        for pool in pools.values():
            pool.close()
    _add_bounds(out, int(info["cpus"] or 1))
    if config.run_preset is not None:
        say(f"a whole run of {config.run_preset}")
        out["run"] = _whole_run(config, limits, warm)
    say("the compute limit again")
    samples.append(measure_limits(config.gemm_size, config.repeats))
    limits = best_limits(samples)
    for rows in out.values():
        if isinstance(rows, list):
            rescale_to(rows, samples[0], limits)
        elif isinstance(rows, dict):
            rescale_to([rows], samples[0], limits)
    say("foci")
    out["focus"] = bench_foci(config.foci, images, config.repeats)
    foci = [f for f in config.foci if f != "none"] + ["none"]
    out["focus_iou"] = iou_table(foci, config.focus_iou) if config.focus_iou else []
    info["load_after"] = list(os.getloadavg())
    return BenchResult(config, info, limits, out, time.perf_counter() - start, notes)


def _add_bounds(out: dict[str, Any], cores: int) -> None:
    """Each phase row's ``bound_ratio``: the best ratio its measured render and encode allow (the encode at the
    phases' batch of 8, else at the largest batch measured)."""
    renders = {r["body"]: r for r in out["render"]}
    encodes: dict[str, dict[str, Any]] = {}
    for r in sorted(out["encode"], key=lambda r: (r["batch"] == 8, r["batch"])):
        encodes[r["encoder"]] = r
    for row in out["phase1"] + out["phase2"]:
        render, encode = renders.get(row["body"]), encodes.get(row["encoder"])
        bound = (
            None
            if render is None or encode is None
            else stages.overlap_bound(render, encode, row["render_workers"], cores)
        )
        row["bound_ratio"] = bound


def _whole_run(config: BenchConfig, limits: dict[str, float], warm: dict[str, ImageEncoder]) -> dict[str, Any]:
    from mirror_imitation.experiment.config import ExperimentConfig

    preset = str(config.run_preset)
    spec = ExperimentConfig.from_preset(preset, **config.run_settings()).perception.encoder
    encoder = warm.get(spec) or make_encoder(spec)
    return stages.bench_run(preset, config.run_settings(), config.run_workers, limits, encoder)


def _ratio(value: float | None) -> str:
    return "" if value is None else f"  {value:.2f}x limit"


def _samples(limits: dict[str, Any], key: str) -> str:
    samples = limits.get(f"samples_{key}", [])
    return f" (best of {', '.join(f'{v:.0f}' for v in samples)})" if len(samples) > 1 else ""


def _bound(value: float | None) -> str:
    return "" if value is None else f" (bound {value:.2f}x)"


def table(result: BenchResult) -> str:
    """The result as a few lines of text for the terminal."""
    m, lim, st = result.machine, result.limits, result.stages
    lines = [
        f"load {m['load_before'][0]:.2f} -> {m['load_after'][0]:.2f} on {m['cpus']} cpus; "
        f"limit: onnxruntime fp32 {lim['ort_fp32_gflops']:.0f} GFLOP/s{_samples(lim, 'ort_fp32_gflops')}, "
        f"int8 {lim['ort_int8_gops']:.0f} GOP/s, "
        f"numpy sgemm {lim['numpy_sgemm_gflops']:.0f} GFLOP/s"
    ]
    lines += [
        f"render  {r['body']:<28} {r['ms_per_frame']:7.1f} ms/frame ({r['cpu_ms_per_frame']:.1f} ms of CPU)"
        for r in st["render"]
    ]
    for r in st["encode"]:
        at = "" if r["limit_ms"] is None else f" ({r['limit_ms']:.1f} ms)"
        lines.append(
            f"encode  {r['encoder']:<20} batch {r['batch']:<3} {r['ms_per_image']:7.1f} ms/image"
            + _ratio(r["ratio_to_limit"])
            + at
        )
    for r in st.get("sessions", []):
        same = "" if r["same_keys"] else "  (keys differ)"
        lines.append(
            f"session {r['settings']:<48} {r['ms_per_image']:7.1f} ms/image{_ratio(r['ratio_to_limit'])}{same}"
        )
    codec = st["codec"]
    lines.append(f"value   {codec['value_ms']:.3f} ms   decode {codec['decode_ms']:.3f} ms")
    lines += [f"query   {q['rule']:<8} t={q['t']:<5} {q['ms']:.3f} ms" for q in codec["query"]]
    for r in st["phase1"]:
        lines.append(
            f"phase 1 {r['body']:<14} {r['encoder']:<20} workers {r['render_workers']}  "
            f"{r['frames_per_s']:6.2f} frames/s{_ratio(r['ratio_to_limit'])}{_bound(r.get('bound_ratio'))}"
        )
    for r in st["phase2"]:
        lines.append(
            f"phase 2 {r['body']:<14} {r['encoder']:<20} workers {r['render_workers']}  "
            f"{r['postures_per_s']:6.2f} postures/s{_ratio(r['ratio_to_limit'])}{_bound(r.get('bound_ratio'))}"
        )
    if "run" in st:
        r = st["run"]
        lines.append(
            f"run     {r['preset']} ({r['encoder']}, workers {r['render_workers']}): phase 1 {r['phase1_s']:.1f} s"
            f"{_ratio(r['phase1_ratio_to_limit'])}, phase 2 {r['phase2_s']:.1f} s{_ratio(r['phase2_ratio_to_limit'])}, "
            f"whole {r['wall_s']:.1f} s{_ratio(r['ratio_to_limit'])}"
        )
    lines += focus_lines(st.get("focus", []), st.get("focus_iou", []))
    lines += [f"note    {n}" for n in result.notes]
    return "\n".join(lines)


def write_bench(result: BenchResult, out: str | Path) -> Path:
    """Write the result as JSON (atomically) and return the path."""
    path = Path(out)
    fileio.write_json(path, result.to_dict())
    return path
