"""Figures like the paper's: the posture latent plane (Fig. 1), the kept pairs, the imitations (Fig. 2).

Every figure is a ``matplotlib.figure.Figure`` drawn on its own Agg canvas:
nothing touches pyplot's global state or the backend a user has chosen.
Figures are written atomically as PNG files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import nmae_per_posture
from mirror_imitation.core.kinematics import ArmKinematics
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import DEFAULT_BODY, Body, make_body
from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.camera import Camera

CLOSE_UP = dict(eye=(-1.0, 0.0, 0.28), target=(0.0, 0.0, 0.25), fov_deg=50.0, size=160)
"""Camera settings of the small renderings in figures: the upper body, larger."""

IMAGE_FORMATS: dict[str, str] = {
    ".png": "PNG",
    ".jpg": "JPEG",
    ".jpeg": "JPEG",
    ".bmp": "BMP",
    ".tif": "TIFF",
    ".tiff": "TIFF",
    ".webp": "WEBP",
}
"""File suffixes :func:`save_image` writes, and the PIL format of each."""


def new_figure(figsize: tuple[float, float]) -> Any:
    """A new figure on its own Agg canvas (no pyplot, no global backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def save_figure_png(fig: Any, path: str | Path) -> None:
    """Write a figure as a PNG file, atomically."""
    fileio.save_figure(path, lambda tmp: fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png"))


class PostureRenderer:
    """Small renderings of the robot (upper-body close-up), one body per cover colour, kept until :meth:`close`.

    The mirror view is the plain view flipped left-right (as the bodies
    render it), so one body serves both; loading a body takes about a second.
    """

    def __init__(self, body: str = DEFAULT_BODY) -> None:
        self.body = body
        self._robots: dict[tuple[float, ...], Body] = {}

    def __call__(
        self, postures: np.ndarray, color: str | Sequence[float] = "red", crop: bool = True, mirror: bool = False
    ) -> list[np.ndarray]:
        """The renderings of each posture (flipped if ``mirror``; without the legs if ``crop``)."""
        rgb = parse_color(color)
        if rgb not in self._robots:
            self._robots[rgb] = make_body(self.body, Appearance(color=rgb), Camera(**CLOSE_UP))  # type: ignore[arg-type]
        robot = self._robots[rgb]
        images = []
        for p in np.atleast_2d(postures):
            robot.set_posture(p)
            img = robot.render()
            img = np.ascontiguousarray(img[:, ::-1]) if mirror else img
            images.append(img[: int(0.78 * len(img))] if crop else img)  # drop the legs
        return images

    def close(self) -> None:
        """Close every body (idempotent)."""
        for robot in self._robots.values():
            robot.close()
        self._robots.clear()

    def __enter__(self) -> PostureRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_postures(
    postures: np.ndarray,
    color: str | Sequence[float] = "red",
    crop: bool = True,
    mirror: bool = False,
    body: str = DEFAULT_BODY,
) -> list[np.ndarray]:
    """Small renderings of the robot in each posture (upper-body close-up; flipped if ``mirror``)."""
    with PostureRenderer(body) as render:
        return render(postures, color, crop, mirror)


def latent_plane_points(plane: np.ndarray, k: int) -> np.ndarray:
    """Points (N, 2) of the plane of the first two latent axes as k-d latent points (other axes 0)."""
    out = np.zeros((len(plane), k))
    out[:, : min(2, k)] = plane[:, : min(2, k)]
    return out


def _plane(latents: np.ndarray) -> np.ndarray:
    """The first two coordinates of latent points (a 1-d latent gets a zero second axis)."""
    z = np.atleast_2d(np.asarray(latents, dtype=np.float64))
    return z[:, :2] if z.shape[1] >= 2 else np.hstack([z, np.zeros((len(z), 1))])


def plot_latent_plane(codec: PostureCodec, path: str | Path, grid: int = 5, resolution: int = 81) -> None:
    """Fig. 1 left: the latent plane [-1, 1]^2 coloured by the decoded right wrist's height,
    with the left wrist's height as contour lines and the decoded robot drawn at a grid of points.

    For k > 2 the plane is that of the first two latent axes, the others at 0.
    """
    from matplotlib.offsetbox import AnnotationBbox, OffsetImage

    axis = np.linspace(-1.0, 1.0, resolution)
    zz = latent_plane_points(np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2), codec.latent_dim)
    postures = codec.decode(zz)
    right = ArmKinematics("r").forward(postures[:, :5])[:, 2].reshape(resolution, resolution) * 100
    left = ArmKinematics("l").forward(postures[:, 5:])[:, 2].reshape(resolution, resolution) * 100
    fig = new_figure((7.5, 6.5))
    ax = fig.subplots()
    im = ax.imshow(right, origin="lower", extent=(-1, 1, -1, 1), cmap="viridis", alpha=0.85)
    cs = ax.contour(axis, axis, left, levels=8, colors="k", linewidths=0.7)
    ax.clabel(cs, fontsize=7, fmt="%.0f")
    fig.colorbar(im, ax=ax, label="right wrist height (cm); contours: left wrist height (cm)")
    points = np.linspace(-0.8, 0.8, grid)
    centres = np.array([(x, y) for y in points for x in points])
    decoded = codec.decode(latent_plane_points(centres, codec.latent_dim))
    for (x, y), img in zip(centres, render_postures(decoded), strict=True):
        ax.add_artist(AnnotationBbox(OffsetImage(img, zoom=0.33), (x, y), frameon=True, pad=0.05))
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_xlabel("latent z1")
    ax.set_ylabel("latent z2")
    ax.set_title("Posture latent space: G(z) over [-1, 1]^2")
    save_figure_png(fig, path)


def save_image(path: str | Path, image: np.ndarray) -> None:
    """Write an RGB uint8 image (H, W, 3) atomically, in the format its name asks for (.png, .jpg, ...).

    Raises:
        ValueError: the image is not (H, W, 3) uint8, or the name's suffix is not an image format.
    """
    from PIL import Image

    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    fmt = IMAGE_FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise ValueError(f"{path}: name the image file with one of {', '.join(sorted(IMAGE_FORMATS))}")
    fileio.save_figure(path, lambda tmp: Image.fromarray(image).save(tmp, format=fmt))


def plot_pairs(values: np.ndarray, kept: np.ndarray, path: str | Path) -> None:
    """Fig. 1 right: the value H(p) of every phase-1 frame; kept pairs red, redundant ones green.

    For k > 2 the first two latent axes are drawn.
    """
    values = _plane(values)
    fig = new_figure((6.5, 6))
    ax = fig.subplots()
    ax.plot(values[:, 0], values[:, 1], color="0.8", lw=0.6, zorder=1, label="babbling path")
    ax.scatter(
        values[~kept, 0], values[~kept, 1], s=9, c="tab:green", zorder=2, label=f"redundant ({int((~kept).sum())})"
    )
    ax.scatter(values[kept, 0], values[kept, 1], s=22, c="tab:red", zorder=3, label=f"kept ({int(kept.sum())})")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel("latent z1")
    ax.set_ylabel("latent z2")
    ax.set_title(f"Phase 1: {len(values)} frames at the mirror")
    ax.legend(loc="upper right", fontsize=8)
    save_figure_png(fig, path)


def plot_imitations(
    shown: np.ndarray,
    taken: np.ndarray,
    target: np.ndarray,
    path: str | Path,
    twin_color: str = "red",
    mirror: bool = True,
    body: str = DEFAULT_BODY,
    title: str = "Showcase postures",
    raw: np.ndarray | None = None,
    render: PostureRenderer | None = None,
    twin_render: PostureRenderer | None = None,
) -> None:
    """Fig. 2: the twin's postures above, the imitator's below (seen in its mirror), with each NMAE.

    With ``raw`` (the twin's actual postures, as the imitator should take
    them) each column also shows the raw NMAE beside the projected one.
    ``render`` (a :class:`PostureRenderer` of ``body``) lets several figures share their bodies;
    ``twin_render`` renders the twin when it is a body of another shape.
    """
    with PostureRenderer(body) as own:
        top = (twin_render or render or own)(shown, twin_color)
        bottom = (render or own)(taken, "red", mirror=mirror)
    errors = nmae_per_posture(taken, target)
    raw_errors = None if raw is None else nmae_per_posture(taken, raw)
    n = len(top)
    fig = new_figure((1.9 * n, 3.9))
    axes = fig.subplots(2, n, squeeze=False)
    for i in range(n):
        axes[0, i].imshow(top[i])
        axes[1, i].imshow(bottom[i])
        label = f"{errors[i]:.1f}%" if raw_errors is None else f"{errors[i]:.1f}% | raw {raw_errors[i]:.1f}%"
        axes[1, i].set_title(label, fontsize=8 if raw_errors is not None else 9)
        for ax in axes[:, i]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel("twin", fontsize=9)
    axes[1, 0].set_ylabel("imitator" + (" (mirror)" if mirror else ""), fontsize=9)
    summary = f"{title}: mean NMAE {errors.mean():.2f}%"
    if raw_errors is not None:
        summary += f" projected, {raw_errors.mean():.2f}% against the twin's actual postures (raw)"
    fig.suptitle(summary, fontsize=10)
    save_figure_png(fig, path)


def plot_phase2_latents(stored: np.ndarray, targets: np.ndarray, answers: np.ndarray, path: str | Path) -> None:
    """Where the memory answered: an arrow from each target's latent point H(target) to the answer A(q)."""
    from matplotlib.patches import Rectangle

    stored, targets, answers = _plane(stored), _plane(targets), _plane(answers)
    fig = new_figure((6.5, 6))
    ax = fig.subplots()
    ax.scatter(stored[:, 0], stored[:, 1], s=14, c="tab:red", alpha=0.5, label="stored values")
    ax.quiver(
        targets[:, 0],
        targets[:, 1],
        answers[:, 0] - targets[:, 0],
        answers[:, 1] - targets[:, 1],
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.003,
        color="tab:blue",
    )
    ax.scatter(targets[:, 0], targets[:, 1], s=10, c="k", label="targets H(x)")
    lim = max(1.05, float(np.abs(np.vstack([stored, targets, answers])).max()) + 0.05)
    ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, ls="--", lw=0.8, ec="0.5"))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("latent z1")
    ax.set_ylabel("latent z2")
    ax.set_title("Phase 2: target latent -> memory answer")
    ax.legend(loc="upper right", fontsize=8)
    save_figure_png(fig, path)


def plot_selfmodel_curves(info: dict[str, Any], path: str | Path) -> None:
    """The self-model's training curve: each arm's training and held-out loss by epoch (log scale)."""
    fig = new_figure((6.0, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    for side, (train, held) in enumerate(zip(info.get("train_loss", []), info.get("heldout_loss", []), strict=True)):
        arm = ("right", "left")[side]
        epochs = np.arange(1, len(train) + 1)
        ax.plot(epochs, train, color=f"C{side}", label=f"{arm} arm, training frames")
        if np.isfinite(np.array([np.nan if v is None else v for v in held], dtype=float)).any():
            ax.plot(epochs, held, color=f"C{side}", linestyle="--", label=f"{arm} arm, held-out movements")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (joints over their ranges)")
    train, held = info.get("train_nmae_percent"), info.get("heldout_nmae_percent")
    errors = f"train {float(train or 'nan'):.2f}%, held out {float(held or 'nan'):.2f}% NMAE".replace("nan%", "-")
    ax.set_title(f"The self-model's training ({errors})", fontsize=9)
    ax.legend(fontsize=7)
    save_figure_png(fig, path)
