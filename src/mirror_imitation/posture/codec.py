"""The posture codec: the frozen VAE's encoder H and decoder G, run with onnxruntime.

H maps a posture (10 angles in degrees) to its 2 latent features (the VAE's
mean); G maps 2 latent features back to a posture. Both are ONNX files that
take and give degrees (the scaling by 1/180 is inside the graphs), so the
codec needs neither torch nor the training code. A trained default ships in
the package (``mirror_imitation/data/vae``), made by
``mirror-imitation train-vae`` with a recorded seed.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from mirror_imitation.core.joints import RANGE_SPAN_DEG, as_postures

ENCODER_FILE = "encoder.onnx"
DECODER_FILE = "decoder.onnx"
METRICS_FILE = "metrics.json"
SHOWCASE_FILE = "showcase.json"
LATENT_DIM = 2
N_SHOWCASE = 8


def default_vae_dir() -> Path:
    """The folder of the VAE that ships with the package."""
    return Path(str(resources.files("mirror_imitation") / "data" / "vae"))


def _session(path: Path) -> object:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), sess_options=options, providers=["CPUExecutionProvider"])
    except Exception as err:
        raise ValueError(
            f"{path} is not a readable ONNX model ({err}); train the VAE again with mirror-imitation train-vae"
        ) from err


class PostureCodec:
    """Encode postures to latent points (H) and decode latent points to postures (G).

    Example::

        codec = PostureCodec.default()
        z = codec.encode(posture)        # (2,) float64
        p = codec.decode(z)              # (10,) degrees
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        missing = [f for f in (ENCODER_FILE, DECODER_FILE) if not (self.folder / f).is_file()]
        if missing:
            raise FileNotFoundError(
                f"{self.folder} lacks {', '.join(missing)}; train a VAE there with "
                f"`mirror-imitation train-vae --out {self.folder}` or use the default VAE"
            )
        self._encoder = _session(self.folder / ENCODER_FILE)
        self._decoder = _session(self.folder / DECODER_FILE)
        metrics = self.folder / METRICS_FILE
        self.metrics: dict[str, object] = json.loads(metrics.read_text()) if metrics.is_file() else {}
        shape = self._decoder.get_inputs()[0].shape  # type: ignore[attr-defined]
        self.latent_dim: int = shape[1] if isinstance(shape[1], int) else LATENT_DIM
        """The dimension of the latent space (the values of the memory)."""

    @classmethod
    def default(cls) -> PostureCodec:
        """The VAE that ships with the package."""
        return cls(default_vae_dir())

    def encode(self, postures: object) -> np.ndarray:
        """H: postures (N, 10) or (10,) in degrees -> latent means (N, 2) or (2,), float64.

        Postures are validated and clamped into the paper's ranges first.
        """
        single = np.ndim(postures) == 1
        x = as_postures(postures).astype(np.float32)
        (z,) = self._encoder.run(None, {"posture": x})  # type: ignore[attr-defined]
        z = np.asarray(z, dtype=np.float64)
        return z[0] if single else z

    def decode(self, latents: object) -> np.ndarray:
        """G: latent points (N, 2) or (2,) -> postures (N, 10) or (10,) in degrees, float64.

        The output is the decoder's raw answer; a robot clamps it into range when it takes it.
        """
        z = np.asarray(latents, dtype=np.float64)
        single = z.ndim == 1
        z2 = np.atleast_2d(z)
        if z2.ndim != 2 or z2.shape[1] != LATENT_DIM or not np.isfinite(z2).all():
            raise ValueError(
                f"latent points must be finite arrays of shape (N, {LATENT_DIM}) or ({LATENT_DIM},), got shape {z.shape}"
            )
        (p,) = self._decoder.run(None, {"latent": z2.astype(np.float32)})  # type: ignore[attr-defined]
        p = np.asarray(p, dtype=np.float64)
        return p[0] if single else p

    def project(self, postures: object) -> np.ndarray:
        """G(H(x)): the nearest posture the VAE can express (its manifold)."""
        return self.decode(self.encode(postures))

    def showcase_latents(self) -> np.ndarray:
        """The 8 fixed latent points of the showcase postures (Fig. 2), (8, 2).

        Read from ``showcase.json`` in the VAE folder (written by train-vae);
        a folder without one gets :func:`choose_showcase` over a latent grid.
        """
        path = self.folder / SHOWCASE_FILE
        if path.is_file():
            z = np.array(json.loads(path.read_text())["latents"], dtype=np.float64)
            if z.ndim != 2 or z.shape[1] != LATENT_DIM:
                raise ValueError(f"{path} must hold 'latents': a list of {LATENT_DIM}-d points")
            return z
        axis = np.linspace(-0.8, 0.8, 17)
        return choose_showcase(self, np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, LATENT_DIM))


def choose_showcase(codec: PostureCodec, candidates: np.ndarray, n: int = N_SHOWCASE) -> np.ndarray:
    """Pick ``n`` latent points whose decoded postures differ most (farthest-point sampling).

    The first point is the candidate whose posture is farthest from the
    candidates' mean posture; each next one maximises its smallest
    range-normalised L1 distance to the points already picked. Deterministic.
    """
    z = np.asarray(candidates, dtype=np.float64)
    postures = as_postures(codec.decode(z)) / RANGE_SPAN_DEG
    dist = np.abs(postures - postures.mean(axis=0)).sum(axis=1)
    picked = [int(np.argmax(dist))]
    nearest = np.abs(postures - postures[picked[0]]).sum(axis=1)
    while len(picked) < n:
        picked.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, np.abs(postures - postures[picked[-1]]).sum(axis=1))
    return z[picked]
