"""Augmentation the robot can do by itself: its own body (the focus's mask) on other backgrounds, moved, lit anew.

Applied to the self-model's training batches (numpy, seeded by the
caller's generator), each step on or off and with a strength, from a spec
like the focus's, ``shift=3,scale=0.1,light=0.2,bg=0.5,mask=1`` (``none``: off):

- ``mask=M``: the mask eroded or dilated by up to M pixels (the twin's focus
  keeps a slightly different part of the body than the mirror's); pixels
  the new mask drops become background;
- ``shift=S``, ``scale=F``: the image and its mask moved by up to S pixels and
  scaled by up to +-F (filled with the white field the focus pastes on);
- ``bg=P``: with probability P the pixels outside the mask are replaced by a
  generated texture (value noise, stripes, a colour field or blurred noise);
  never a photo: the bundled photos (brick, grass, coffee) stay a test of
  generalisation;
- ``light=L``: brightness and contrast changed by up to +-L;
  ``color=C``: each channel's gain by up to +-C.

Pixels inside the (final) mask are only ever moved or relit, never
replaced; outside it only the background is replaced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WHITE = 255
PARAMS: dict[str, tuple[float, float, bool]] = {
    "bg": (0.0, 1.0, False),
    "color": (0.0, 0.5, False),
    "light": (0.0, 0.5, False),
    "mask": (0.0, 3.0, True),
    "scale": (0.0, 0.3, False),
    "shift": (0.0, 8.0, True),
}
"""Each parameter's inclusive range and whether it is a whole number (pixels)."""
TEXTURES = ("noise", "stripes", "field", "blur")


@dataclass(frozen=True)
class AugmentSpec:
    """A parsed augmentation spec: every parameter's strength (0: that step is off)."""

    bg: float = 0.0
    color: float = 0.0
    light: float = 0.0
    mask: int = 0
    scale: float = 0.0
    shift: int = 0

    @property
    def off(self) -> bool:
        """Whether the spec changes nothing."""
        return all(getattr(self, k) == 0 for k in PARAMS)

    @property
    def canonical(self) -> str:
        """The spec as one string, every parameter sorted (``none`` when off)."""
        if self.off:
            return "none"
        return ",".join(f"{k}={getattr(self, k):g}" for k in PARAMS)


def parse_augment(spec: object) -> AugmentSpec:
    """Parse ``none`` or ``key=value,...`` (keys: bg, color, light, mask, scale, shift); the error says what to fix."""
    if not isinstance(spec, str):
        raise ValueError(f"an augmentation spec is text like 'shift=3,scale=0.1,light=0.2,bg=0.5,mask=1', got {spec!r}")
    text = spec.strip()
    if text in ("", "none"):
        return AugmentSpec()
    values: dict[str, float] = {}
    for part in text.split(","):
        key, sep, raw = part.partition("=")
        key = key.strip()
        if not sep or key not in PARAMS:
            raise ValueError(
                f"augmentation {part!r} is not key=value with a key of {', '.join(PARAMS)} "
                "(e.g. shift=3,scale=0.1,light=0.2,bg=0.5,mask=1, or none)"
            )
        low, high, whole = PARAMS[key]
        try:
            value = float(raw)
        except ValueError:
            value = float("nan")
        if not low <= value <= high or (whole and value != int(value)):
            kind = "a whole number" if whole else "a number"
            raise ValueError(f"augmentation {key} must be {kind} from {low:g} to {high:g}, got {raw!r}")
        values[key] = int(value) if whole else value
    return AugmentSpec(**values)  # type: ignore[arg-type]


def canonical_augment(spec: object) -> str:
    """The canonical form of an augmentation spec (checked)."""
    return parse_augment(spec).canonical


def morph_masks(masks: np.ndarray, radius: int) -> np.ndarray:
    """Each mask (N, H, W) dilated (``radius`` > 0) or eroded (< 0) by that many pixels (a square)."""
    if radius == 0:
        return masks.copy()
    from scipy import ndimage

    size = (1, 2 * abs(radius) + 1, 2 * abs(radius) + 1)
    if radius > 0:
        return ndimage.maximum_filter(masks, size=size, mode="constant", cval=False)  # type: ignore[no-any-return]
    return ndimage.minimum_filter(masks, size=size, mode="constant", cval=False)  # type: ignore[no-any-return]


