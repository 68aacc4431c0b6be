"""Align: undo a fixed change of view by matching one stream's still body to another's.

The ``align`` focus (see :mod:`mirror_imitation.perception.focus`) fits one
translation per stream: the stream's warm-up median image (what stands still:
the torso, the head, the background) is matched to the reference stream's
(phase 1's) by a masked normalised cross-correlation, and every frame is
shifted back. :func:`correlation_peak` is the plain FFT cross-correlation of
two maps (and :func:`best_shift` its translation).
"""

from __future__ import annotations

import logging

import numpy as np

from mirror_imitation.perception.fitted import MIN_MOVING, FocusSpec

log = logging.getLogger(__name__)


def best_shift(occupancy: np.ndarray, reference: np.ndarray, max_shift: int) -> tuple[int, int]:
    """The translation (dy, dx) that moves ``occupancy`` onto ``reference``: the FFT cross-correlation's peak."""
    return correlation_peak(occupancy, reference, max_shift)[0]


def correlation_peak(signal: np.ndarray, reference: np.ndarray, max_shift: int) -> tuple[tuple[int, int], float]:
    """The translation (dy, dx) within ``max_shift`` that moves ``signal`` (H, W) onto ``reference`` (H, W),
    found by FFT cross-correlation of the two centred maps, and the normalised correlation at that peak
    (1: the same picture moved; about 0: nothing in common)."""
    a = np.asarray(signal, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    a, b = a - a.mean(), b - b.mean()
    corr = np.real(np.fft.ifft2(np.fft.fft2(b) * np.conj(np.fft.fft2(a))))
    h, w = corr.shape
    dys = np.fft.fftfreq(h, 1.0 / h).astype(int)
    dxs = np.fft.fftfreq(w, 1.0 / w).astype(int)
    far = (np.abs(dys)[:, None] > max_shift) | (np.abs(dxs)[None, :] > max_shift)
    corr = np.where(far, -np.inf, corr)
    iy, ix = np.unravel_index(int(np.argmax(corr)), corr.shape)
    norm = float(np.sqrt((a * a).sum() * (b * b).sum()))
    peak = float(corr[iy, ix]) / norm if norm > 0 else 0.0
    return (int(dys[iy]), int(dxs[ix])), peak


STILL_LEVEL = 20.0
"""Darkness (of 255) above which a pixel of phase 1's median image is part of the still body (on its white field)."""


def still_body(background: np.ndarray) -> np.ndarray:
    """What ``align`` correlates: the darkness (255 - grey) of a stream's warm-up median image (H, W, 3).

    The median of a warm-up keeps what stands still in it: the torso, the head and the background;
    darkness makes the robot on a white field the signal and the white field zero.
    """
    grey = np.asarray(background, dtype=np.float64).mean(axis=-1)
    return 255.0 - grey


def _shifted(image: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """``image`` (H, W) moved by (dy, dx), what comes in from outside filled with 0."""
    out = np.zeros_like(image)
    h, w = image.shape
    out[max(0, dy) : min(h, h + dy), max(0, dx) : min(w, w + dx)] = image[
        max(0, -dy) : min(h, h - dy), max(0, -dx) : min(w, w - dx)
    ]
    return out


def masked_correlation(reference: np.ndarray, moving: np.ndarray, support: np.ndarray) -> float:
    """The correlation coefficient of ``reference`` and ``moving`` (H, W) over the pixels of ``support``."""
    a = reference[support] - reference[support].mean()
    b = moving[support] - moving[support].mean()
    norm = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum()) / norm if norm > 0 else 0.0


def align_shift(
    background: np.ndarray, reference: np.ndarray, spec: FocusSpec, warn: bool = True
) -> tuple[tuple[int, int], float, bool]:
    """The shift that moves a stream's still body (its warm-up median ``background``) onto the reference
    stream's (``reference``, phase 1's median image); the match's correlation; and whether it fell back to
    no shift (a warning unless not ``warn``).

    The reference's still body (its pixels darker than :data:`STILL_LEVEL`) is the template: a masked
    normalised cross-correlation (scikit-image's, by FFT) finds where it sits in this stream's median
    image, so a photo behind the twin does not drown the body as it would in a plain correlation.
    The peak is the correlation coefficient over the template's pixels after the shift; weaker than
    ``min_peak``, or a shift larger than ``max_shift``, falls back to no shift.
    """
    from skimage.registration import phase_cross_correlation

    ref, mov = still_body(reference), still_body(background)
    support = ref > STILL_LEVEL
    shift, peak = (0, 0), 0.0
    if support.mean() > MIN_MOVING:
        found = phase_cross_correlation(ref, mov, reference_mask=support, moving_mask=np.ones_like(support))
        dy, dx = (int(round(float(v))) for v in np.ravel(found[0] if isinstance(found, tuple) else found))
        shift, peak = (dy, dx), masked_correlation(ref, _shifted(mov, dy, dx), support)
    limit, weakest = int(spec.get("max_shift")), float(spec.get("min_peak"))
    if peak >= weakest and max(abs(shift[0]), abs(shift[1])) <= limit:
        return shift, peak, False
    (log.warning if warn else log.debug)(
        "focus %s: this stream's still body matches phase 1's only weakly (correlation %.3f at shift %s; "
        "min_peak %g, max_shift %d); its view is not aligned (no shift)",
        spec.canonical,
        peak,
        shift,
        weakest,
        limit,
    )
    return (0, 0), peak, True
