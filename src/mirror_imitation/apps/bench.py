"""``mirror-imitation bench``: where the time of the experiment goes on this machine, and how far from the limit.

One call of :func:`run_bench` measures, side by side in one process so that
a background load hits every option alike (options are timed interleaved,
round after round, and the median of the rounds is kept):

- the compute limit of this machine as the encoders' runtime reaches it: an
  fp32 matrix product in onnxruntime (the same kernels the ViT runs) and, for
  the int8 encoder, the same product dynamically quantised; numpy's sgemm
  is reported beside them;
- ``render``: milliseconds a frame for each body backend;
- ``encode``: milliseconds an image for each encoder option at each batch
  size, with the work of a ViT-S/14 (multiply-adds counted from its shape) and
  the ratio of the measured time to the time the limit would allow (of the
  median round, and of the best round: the limit is a best too, so under a
  background load the best ratio is the like-for-like one);
- ``value`` / ``decode``: the posture codec H and G on one posture / latent;
- ``query``: one memory read A(q) at t pairs for each association rule;
- ``phase1``: frames a second of phase 1 end to end (babbling, rendering,
  encoding, H, the memory's decision) for each backend, encoder and number of
  render workers.

The machine's load (``os.getloadavg``) is recorded before and after, since
the numbers mean little without it.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import __version__, fileio
from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser
from mirror_imitation.experiment.phase1 import run_phase1
from mirror_imitation.perception import ImageEncoder, make_encoder
from mirror_imitation.perception.quantized import quiet_root_warnings
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import make_body
from mirror_imitation.sim.scene import Appearance, Camera

VIT_SHAPES: dict[str, tuple[int, int, int]] = {
    "dinov2-vits14": (14, 12, 384),
    "dinov2-vits14-int8": (14, 12, 384),
    "random-vit": (14, 12, 384),
}
"""Encoder name -> (patch size, blocks, width) of its ViT, to count its multiply-adds."""

INT8_ENCODERS = ("dinov2-vits14-int8",)
"""Encoders whose matrix products run in int8 (their limit is the int8 product)."""


@dataclass(frozen=True)
class BenchConfig:
    """What ``bench`` measures: the options to compare and how long to measure each."""

    bodies: tuple[str, ...] = ("pybullet-icub",)
    encoders: tuple[str, ...] = ("dinov2-vits14", "dinov2-vits14-int8")
    batch_sizes: tuple[int, ...] = (1, 8)
    workers: tuple[int, ...] = (0, 1)
    pooling: str = "cls"
    images: int = 8
    frames: int = 48
    repeats: int = 3
    rules: tuple[str, ...] = ("dot", "cosine")
    t: int = 100
    gemm_size: int = 768

    def __post_init__(self) -> None:
        for name in ("images", "frames", "repeats", "t", "gemm_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"bench {name} must be a positive integer, got {value!r}")
        if not self.bodies or not self.encoders or not self.batch_sizes or not self.workers:
            raise ValueError("bench needs at least one body, encoder, batch size and worker count")
        if any(b < 1 for b in self.batch_sizes) or any(w < 0 for w in self.workers):
            raise ValueError("batch sizes must be >= 1 and worker counts >= 0")


def vit_gmac(size: int, patch: int = 14, blocks: int = 12, width: int = 384, mlp_ratio: int = 4) -> float:
    """Multiply-adds (in 10^9) of a ViT on a ``size`` x ``size`` image: patch embedding and ``blocks`` blocks.

    A block on T tokens of width D costs T (4 + 2 mlp_ratio) D^2 for its
    projections and 2 T^2 D for attention; ViT-S/14 at 224 (T = 257) is about 6.1.
    """
    patches = (size // patch) ** 2
    tokens = patches + 1
    embed = patches * 3 * patch * patch * width
    block = tokens * (4 + 2 * mlp_ratio) * width * width + 2 * tokens * tokens * width
    return (embed + blocks * block) / 1e9


def _median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(runs), runs


def _matmul_model(n: int, path: Path) -> None:
    """An ONNX graph Y = X W with X, W (n, n) float32 (W a constant), saved to ``path``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    weight = np.random.default_rng(0).standard_normal((n, n)).astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["x", "w"], ["y"])],
        "gemm",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [n, n])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [n, n])],
        [numpy_helper.from_array(weight, "w")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))