def texture(rng: np.random.Generator, side: int, kind: str | None = None) -> np.ndarray:
    """A generated background (side, side, 3) uint8: value noise, stripes, a colour field or blurred noise."""
    from scipy import ndimage

    kind = kind or TEXTURES[int(rng.integers(len(TEXTURES)))]
    if kind == "noise":
        cells = int(rng.integers(2, 9))
        coarse = rng.random((cells, cells, 3))
        out = ndimage.zoom(coarse, (side / cells, side / cells, 1), order=1, mode="nearest")[:side, :side]
    elif kind == "stripes":
        angle, period = rng.uniform(0, np.pi), rng.uniform(3, side / 2)
        yy, xx = np.mgrid[0:side, 0:side]
        wave = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * np.cos(angle) + yy * np.sin(angle)) / period)
        a, b = rng.random(3), rng.random(3)
        out = wave[..., None] * a + (1 - wave[..., None]) * b
    elif kind == "field":
        out = np.broadcast_to(rng.random(3), (side, side, 3))
    else:
        out = ndimage.gaussian_filter(rng.random((side, side, 3)), sigma=(rng.uniform(1, 3), rng.uniform(1, 3), 0))
        out = (out - out.min()) / max(float(np.ptp(out)), 1e-6)
    return np.clip(np.asarray(out) * 255.0, 0, 255).astype(np.uint8)


BANK = 64
"""Generated backgrounds drawn once per :class:`Augmenter` (each use rolled by a random offset)."""


def _warp(
    images: np.ndarray, masks: np.ndarray, scale: np.ndarray, dy: np.ndarray, dx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each image (and mask) scaled about its centre by ``scale[i]`` and moved by (dy[i], dx[i]) pixels
    (nearest pixel); white (and False) where nothing maps."""
    n, side = masks.shape[:2]
    centre = (side - 1) / 2.0
    grid = np.arange(side, dtype=np.float64)
    ys = np.rint((grid[None, :] - centre - dy[:, None]) / scale[:, None] + centre).astype(np.int64)
    xs = np.rint((grid[None, :] - centre - dx[:, None]) / scale[:, None] + centre).astype(np.int64)
    inside = ((ys >= 0) & (ys < side))[:, :, None] & ((xs >= 0) & (xs < side))[:, None, :]
    rows = np.arange(n)[:, None, None]
    moved = images[rows, np.clip(ys, 0, side - 1)[:, :, None], np.clip(xs, 0, side - 1)[:, None, :]]
    kept = masks[rows, np.clip(ys, 0, side - 1)[:, :, None], np.clip(xs, 0, side - 1)[:, None, :]] & inside
    moved[~inside] = WHITE
    return moved, kept


class Augmenter:
    """Augments batches of R x R halves by ``spec``, every draw from ``rng`` (its backgrounds drawn once here)."""

    def __init__(self, spec: AugmentSpec, rng: np.random.Generator, side: int) -> None:
        self.spec, self.rng = spec, rng
        self.bank = np.stack([texture(rng, side) for _ in range(BANK)]) if spec.bg else None

    def __call__(self, images: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An augmented copy of uint8 images (N, R, R, 3) and bool masks (N, R, R)."""
        spec, rng = self.spec, self.rng
        out, kept = images.copy(), masks.astype(bool).copy()
        if spec.off:
            return out, kept
        n, side = kept.shape[:2]
        if spec.mask:
            radius = rng.integers(-spec.mask, spec.mask + 1, size=n)
            for r in np.unique(radius):
                chosen = radius == r
                kept[chosen] = morph_masks(kept[chosen], int(r))
            out[~kept] = WHITE
        if spec.shift or spec.scale:
            scale = 1.0 + rng.uniform(-spec.scale, spec.scale, size=n)
            dy, dx = rng.integers(-spec.shift, spec.shift + 1, size=(2, n)).astype(np.float64)
            out, kept = _warp(out, kept, scale, dy, dx)
            out[~kept] = WHITE
        if self.bank is not None:
            chosen = np.flatnonzero(rng.random(n) < spec.bg)
            picks = rng.integers(len(self.bank), size=len(chosen))
            shifts = rng.integers(side, size=(len(chosen), 2))
            for i, k, (sy, sx) in zip(chosen, picks, shifts, strict=True):
                background = np.roll(self.bank[k], (int(sy), int(sx)), axis=(0, 1))
                out[i] = np.where(kept[i][..., None], out[i], background)
        if spec.light or spec.color:
            gain = 1.0 + rng.uniform(-spec.light, spec.light, size=(n, 1, 1, 1))
            bias = rng.uniform(-spec.light, spec.light, size=(n, 1, 1, 1)) * 128.0
            tint = 1.0 + rng.uniform(-spec.color, spec.color, size=(n, 1, 1, 3))
            lit = (out.astype(np.float32) - 128.0) * (gain * tint).astype(np.float32) + (128.0 + bias).astype(
                np.float32
            )
            out = np.clip(lit, 0, 255).astype(np.uint8)
        return out, kept


def augment(
    images: np.ndarray, masks: np.ndarray, spec: AugmentSpec, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """An augmented copy of uint8 images (N, R, R, 3) and their bool masks (N, R, R), drawn from ``rng``.

    The same ``rng`` state gives the same batch. With ``spec`` off the inputs come back unchanged (copied).
    One batch's :class:`Augmenter` (training keeps one, so its backgrounds are drawn once).
    """
    return Augmenter(spec, rng, int(images.shape[1]))(images, masks)
