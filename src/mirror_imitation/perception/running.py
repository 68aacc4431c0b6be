"""A focus for a live camera: fitted again and again from a ring buffer of the stream's recent frames.

A batch run fits a focus once per stream from a warm-up; a live camera has
no warm-up but a past. :class:`RunningFocus` keeps the last ``warmup`` frames
of one stream in a ring buffer and refits the focus (for ``motion`` and
``align``: the buffer's per-pixel median background) every ``every`` frames;
a pixel where the last fit saw the body keeps its background, so a person
who holds still does not become background.
Until the buffer holds two frames (or while nothing in it has moved) the
frames pass unfocused. A focus that needs no warm-up (``saliency``) is fitted
once. :class:`RunningEncoder` is the encoder of one live stream behind it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from mirror_imitation.perception.fitted import FittedFocus, FocusOutput, FocusSpec
from mirror_imitation.perception.focus import MotionFocus, fit_focus, parse_focus, reference_of
from mirror_imitation.perception.focused import FocusedEncoder, focused_name
from mirror_imitation.perception.images import as_image_batch

DEFAULT_EVERY = 5
"""Frames between two refits of a running focus."""


class RunningFocus:
    """The focus of one live stream, refitted every ``every`` frames from its last ``warmup`` frames.

    Args:
        spec: the focus spec (``oracle`` is refused: live frames carry no renderer mask).
        every: frames between refits (>= 1).
        reference: a callable giving the median image to align to (``align``; see
            :func:`~mirror_imitation.perception.focus.reference_of`), or ``None``.
    """

    def __init__(
        self,
        spec: str | FocusSpec,
        every: int = DEFAULT_EVERY,
        reference: Callable[[], np.ndarray | None] | None = None,
    ) -> None:
        self.spec = spec if isinstance(spec, FocusSpec) else parse_focus(spec)
        if self.spec.needs_masks:
            raise ValueError("the oracle focus needs the renderer's masks, which live frames do not carry")
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"a running focus refits every N >= 1 frames, got {every!r}")
        self.every = every
        self.reference = reference
        self.buffer: deque[np.ndarray] = deque(maxlen=max(self.spec.candidates, 1))
        self.seen = 0
        self.fitted: FittedFocus = fit_focus("none") if self.spec.warmup else fit_focus(self.spec)

    def push(self, image: np.ndarray) -> None:
        """Add one (H, W, 3) frame to the buffer and refit when it is time."""
        self.buffer.append(np.asarray(image))
        self.seen += 1
        if self.spec.warmup and len(self.buffer) >= 2 and self.seen % self.every == 0:
            reference = self.reference() if self.reference is not None else None
            fitted = fit_focus(self.spec, np.stack(self.buffer), reference=reference, warn=False)
            self.fitted = self._keeping_foreground(fitted)

    def _keeping_foreground(self, fitted: FittedFocus) -> FittedFocus:
        """``fitted`` with the previous background kept wherever the previous fit saw the body in the buffer.

        A plain refit of the buffer's median absorbs whatever held still for half the buffer: a twin or a
        person holding a posture for a second became background, and the focused frame then held no body.
        A pixel that the previous fit called moving in some buffered frame keeps its previous background
        instead; everywhere else the background follows the scene (a selective update).
        """
        before = self.fitted
        if not isinstance(before, MotionFocus) or before.fallback or not isinstance(fitted, MotionFocus):
            return fitted
        if fitted.fallback:  # nothing moved against the new median: the body may be standing still
            fitted = MotionFocus(self.spec, fitted.background, occupancy=before.occupancy, column=before.column,
                                 shift=before.shift, peak=before.peak, unaligned=before.unaligned)  # fmt: skip
        seen = before.masks(np.stack(self.buffer), None).any(axis=0)
        if not seen.any():
            return fitted
        background = np.where(seen[..., None], before.background, fitted.background).astype(np.float32)
        return MotionFocus(
            self.spec,
            background,
            occupancy=fitted.occupancy,
            column=fitted.column,
            shift=fitted.shift,
            peak=fitted.peak,
            unaligned=fitted.unaligned,
        )

    @property
    def occupancy(self) -> np.ndarray | None:
        """The occupancy of the latest fit (``None`` before one)."""
        return self.fitted.occupancy

    @property
    def median_image(self) -> np.ndarray | None:
        """What another stream aligns to this one by: the latest fit's median image (``None`` before one)."""
        return reference_of(self.fitted)

    def apply(self, image: np.ndarray) -> FocusOutput:
        """Push one frame and focus it with the latest fit."""
        self.push(image)
        return self.fitted.apply(as_image_batch(image))


class RunningEncoder:
    """The encoder of one live stream: each frame pushed into a :class:`RunningFocus`, then encoded behind it."""

    def __init__(self, inner: object, focus: RunningFocus) -> None:
        self.inner = inner
        self.focus = focus
        self.dim: int = int(inner.dim)  # type: ignore[attr-defined]
        self.name: str = focused_name(inner.name, focus.spec.canonical)  # type: ignore[attr-defined]

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Encode each frame in order, each pushed into the running focus first."""
        keys = []
        for image in as_image_batch(images):
            self.focus.push(image)
            keys.append(FocusedEncoder(self.inner, self.focus.fitted).encode(image[None])[0])
        return np.stack(keys).astype(np.float32)