def measure_limits(n: int, repeats: int) -> dict[str, float]:
    """This machine's best matrix-product rates now: onnxruntime fp32 and int8 (GOP/s) and numpy sgemm."""
    import tempfile

    import onnxruntime as ort
    from onnxruntime.quantization import QuantType, quantize_dynamic

    x = np.random.default_rng(1).standard_normal((n, n)).astype(np.float32)
    flop = 2.0 * n**3
    out: dict[str, float] = {"gemm_size": float(n)}
    with tempfile.TemporaryDirectory() as tmp:
        fp32, int8 = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        _matmul_model(n, fp32)
        with quiet_root_warnings():
            quantize_dynamic(str(fp32), str(int8), weight_type=QuantType.QInt8)
        options = ort.SessionOptions()
        options.log_severity_level = 3
        for key, path in (("ort_fp32_gflops", fp32), ("ort_int8_gops", int8)):
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            session.run(None, {"x": x})
            best = min(_median_ms(lambda s=session: s.run(None, {"x": x}), 5 * repeats)[1])
            out[key] = flop / (best / 1000.0) / 1e9
    a = np.random.default_rng(2).standard_normal((n, n)).astype(np.float32)
    a @ x
    best = min(_median_ms(lambda: a @ x, 5 * repeats)[1])
    out["numpy_sgemm_gflops"] = flop / (best / 1000.0) / 1e9
    return out


def random_postures(n: int, seed: int = 0) -> np.ndarray:
    """``n`` postures uniform in the paper's ranges (wrist_prosup at 0, as in babbling)."""
    rng = np.random.default_rng(seed)
    postures = rng.uniform(PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1], size=(n, len(PAPER_RANGES_DEG)))
    postures[:, [4, 9]] = 0.0
    return postures


def bench_render(config: BenchConfig, postures: np.ndarray) -> tuple[list[dict[str, Any]], np.ndarray]:
    """ms a frame per body backend (mirror camera), interleaved; also the first backend's images."""
    bodies = {name: make_body(name, Appearance(), Camera(mirror=True)) for name in config.bodies}
    runs: dict[str, list[float]] = {name: [] for name in bodies}
    images: list[np.ndarray] = []
    try:
        first = next(iter(bodies.values()))
        for p in postures:
            first.set_posture(p)
            images.append(first.render())
        for _ in range(config.repeats):
            for name, body in bodies.items():

                def frames(body: Any = body) -> None:
                    for p in postures:
                        body.set_posture(p)
                        body.render()

                runs[name].append(_median_ms(frames, 1)[0] / len(postures))
    finally:
        for body in bodies.values():
            body.close()
    rows = [{"body": n, "ms_per_frame": statistics.median(r), "runs_ms": r} for n, r in runs.items()]
    return rows, np.stack(images)


def _limit_ms(spec: str, encoder: ImageEncoder, limits: dict[str, float]) -> tuple[float | None, float | None]:
    """(GMAC, ms the compute limit allows) of an encoder, or (None, None) if its work is not counted."""
    if spec not in VIT_SHAPES:
        return None, None
    patch, blocks, width = VIT_SHAPES[spec]
    size = int(getattr(encoder, "size", (224, 224))[0])
    gmac = vit_gmac(size, patch, blocks, width)
    rate = limits["ort_int8_gops"] if spec in INT8_ENCODERS else limits["ort_fp32_gflops"]
    return gmac, 2e3 * gmac / rate


