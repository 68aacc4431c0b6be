"""Figures like the paper's: the posture latent plane (Fig. 1), the kept pairs, the imitations (Fig. 2).

All figures are drawn with matplotlib's Agg backend (no display) and written
atomically as PNG files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import fileio
from .kinematics import ArmKinematics
from .posture import PostureCodec

CLOSE_UP = dict(eye=(-0.95, 0.0, 0.32), target=(0.0, 0.0, 0.22), size=160)
"""Camera settings of the small renderings in figures: the upper body, larger."""


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> None:
    plt = _pyplot()
    fileio.save_figure(path, lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight"))
    plt.close(fig)


def render_postures(postures: np.ndarray, color: str | Sequence[float] = "red", crop: bool = True) -> list[np.ndarray]:
    """Small renderings of the robot in each posture (upper-body close-up)."""
    from .robot import Appearance, Camera, Robot, parse_color

    images = []
    with Robot(Appearance(color=parse_color(color)), Camera(**CLOSE_UP)) as robot:  # type: ignore[arg-type]
        for p in np.atleast_2d(postures):
            robot.set_posture(p)
            img = robot.render()
            images.append(img[10:130] if crop else img)
    return images


def plot_latent_plane(codec: PostureCodec, path: str | Path, grid: int = 5, resolution: int = 81) -> None:
    """Fig. 1 left: the latent plane [-1, 1]^2 coloured by the decoded right wrist's height,
    with the left wrist's height as contour lines and the decoded robot drawn at a grid of points."""
    plt = _pyplot()
    from matplotlib.offsetbox import AnnotationBbox, OffsetImage

    axis = np.linspace(-1.0, 1.0, resolution)
    zz = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    postures = codec.decode(zz)
    right = ArmKinematics("r").forward(postures[:, :5])[:, 2].reshape(resolution, resolution) * 100
    left = ArmKinematics("l").forward(postures[:, 5:])[:, 2].reshape(resolution, resolution) * 100
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    im = ax.imshow(right, origin="lower", extent=(-1, 1, -1, 1), cmap="viridis", alpha=0.85)
    cs = ax.contour(axis, axis, left, levels=8, colors="k", linewidths=0.7)
    ax.clabel(cs, fontsize=7, fmt="%.0f")
    fig.colorbar(im, ax=ax, label="right wrist height (cm); contours: left wrist height (cm)")
    points = np.linspace(-0.8, 0.8, grid)
    centres = np.array([(x, y) for y in points for x in points])
    for (x, y), img in zip(centres, render_postures(codec.decode(centres))):
        ax.add_artist(AnnotationBbox(OffsetImage(img, zoom=0.33), (x, y), frameon=True, pad=0.05))
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_xlabel("latent z1")
    ax.set_ylabel("latent z2")
    ax.set_title("Posture latent space: G(z) over [-1, 1]^2")
    _save(fig, path)


def save_image(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB uint8 image (H, W, 3) as a PNG file, atomically."""
    from PIL import Image

    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    fileio.save_figure(path, lambda tmp: Image.fromarray(image).save(tmp, format="PNG"))
