"""What every fitted focus shares: the parsed spec, the output, the mask operations and the base class.

A :class:`FittedFocus` is a focus fitted to one stream (see
:mod:`mirror_imitation.perception.focus` for the foci and how they are fitted);
its subclasses give :meth:`FittedFocus.masks` and everything else (opening,
paste on white, a fixed shift, the crop, the body's column) is here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mirror_imitation.perception.images import as_image_batch, resize_images

WHITE = 255
"""The neutral field kept pixels are pasted on: the clean scene's white background."""
LATER_DEFAULTS: dict[str, float] = {"pool": 0}
"""Focus parameters added after foci were first named, at the default that leaves them out of a name."""
MIN_MOVING = 1e-3
"""A warm-up whose masks keep less than this fraction of the pixels on average saw nothing move."""


@dataclass(frozen=True)
class FocusSpec:
    """A parsed focus spec: the name and every parameter (defaults filled in)."""

    name: str
    params: tuple[tuple[str, float], ...] = ()

    def get(self, key: str) -> Any:
        """The value of parameter ``key``."""
        return dict(self.params)[key]

    @property
    def canonical(self) -> str:
        """The spec as one string with every parameter, sorted: ``motion:open=3,threshold=25,warmup=20``.

        A parameter added after foci were first named (:data:`LATER_DEFAULTS`) is left out at its
        default, so the names (and the hashes) of every earlier spec stay as they were.
        """
        shown = [(k, v) for k, v in self.params if LATER_DEFAULTS.get(k) != v]
        if not shown:
            return self.name
        return self.name + ":" + ",".join(f"{k}={v:g}" for k, v in shown)

    @property
    def warmup(self) -> int:
        """The warm-up frames this focus is fitted from (0: none needed)."""
        return int(dict(self.params).get("warmup", 0))

    @property
    def candidates(self) -> int:
        """The frames a warm-up is rendered as: ``pool`` candidates when larger than ``warmup``, of which
        the fit keeps the ``warmup`` farthest apart (see :func:`farthest_frames`); else ``warmup``."""
        return max(self.warmup, int(dict(self.params).get("pool", 0)))

    @property
    def needs_masks(self) -> bool:
        """Whether it reads the renderer's robot mask (``oracle``)."""
        return self.name == "oracle"


@dataclass(frozen=True)
class FocusOutput:
    """A focused batch: the ``images`` (N, H, W, 3) uint8, the fraction of pixels each ``keep`` s (N,),
    the body's column per frame, ``split`` (N,), where per-arm keys cut the image, and the
    ``masks`` (N, H, W) the focus kept, in the input images' own frame (before any shift or crop)."""

    images: np.ndarray
    keep: np.ndarray
    split: np.ndarray
    masks: np.ndarray


def opened(masks: np.ndarray, size: int) -> np.ndarray:
    """Binary opening of each (H, W) mask of (N, H, W) with a ``size`` x ``size`` square (1: unchanged).

    An erosion then a dilation, outside the image counting as empty, done with
    separable minimum and maximum filters (for an odd size, exactly scipy's
    ``binary_opening`` with that square, a few times faster).
    """
    if size <= 1:
        return masks
    from scipy import ndimage

    box = (1, size, size)
    eroded = ndimage.minimum_filter(np.asarray(masks, dtype=np.uint8), size=box, mode="constant", cval=0)
    return ndimage.maximum_filter(eroded, size=box, mode="constant", cval=0).astype(bool)  # type: ignore[no-any-return]


def farthest_frames(images: np.ndarray, k: int, size: int = 32) -> np.ndarray:
    """The indices of ``k`` frames of ``images`` spread farthest apart (greedy farthest-point order).

    The first frame, then each time the frame farthest (Euclidean, on ``size`` x ``size`` thumbnails)
    from those already chosen. A warm-up median over frames chosen so does not take a posture the
    stream happens to repeat (a twin's arms at rest, say) for the background, so two streams of the
    same body keep the same parts of it. All frames (in order) when ``k`` >= their number.
    """
    n = len(images)
    if k >= n:
        return np.arange(n)
    small = resize_images(as_image_batch(images), (size, size)).reshape(n, -1).astype(np.float32)
    chosen = [0]
    dist = np.linalg.norm(small - small[0], axis=1)
    for _ in range(k - 1):
        j = int(np.argmax(dist))
        chosen.append(j)
        dist = np.minimum(dist, np.linalg.norm(small - small[j], axis=1))
    return np.asarray(chosen)


def body_column(occupancy: np.ndarray) -> float:
    """The column the occupancy (H, W) is most mirror-symmetric about: the body's, between its arms.

    The arms move alike on both sides of the torso, so the occupancy matches its
    own left-right flip about the body's column: the peak, at index 2c, of each
    row's self-convolution summed over the rows (by FFT). The image's middle if
    nothing is occupied.
    """
    occ = np.asarray(occupancy, dtype=np.float64).reshape(-1, occupancy.shape[-1])
    width = occ.shape[1]
    if occ.sum() <= 0:
        return width / 2.0
    spectrum = np.fft.rfft(occ, n=2 * width, axis=1)
    conv = np.fft.irfft(spectrum * spectrum, n=2 * width, axis=1).sum(axis=0)
    return (int(np.argmax(conv)) + 1) / 2.0


