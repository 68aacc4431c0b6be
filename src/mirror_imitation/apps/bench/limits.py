"""The compute limit of this machine and the work of an encoder: what ``bench`` divides measured times by.

The limit is the best rate at which onnxruntime multiplies matrices here
(fp32, and the same product dynamically quantised to int8): the kernels the
ViT runs. An encoder's work is its multiply-adds, counted from the ViT's
shape, so the time the limit allows for n images is n x 2 GMAC / rate. A
stage's ``ratio_to_limit`` is its measured time over that time for the
images it encoded: 1 would be an encoder that does nothing but its matrix
products at the best rate, and a stage that does nothing else.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mirror_imitation.perception import ImageEncoder
from mirror_imitation.perception.quantized import quiet_root_warnings

VIT_S14 = (14, 12, 384)
"""(patch size, blocks, width) of the ViT-S/14 the DINOv2 encoders run."""

VIT_ENCODERS = ("dinov2-vits14", "dinov2-vits14-int8", "random-vit")
"""Encoder names whose work is a ViT-S/14's (``dinov2-vits14:N`` runs N of its blocks)."""

INT8_ENCODERS = ("dinov2-vits14-int8",)
"""Encoders whose matrix products run in int8 (their limit is the int8 product)."""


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


def median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """The median and every run of ``repeats`` calls of ``fn``, in ms."""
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
            best = min(median_ms(lambda s=session: s.run(None, {"x": x}), 5 * repeats)[1])
            out[key] = flop / (best / 1000.0) / 1e9
    a = np.random.default_rng(2).standard_normal((n, n)).astype(np.float32)
    a @ x
    best = min(median_ms(lambda: a @ x, 5 * repeats)[1])
    out["numpy_sgemm_gflops"] = flop / (best / 1000.0) / 1e9
    return out


def vit_shape(spec: str) -> tuple[int, int, int] | None:
    """(patch, blocks, width) of the ViT an encoder spec runs, or ``None`` if its work is not counted."""
    name, _, arg = spec.partition(":")
    if name not in VIT_ENCODERS:
        return None
    patch, blocks, width = VIT_S14
    return patch, int(arg) if name == "dinov2-vits14" and arg.isdigit() else blocks, width


def limit_ms(spec: str, encoder: ImageEncoder, limits: dict[str, float]) -> tuple[float | None, float | None]:
    """(GMAC, ms an image the compute limit allows) of an encoder, or (None, None) if its work is not counted."""
    shape = vit_shape(spec)
    if shape is None:
        return None, None
    size = int(getattr(encoder, "size", (224, 224))[0])
    gmac = vit_gmac(size, *shape)
    rate = limits["ort_int8_gops"] if spec.partition(":")[0] in INT8_ENCODERS else limits["ort_fp32_gflops"]
    return gmac, 2e3 * gmac / rate


def ratio(seconds: float, images: int, per_image_ms: float | None) -> float | None:
    """Measured ``seconds`` over the time the limit allows for ``images`` (``None`` if the work is not counted)."""
    if per_image_ms is None or images == 0:
        return None
    return seconds / (images * per_image_ms / 1000.0)


RATIO_FIELDS = (
    "ratio_to_limit",
    "best_ratio_to_limit",
    "bound_ratio",
    "phase1_ratio_to_limit",
    "phase2_ratio_to_limit",
)
"""The fields of a bench row that are measured over the limit's time (so scale with the rate)."""


def best_limits(samples: list[dict[str, float]]) -> dict[str, float]:
    """The best of each rate over several samples of :func:`measure_limits`, with every sample kept.

    A shared machine's matrix-product rate drifts (by half in one session
    here), so the limit is sampled at the start, middle and end of a bench
    and the best sample is the limit: a ratio to it is never flattered by a
    sample taken in a slow moment.
    """
    out = dict(samples[0])
    for key in ("ort_fp32_gflops", "ort_int8_gops", "numpy_sgemm_gflops"):
        out[key] = max(s[key] for s in samples)
        out[f"samples_{key}"] = [s[key] for s in samples]  # type: ignore[assignment]
    return out


def rescale_to(rows: list[dict[str, object]], first: dict[str, float], best: dict[str, float]) -> None:
    """Restate ``rows`` (measured against the ``first`` limit sample) against the ``best`` one, in place."""
    for row in rows:
        spec, per_image = row.get("encoder"), row.get("limit_ms")
        if not isinstance(spec, str) or not isinstance(per_image, float):
            continue
        key = "ort_int8_gops" if spec.partition(":")[0] in INT8_ENCODERS else "ort_fp32_gflops"
        factor = best[key] / first[key]
        row["limit_ms"] = per_image / factor
        for field in RATIO_FIELDS:
            value = row.get(field)
            if isinstance(value, float):
                row[field] = value * factor