def bench_encode(config: BenchConfig, images: np.ndarray, limits: dict[str, float]) -> list[dict[str, Any]]:
    """ms an image per encoder and batch size (interleaved rounds), with the ratio to the compute limit."""
    settings = [(spec, batch) for spec in config.encoders for batch in config.batch_sizes]
    encoders = {key: make_encoder(key[0], pooling=config.pooling, batch_size=key[1]) for key in settings}
    for encoder in encoders.values():
        encoder.encode(images[:1])
    runs: dict[tuple[str, int], list[float]] = {key: [] for key in settings}
    for _ in range(config.repeats):
        for key, encoder in encoders.items():
            runs[key].append(_median_ms(lambda e=encoder: e.encode(images), 1)[0] / len(images))
    rows = []
    for (spec, batch), r in runs.items():
        gmac, limit = _limit_ms(spec, encoders[spec, batch], limits)
        ms = statistics.median(r)
        rows.append(
            {
                "encoder": spec,
                "name": encoders[spec, batch].name,
                "batch": batch,
                "runs_per_call": int(getattr(encoders[spec, batch], "batch_size", batch)),
                "ms_per_image": ms,
                "runs_ms": r,
                "gmac": gmac,
                "limit_ms": limit,
                "ratio_to_limit": None if limit is None else ms / limit,
                "best_ms_per_image": min(r),
                "best_ratio_to_limit": None if limit is None else min(r) / limit,
            }
        )
    return rows


def bench_codec_and_query(config: BenchConfig, codec: PostureCodec, postures: np.ndarray) -> dict[str, Any]:
    """ms of H on one posture, G on one latent, and one memory read at t pairs per rule."""
    reps = max(20, 10 * config.repeats)
    latents = codec.encode(postures)
    value_ms, _ = _median_ms(lambda: codec.encode(postures[:1]), reps)
    decode_ms, _ = _median_ms(lambda: codec.decode(latents[:1]), reps)
    rng = np.random.default_rng(0)
    keys = rng.standard_normal((config.t + 1, 384)).astype(np.float32)
    query = []
    for rule in config.rules:
        memory = AssociativeMemory(
            384, codec.latent_dim, rule=rule, d=0.05 if rule != "dot" else "sqrt", capacity=config.t
        )
        for k in keys[:-1]:
            memory.add(k, rng.uniform(-1, 1, codec.latent_dim))
        memory.query(keys[-1])
        ms, _ = _median_ms(lambda m=memory: m.query(keys[-1]), reps)
        query.append({"rule": rule, "t": config.t, "dim": 384, "ms": ms})
    return {"value_ms": value_ms, "decode_ms": decode_ms, "query": query}


def bench_phase1(config: BenchConfig, codec: PostureCodec) -> list[dict[str, Any]]:
    """Frames a second of phase 1 end to end per backend, encoder and render-worker count (interleaved)."""
    settings = [(b, e, w) for b in config.bodies for e in config.encoders for w in config.workers]
    encoders = {e: make_encoder(e, pooling=config.pooling, batch_size=8) for e in config.encoders}
    runs: dict[tuple[str, str, int], list[float]] = {key: [] for key in settings}
    for _ in range(config.repeats):
        for body_name, spec, workers in settings:
            encoder = encoders[spec]
            body = make_body(body_name, Appearance(), Camera(mirror=True))
            memory = AssociativeMemory(encoder.dim, codec.latent_dim, rule="cosine", d=0.05, capacity=config.frames + 1)
            try:
                record = run_phase1(
                    body,
                    encoder,
                    codec,
                    memory,
                    policy=BabblingPolicy(GoalChooser(codec, np.random.default_rng(0)), step_deg=3.0),
                    max_frames=config.frames,
                    render_workers=workers,
                    backend=body_name,
                )
            finally:
                body.close()
            runs[body_name, spec, workers].append(len(record.kept) / record.seconds)
    return [
        {"body": b, "encoder": e, "render_workers": w, "frames": config.frames, "frames_per_s": statistics.median(r)}
        | {"runs_frames_per_s": r}
        for (b, e, w), r in runs.items()
    ]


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
    render: list[dict[str, Any]]
    encode: list[dict[str, Any]]
    codec: dict[str, Any]
    phase1: list[dict[str, Any]]
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {
            "config": asdict(self.config),
            "machine": self.machine,
            "limits": self.limits,
            "render": self.render,
            "encode": self.encode,
            "value_ms": self.codec["value_ms"],
            "decode_ms": self.codec["decode_ms"],
            "query": self.codec["query"],
            "phase1": self.phase1,
            "seconds": self.seconds,
        }