def paste(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Kept pixels of ``images`` on a white field (a pixel not kept becomes 255 in every channel)."""
    white = (~np.asarray(masks, dtype=bool)).view(np.uint8) * np.uint8(WHITE)
    return np.maximum(images, white[..., None])  # type: ignore[no-any-return]


def shift_images(images: np.ndarray, masks: np.ndarray, dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
    """Translate images and masks by (dy, dx) pixels, filling with white (and False)."""
    if dy == 0 and dx == 0:
        return images, masks
    out = np.full_like(images, WHITE)
    kept = np.zeros_like(masks)
    h, w = masks.shape[1:3]
    src_y, dst_y = slice(max(0, -dy), min(h, h - dy)), slice(max(0, dy), min(h, h + dy))
    src_x, dst_x = slice(max(0, -dx), min(w, w - dx)), slice(max(0, dx), min(w, w + dx))
    out[:, dst_y, dst_x] = images[:, src_y, src_x]
    kept[:, dst_y, dst_x] = masks[:, src_y, src_x]
    return out, kept


def crop_to_masks(images: np.ndarray, masks: np.ndarray, split: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cut each image to its mask's box made square (clipped to the image), resized back; the split follows."""
    h, w = images.shape[1:3]
    out = images.copy()
    cols = split.astype(np.float64).copy()
    for i, mask in enumerate(masks):
        ys, xs = np.nonzero(mask)
        if len(ys) == 0:
            continue
        side = min(max(ys.max() - ys.min(), xs.max() - xs.min()) + 1, h, w)
        y0 = int(np.clip((ys.min() + ys.max() + 1 - side) // 2, 0, h - side))
        x0 = int(np.clip((xs.min() + xs.max() + 1 - side) // 2, 0, w - side))
        out[i] = resize_images(np.ascontiguousarray(images[i, y0 : y0 + side, x0 : x0 + side]), (h, w))[0]
        cols[i] = (cols[i] - x0) * w / side
    return out, cols


class FittedFocus:
    """A focus fitted to one stream; :meth:`apply` focuses any batch of that stream's frames.

    Subclasses give :meth:`masks`; the rest (opening, alignment, paste, crop,
    split) is shared. ``occupancy`` is the stream's mean warm-up mask (the
    reference another stream aligns to); ``column`` the body's column, or
    ``None`` for a focus that finds it per frame. An aligned stream (``align``)
    carries its ``shift``, the ``peak`` correlation that found it, and whether the
    peak was too weak to trust (``unaligned``: then no shift).
    """

    def __init__(
        self,
        spec: FocusSpec,
        *,
        occupancy: np.ndarray | None = None,
        column: float | None = None,
        shift: tuple[int, int] = (0, 0),
        fallback: bool = False,
        peak: float | None = None,
        unaligned: bool = False,
    ) -> None:
        self.spec = spec
        self.occupancy = occupancy
        self.column = column
        self.shift = shift
        self.fallback = fallback
        self.peak = peak
        self.unaligned = unaligned

    @property
    def identity(self) -> bool:
        """Whether this focus leaves every image as it is (``none``, or a fallback)."""
        return self.spec.name == "none" or self.fallback

    def masks(self, images: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        """The raw (unopened) bool masks (N, H, W) of a batch."""
        raise NotImplementedError

    def apply(self, images: np.ndarray, masks: np.ndarray | None = None) -> FocusOutput:
        """Focus uint8 (N, H, W, 3) images (``masks``: the renderer's, for ``oracle``)."""
        batch = as_image_batch(images)
        n, h, w = batch.shape[:3]
        if self.identity:
            return FocusOutput(batch, np.ones(n), np.full(n, w / 2.0), np.ones((n, h, w), dtype=bool))
        kept = opened(self.masks(batch, masks), int(dict(self.spec.params).get("open", 1)))
        found = kept
        out = paste(batch, kept)
        out, kept = shift_images(out, kept, *self.shift)
        if self.column is None:
            split = np.array([body_column(m) for m in kept])
        else:
            split = np.full(n, self.column + self.shift[1])
        if dict(self.spec.params).get("crop", 0):
            out, split = crop_to_masks(out, kept, split)
        return FocusOutput(out, kept.reshape(n, -1).mean(axis=1), split, found)

    def flipped(self) -> FittedFocus:
        """The same focus for the left-right flipped view of the stream."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec.canonical}, shift={self.shift}, fallback={self.fallback})"

    def alignment(self) -> dict[str, float] | None:
        """How this stream was aligned, for ``metrics.json`` (``None`` unless it was): ``dy``, ``dx``, ``peak``,
        ``unaligned`` (1 when the peak was too weak and the stream was left as it is)."""
        if self.peak is None:
            return None
        return {"dy": self.shift[0], "dx": self.shift[1], "peak": round(self.peak, 6), "unaligned": int(self.unaligned)}


class Unfocused(FittedFocus):
    """``none`` (or a fallback): every image as it is."""

    def masks(self, images: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        """Every pixel."""
        return np.ones(images.shape[:3], dtype=bool)

    def flipped(self) -> FittedFocus:
        """Itself: nothing to flip."""
        return self
