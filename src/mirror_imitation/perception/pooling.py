"""Poolings: how a vision transformer's tokens (N, T, D) become one feature vector per image.

Token 0 is the CLS token; the others are the patch tokens of a square grid.
A pooling spec is ``name[:arg]`` (``grid:4``). Poolings are registered in
:data:`POOLINGS` (``fn(tokens, arg) -> (N, features)``); add one with
``POOLINGS.register(name, fn)`` or a ``mirror_imitation.poolings`` entry point.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mirror_imitation.registry import Accepts, Registry

PoolingFn = Callable[[np.ndarray, "str | None"], np.ndarray]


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


def grid_size(arg: str | None) -> int:
    """G of ``grid:G``; the error says what to give."""
    if arg is None or not arg.isdigit() or int(arg) < 1:
        raise ValueError(f"grid pooling needs a positive grid size: grid:G (e.g. grid:2), got grid:{arg}")
    return int(arg)


def pool_grid(tokens: np.ndarray, arg: str | None) -> np.ndarray:
    """Patch tokens average-pooled into a GxG grid (adaptive bins), flattened row by row."""
    g = grid_size(arg)
    n, t, d = tokens.shape
    side = round((t - 1) ** 0.5)
    if side * side != t - 1:
        raise ValueError(f"grid pooling needs a square patch grid after the CLS token, but the model gives {t} tokens")
    if g > side:
        raise ValueError(
            f"grid:{g} asks for more cells than the model's {side}x{side} patch grid; use grid:G with G <= {side}"
        )
    patches = tokens[:, 1:].reshape(n, side, side, d)
    bounds = [(i * side // g, -(-(i + 1) * side // g)) for i in range(g)]
    cells = [patches[:, r0:r1, c0:c1].mean(axis=(1, 2)) for r0, r1 in bounds for c0, c1 in bounds]
    return np.concatenate(cells, axis=1)


POOLINGS: Registry[PoolingFn] = Registry("pooling", "mirror_imitation.poolings")
"""Pooling name -> ``fn(tokens (N, T, D), arg) -> (N, features)``; spec ``name[:arg]``."""
POOLINGS.register("cls", pool_cls, doc="the CLS token")
POOLINGS.register("mean", pool_mean, doc="the mean patch token")
POOLINGS.register(
    "grid",
    pool_grid,
    accepts=Accepts(arg="G: the grid side", check_arg=grid_size),
    doc="patch tokens averaged on a GxG grid",
)
POOLINGS.register("cls+mean", pool_cls_mean, doc="CLS and the mean patch token")


def check_pooling_spec(pooling: object) -> str:
    """``pooling`` as a valid spec string ``name[:arg]`` (the name must be registered)."""
    POOLINGS.resolve(pooling, example="grid:4")  # checks the arg with the entry's Accepts.check_arg
    return str(pooling)


def pool_tokens(tokens: np.ndarray, pooling: str) -> np.ndarray:
    """Apply the pooling spec ``name[:arg]`` (e.g. ``grid:2``) to tokens (N, T, D)."""
    check_pooling_spec(pooling)
    name, sep, arg = pooling.partition(":")
    return POOLINGS.load(name)(tokens, arg if sep else None)
