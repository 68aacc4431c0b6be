"""An encoder behind a fitted focus: image -> focus -> encoder -> key, for one stream.

:class:`FocusedEncoder` follows the :class:`~mirror_imitation.perception.ImageEncoder`
protocol, so phase 1, phase 2 and the live mode encode through it as through
any encoder. Per-arm keys (a :class:`~mirror_imitation.perception.halves.HalvesEncoder`
inside) are cut at the body's column the focus found, not at the image's
middle. :meth:`FocusedEncoder.encode_kept` also gives each frame's keep
fraction (the share of its pixels the focus kept), which the metrics count.
:func:`encode_kept` does the same for any encoder (an unfocused one keeps everything: ``None``).
"""

from __future__ import annotations

import numpy as np

from mirror_imitation.perception.fitted import FittedFocus
from mirror_imitation.perception.halves import HalvesEncoder


def focused_name(encoder_name: str, focus: str) -> str:
    """The name of an encoder's keys behind a focus (the encoder's own name for ``none``)."""
    return encoder_name if focus == "none" else f"{encoder_name}|focus={focus}"


class FocusedEncoder:
    """``inner`` behind ``focus`` (fitted to the stream it encodes); ``name`` says both.

    Args:
        inner: any image encoder (a :class:`HalvesEncoder` is cut at the focus's column).
        focus: the focus fitted to this stream.
    """

    def __init__(self, inner: object, focus: FittedFocus) -> None:
        self.inner = inner
        self.focus = focus
        self.dim: int = int(inner.dim)  # type: ignore[attr-defined]
        self.name: str = focused_name(inner.name, focus.spec.canonical)  # type: ignore[attr-defined]

    def encode_kept(self, images: np.ndarray, masks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The keys (N, dim) of focused images and each image's keep fraction (N,)."""
        out = self.focus.apply(images, masks)
        if isinstance(self.inner, HalvesEncoder):
            split = None if self.focus.identity else out.split
            keys = self.inner.encode(out.images, split)
        else:
            keys = self.inner.encode(out.images)  # type: ignore[attr-defined]
        return np.asarray(keys, dtype=np.float32), out.keep

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Encode uint8 (N, H, W, 3) images through the focus into (N, dim) float32."""
        return self.encode_kept(images)[0]

    def flipped(self) -> FocusedEncoder:
        """The same encoder for the stream's left-right flipped frames (the focus mirrored)."""
        return FocusedEncoder(self.inner, self.focus.flipped())

    def __repr__(self) -> str:
        return f"FocusedEncoder({self.inner!r}, {self.focus!r})"


def encode_kept(
    encoder: object, images: np.ndarray, masks: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Keys of ``images`` and, behind a focus, each one's keep fraction (``None`` for a plain encoder).

    ``masks``: the renderer's robot masks of the images, for a focus that reads them.
    """
    if isinstance(encoder, FocusedEncoder):
        return encoder.encode_kept(images, masks)
    return encoder.encode(images), None  # type: ignore[attr-defined]


def flipped_encoder(encoder: object) -> object:
    """The encoder of left-right flipped frames: a focused one mirrors its focus, any other is itself."""
    return encoder.flipped() if isinstance(encoder, FocusedEncoder) else encoder