def run_bench(config: BenchConfig, log: Callable[[str], None] | None = None) -> BenchResult:
    """Measure every stage for every option of ``config`` (see the module doc)."""
    say = log or (lambda _msg: None)
    start = time.perf_counter()
    info = machine()
    say("measuring the compute limit (matrix products)")
    limits = measure_limits(config.gemm_size, config.repeats)
    postures = random_postures(config.images)
    say("rendering")
    render, images = bench_render(config, postures)
    say("encoding")
    encode = bench_encode(config, images, limits)
    codec = PostureCodec.default()
    say("posture codec and memory")
    codec_rows = bench_codec_and_query(config, codec, postures)
    say("phase 1 end to end")
    phase1 = bench_phase1(config, codec)
    info["load_after"] = list(os.getloadavg())
    return BenchResult(config, info, limits, render, encode, codec_rows, phase1, time.perf_counter() - start)


def table(result: BenchResult) -> str:
    """The result as a few lines of text for the terminal."""
    m, lim = result.machine, result.limits
    lines = [
        f"load {m['load_before'][0]:.2f} -> {m['load_after'][0]:.2f} on {m['cpus']} cpus; "
        f"limit: onnxruntime fp32 {lim['ort_fp32_gflops']:.0f} GFLOP/s, int8 {lim['ort_int8_gops']:.0f} GOP/s, "
        f"numpy sgemm {lim['numpy_sgemm_gflops']:.0f} GFLOP/s"
    ]
    lines += [f"render  {r['body']:<28} {r['ms_per_frame']:7.1f} ms/frame" for r in result.render]
    for r in result.encode:
        ratio = "" if r["ratio_to_limit"] is None else f"  {r['ratio_to_limit']:.2f}x limit ({r['limit_ms']:.1f} ms)"
        lines.append(f"encode  {r['encoder']:<20} batch {r['batch']:<3} {r['ms_per_image']:7.1f} ms/image{ratio}")
    lines.append(f"value   {result.codec['value_ms']:.3f} ms   decode {result.codec['decode_ms']:.3f} ms")
    lines += [f"query   {q['rule']:<8} t={q['t']:<5} {q['ms']:.3f} ms" for q in result.codec["query"]]
    lines += [
        f"phase 1 {r['body']:<14} {r['encoder']:<20} workers {r['render_workers']}  {r['frames_per_s']:6.2f} frames/s"
        for r in result.phase1
    ]
    return "\n".join(lines)


def write_bench(result: BenchResult, out: str | Path) -> Path:
    """Write the result as JSON (atomically) and return the path."""
    path = Path(out)
    fileio.write_json(path, result.to_dict())
    return path


def parse_list(text: str, cast: Callable[[str], Any] = str) -> tuple[Any, ...]:
    """``"a,b"`` -> ``("a", "b")`` (each item through ``cast``)."""
    items = tuple(cast(p.strip()) for p in text.split(",") if p.strip())
    if not items:
        raise ValueError(f"expected a comma-separated list, got {text!r}")
    return items


def options_from_lists(
    values: dict[str, str | None], ints: Sequence[str] = ("batch_sizes", "workers")
) -> dict[str, Any]:
    """Command-line list options (comma-separated strings, None = default) as BenchConfig fields."""
    return {k: parse_list(v, int if k in ints else str) for k, v in values.items() if v is not None}
