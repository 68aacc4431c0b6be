"""Poolings: how a vision transformer's tokens (N, T, D) become one feature vector per image.

Token 0 is the CLS token; the others are the patch tokens of a square grid.
A pooling spec is ``name[:arg]`` (``grid:4``). Poolings are registered in
:data:`POOLINGS` (``fn(tokens, arg) -> (N, features)``); add one with
``POOLINGS.register(name, fn)`` or a ``mirror_imitation.poolings`` entry point.

A pooling may also read where the body is: one whose function has a true
``needs_body`` attribute (a :class:`BodyPooling`) is called
``fn(tokens, arg, coverage)``, where ``coverage`` (N, side, side) is the
fraction of each patch covered by the body (:func:`patch_coverage`), computed
by the encoder from the very pixels it fed the model (after its resize).
The body is every pixel that is not pure white: a masking focus (``motion``,
``align``, ``saliency``, ``oracle``) pastes what it kept on a field of exactly
(255, 255, 255), so behind such a focus this is its mask, after any shift,
crop, per-arm cut and resize the image went through on its way to the
encoder. The focus's own masks do not reach the encoder (a
:class:`~mirror_imitation.perception.focused.FocusedEncoder` hands it the
focused images only), which is why the body is read from the pixels. Without a
focus the clean scene's background is pure white too; before a photo every
pixel is body. The poolings that read no body get the same arguments and give
the same features as before body poolings existed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mirror_imitation.perception.images import as_image_batch
from mirror_imitation.registry import Accepts, Registry

PoolingFn = Callable[[np.ndarray, "str | None"], np.ndarray]
BodyPoolingFn = Callable[[np.ndarray, "str | None", np.ndarray], np.ndarray]

WHITE_FIELD = 255
"""The value, in every channel, of a pixel that is not body: the field a masking focus pastes on."""


def _no_pool_arg(name: str, arg: str | None) -> None:
    if arg is not None:
        raise ValueError(f"pooling {name!r} takes no argument, got {name}:{arg}")


def pool_cls(tokens: np.ndarray, arg: str | None) -> np.ndarray:
    """The CLS token."""
    _no_pool_arg("cls", arg)
    return tokens[:, 0]


def pool_mean(tokens: np.ndarray, arg: str | None) -> np.ndarray:
    """The mean of the patch tokens."""
    _no_pool_arg("mean", arg)
    return tokens[:, 1:].mean(axis=1)


def pool_cls_mean(tokens: np.ndarray, arg: str | None) -> np.ndarray:
    """The CLS token and the mean patch token, side by side."""
    _no_pool_arg("cls+mean", arg)
    return np.concatenate([tokens[:, 0], tokens[:, 1:].mean(axis=1)], axis=1)


def _positive_size(name: str, arg: str | None) -> int:
    if arg is None or not arg.isdigit() or int(arg) < 1:
        raise ValueError(f"{name} pooling needs a positive grid size: {name}:G (e.g. {name}:2), got {name}:{arg}")
    return int(arg)


def grid_size(arg: str | None) -> int:
    """G of ``grid:G``; the error says what to give."""
    return _positive_size("grid", arg)


def bodygrid_size(arg: str | None) -> int:
    """G of ``bodygrid:G``; the error says what to give."""
    return _positive_size("bodygrid", arg)


def patch_side(n_tokens: int, name: str) -> int:
    """The side of the square patch grid of ``n_tokens`` tokens (CLS first); the error names the pooling."""
    side = round((n_tokens - 1) ** 0.5)
    if n_tokens < 2 or side * side != n_tokens - 1:
        raise ValueError(
            f"{name} pooling needs a square patch grid after the CLS token, but the model gives {n_tokens} tokens"
        )
    return side


def _patch_grid(tokens: np.ndarray, name: str, g: int) -> np.ndarray:
    """The patch tokens as (N, side, side, D); ``name:g`` must fit the grid."""
    n, t, d = tokens.shape
    side = patch_side(t, name)
    if g > side:
        raise ValueError(
            f"{name}:{g} asks for more cells than the model's {side}x{side} patch grid; use {name}:G with G <= {side}"
        )
    return tokens[:, 1:].reshape(n, side, side, d)


def _bounds(length: int, g: int) -> list[tuple[int, int]]:
    """The ``g`` adaptive bins of ``length`` patches (each non-empty; they overlap when g does not divide it)."""
    return [(i * length // g, -(-(i + 1) * length // g)) for i in range(g)]


def _grid_cells(patches: np.ndarray, g: int) -> np.ndarray:
    """Patches (N, H, W, D) averaged into a GxG grid of adaptive bins, flattened row by row: (N, G*G*D)."""
    rows, cols = _bounds(patches.shape[1], g), _bounds(patches.shape[2], g)
    cells = [patches[:, r0:r1, c0:c1].mean(axis=(1, 2)) for r0, r1 in rows for c0, c1 in cols]
    return np.concatenate(cells, axis=1)


def pool_grid(tokens: np.ndarray, arg: str | None) -> np.ndarray:
    """Patch tokens average-pooled into a GxG grid (adaptive bins), flattened row by row."""
    g = grid_size(arg)
    return _grid_cells(_patch_grid(tokens, "grid", g), g)


def patch_coverage(images: np.ndarray, side: int) -> np.ndarray:
    """The fraction of each patch of a ``side`` x ``side`` grid covered by the body: (N, side, side) float32.

    ``images`` are uint8 (N, H, W, 3) exactly as the model sees them (after its
    resize); a body pixel is one with some channel below :data:`WHITE_FIELD`.
    H and W must be whole multiples of ``side`` (a ViT's patches tile its input).
    """
    batch = as_image_batch(images)
    n, h, w = batch.shape[:3]
    if side < 1 or h % side or w % side:
        raise ValueError(
            f"a {h}x{w} input is not tiled by a {side}x{side} patch grid; a body pooling needs an input "
            "whose height and width are whole multiples of the grid's side (e.g. 224 for 16x16 patches of 14)"
        )
    body = batch.min(axis=-1) < WHITE_FIELD
    return body.reshape(n, side, h // side, side, w // side).mean(axis=(2, 4), dtype=np.float32)  # type: ignore[no-any-return]


def _check_coverage(coverage: np.ndarray, tokens: np.ndarray, side: int, name: str) -> np.ndarray:
    cov = np.asarray(coverage)
    if cov.shape != (tokens.shape[0], side, side):
        raise ValueError(
            f"{name} pooling needs the body's coverage of each patch, shape {(tokens.shape[0], side, side)} "
            f"(patch_coverage), got {cov.shape}"
        )
    return cov


def pool_body(tokens: np.ndarray, arg: str | None, coverage: np.ndarray) -> np.ndarray:
    """The patch tokens' mean weighted by the body's share of each patch (a patch with no body weighs 0).

    An image with no body at all gets the plain mean of its patch tokens (``mean``), never NaN.
    """
    _no_pool_arg("body", arg)
    n, t, d = tokens.shape
    side = patch_side(t, "body")
    weights = _check_coverage(coverage, tokens, side, "body").reshape(n, side * side).astype(tokens.dtype)
    empty = weights.sum(axis=1) <= 0
    weights[empty] = 1
    weighted = (tokens[:, 1:] * weights[..., None]).sum(axis=1)
    return weighted / weights.sum(axis=1, keepdims=True)  # type: ignore[no-any-return]


def pool_bodygrid(tokens: np.ndarray, arg: str | None, coverage: np.ndarray) -> np.ndarray:
    """The patch tokens inside the body's box average-pooled into a GxG grid (adaptive bins), flattened.

    The box is the smallest rectangle of whole patches holding every patch the
    body touches (at least one patch; rows and columns binned on their own, so a
    box smaller than G repeats patches as ``grid:G`` bins do). Within the box the
    mean is plain, not weighted by the body: a cell the body leaves white says
    that no arm is there. An image with no body gets the whole grid (``grid:G``).
    """
    g = bodygrid_size(arg)
    patches = _patch_grid(tokens, "bodygrid", g)
    cov = _check_coverage(coverage, tokens, patches.shape[1], "bodygrid") > 0
    out = []
    for i in range(tokens.shape[0]):
        rows, cols = np.nonzero(cov[i].any(axis=1))[0], np.nonzero(cov[i].any(axis=0))[0]
        box = patches[i : i + 1]
        if len(rows):
            box = box[:, rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
        out.append(_grid_cells(box, g))
    return np.concatenate(out) if out else np.zeros((0, g * g * tokens.shape[2]), dtype=tokens.dtype)


@dataclass(frozen=True)
class BodyPooling:
    """A pooling that reads the body: ``fn(tokens, arg, coverage)`` (see the module docstring)."""

    fn: BodyPoolingFn
    needs_body: bool = True

    def __call__(self, tokens: np.ndarray, arg: str | None, coverage: np.ndarray | None = None) -> np.ndarray:
        """Pool ``tokens`` (N, T, D) with the body's ``coverage`` (N, side, side) of each patch."""
        if coverage is None:
            raise ValueError(
                "this pooling reads the body: pass coverage, the (N, side, side) body fraction of each patch "
                "(patch_coverage of the images as the model sees them)"
            )
        return self.fn(tokens, arg, coverage)


POOLINGS: Registry[PoolingFn] = Registry("pooling", "mirror_imitation.poolings")
"""Pooling name -> ``fn(tokens (N, T, D), arg) -> (N, features)``; spec ``name[:arg]``
(a pooling whose ``fn.needs_body`` is true: ``fn(tokens, arg, coverage)``)."""
POOLINGS.register("cls", pool_cls, doc="the CLS token")
POOLINGS.register("mean", pool_mean, doc="the mean patch token")
POOLINGS.register(
    "grid",
    pool_grid,
    accepts=Accepts(arg="G: the grid side", check_arg=grid_size),
    doc="patch tokens averaged on a GxG grid",
)
POOLINGS.register("cls+mean", pool_cls_mean, doc="CLS and the mean patch token")
POOLINGS.register("body", BodyPooling(pool_body), doc="patch tokens averaged, weighted by the body's share of each")
POOLINGS.register(
    "bodygrid",
    BodyPooling(pool_bodygrid),
    accepts=Accepts(arg="G: the grid side", check_arg=bodygrid_size),
    doc="patch tokens of the body's box averaged on a GxG grid",
)


def check_pooling_spec(pooling: object) -> str:
    """``pooling`` as a valid spec string ``name[:arg]`` (the name must be registered)."""
    POOLINGS.resolve(pooling, example="grid:4")  # checks the arg with the entry's Accepts.check_arg
    return str(pooling)


def needs_body(pooling: str) -> bool:
    """Whether the pooling spec ``name[:arg]`` reads the body (its function's ``needs_body`` is true)."""
    entry, _ = POOLINGS.resolve(pooling, example="grid:4")
    return bool(getattr(entry.load(), "needs_body", False))


def pool_tokens(tokens: np.ndarray, pooling: str, coverage: np.ndarray | None = None) -> np.ndarray:
    """Apply the pooling spec ``name[:arg]`` (e.g. ``grid:2``) to tokens (N, T, D).

    ``coverage`` (N, side, side): the body's share of each patch (:func:`patch_coverage`), which a
    pooling that reads the body needs and every other pooling ignores.
    """
    check_pooling_spec(pooling)
    name, sep, arg = pooling.partition(":")
    fn = POOLINGS.load(name)
    if getattr(fn, "needs_body", False):
        if coverage is None:
            raise ValueError(
                f"pooling {pooling!r} reads the body: pass coverage, the (N, side, side) body fraction of each "
                "patch (patch_coverage of the images as the model sees them)"
            )
        return fn(tokens, arg if sep else None, coverage)  # type: ignore[call-arg]
    return fn(tokens, arg if sep else None)
