"""The posture codec: H maps a posture to its latent features (the memory's values), G maps them back.

Two codecs follow one interface, :class:`PostureCodec`:

- :class:`VAECodec`, the frozen VAE's encoder H and decoder G run with
  onnxruntime. Both are ONNX files that take and give degrees (the scaling
  by 1/180 is inside the graphs), so the codec needs neither torch nor the
  training code. The latent dimension k is read from the graphs; a VAE
  trained per arm (``train-vae --per-arm``) has one latent block per arm.
  A trained default (k = 2, the paper's) ships in the package
  (``mirror_imitation/data/vae``), made by ``mirror-imitation train-vae``
  with a recorded seed.
- :class:`IdentityCodec`, the control: the latent features are the 8
  moving joint angles themselves, scaled to [-1, 1]; it shows what the VAE
  costs.

Codecs with arm blocks (:attr:`PostureCodec.arm_blocks`) let the memory
associate each arm on its own (the right arm's block first).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from mirror_imitation.core.joints import MOVING_DOF, N_DOF, PAPER_RANGES_DEG, RANGE_SPAN_DEG, as_postures

ENCODER_FILE = "encoder.onnx"
DECODER_FILE = "decoder.onnx"
METRICS_FILE = "metrics.json"
SHOWCASE_FILE = "showcase.json"
LATENT_DIM = 2
"""The paper's latent dimension (the packaged VAE's)."""
MAX_LATENT_DIM = 10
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
    """What every posture codec offers: ``encode`` (H), ``decode`` (G), ``project`` and the showcase.

    Subclasses set :attr:`latent_dim`, :attr:`arm_blocks` and :attr:`name`
    and implement :meth:`_encode` and :meth:`_decode` on validated arrays.

    Example::

        codec = PostureCodec.default()
        z = codec.encode(posture)        # (k,) float64
        p = codec.decode(z)              # (10,) degrees
    """

    latent_dim: int = LATENT_DIM
    """k, the dimension of the latent space (the values of the memory)."""
    arm_blocks: tuple[int, int] | None = None
    """Sizes of the right arm's and the left arm's latent blocks, or None when the latent mixes both arms."""
    name: str = ""
    metrics: dict[str, object]

    @classmethod
    def default(cls) -> VAECodec:
        """The VAE that ships with the package."""
        return VAECodec(default_vae_dir())

    def _encode(self, postures: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _decode(self, latents: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def encode(self, postures: object) -> np.ndarray:
        """H: postures (N, 10) or (10,) in degrees -> latent points (N, k) or (k,), float64.

        Postures are validated and clamped into the paper's ranges first.
        """
        single = np.ndim(postures) == 1
        z = np.asarray(self._encode(as_postures(postures)), dtype=np.float64)
        return z[0] if single else z

    def decode(self, latents: object) -> np.ndarray:
        """G: latent points (N, k) or (k,) -> postures (N, 10) or (10,) in degrees, float64.

        The output is the codec's raw answer; a robot clamps it into range when it takes it.
        """
        z = np.asarray(latents, dtype=np.float64)
        single = z.ndim == 1
        z2 = np.atleast_2d(z)
        k = self.latent_dim
        if z2.ndim != 2 or z2.shape[1] != k or not np.isfinite(z2).all():
            raise ValueError(f"latent points must be finite arrays of shape (N, {k}) or ({k},), got shape {z.shape}")
        p = np.asarray(self._decode(z2), dtype=np.float64)
        return p[0] if single else p

    def project(self, postures: object) -> np.ndarray:
        """G(H(x)): the nearest posture the codec can express (its manifold)."""
        return self.decode(self.encode(postures))

    def showcase_latents(self) -> np.ndarray:
        """The 8 fixed latent points of the showcase postures (Fig. 2), (8, k): the most different of a fixed sample."""
        rng = np.random.default_rng(0)
        if self.latent_dim == 2:
            axis = np.linspace(-0.8, 0.8, 17)
            candidates = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
        else:
            candidates = rng.uniform(-0.8, 0.8, size=(2000, self.latent_dim))
        return choose_showcase(self, candidates)


class VAECodec(PostureCodec):
    """The frozen VAE of a folder (``encoder.onnx``, ``decoder.onnx``, optional ``metrics.json``)."""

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
        self.metrics = json.loads(metrics.read_text()) if metrics.is_file() else {}
        shape = self._decoder.get_inputs()[0].shape  # type: ignore[attr-defined]
        self.latent_dim = shape[1] if isinstance(shape[1], int) else LATENT_DIM
        config = self.metrics.get("config")
        if isinstance(config, dict) and config.get("per_arm"):
            half = self.latent_dim // 2
            self.arm_blocks = (half, half)
        self.name = f"vae:{self.folder}"

    def _encode(self, postures: np.ndarray) -> np.ndarray:
        (z,) = self._encoder.run(None, {"posture": postures.astype(np.float32)})  # type: ignore[attr-defined]
        return z

    def _decode(self, latents: np.ndarray) -> np.ndarray:
        (p,) = self._decoder.run(None, {"latent": latents.astype(np.float32)})  # type: ignore[attr-defined]
        return p

    def showcase_latents(self) -> np.ndarray:
        """The showcase's latent points, from ``showcase.json`` (written by train-vae) if the folder has one."""
        path = self.folder / SHOWCASE_FILE
        if not path.is_file():
            return super().showcase_latents()
        z = np.array(json.loads(path.read_text())["latents"], dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise ValueError(f"{path} must hold 'latents': a list of {self.latent_dim}-d points")
        return z


_CENTER = PAPER_RANGES_DEG.mean(axis=1)
_HALF_SPAN = RANGE_SPAN_DEG / 2.0


class IdentityCodec(PostureCodec):
    """The control codec: the 8 moving joint angles scaled to [-1, 1] (wrist_prosup decodes to 0).

    Its latent box [-1, 1]^8 is the whole joint range, so babbling in it
    draws uniform postures; its blocks are the right arm's 4 angles, then the left's.
    """

    latent_dim = len(MOVING_DOF)
    arm_blocks = (len(MOVING_DOF) // 2, len(MOVING_DOF) // 2)
    name = "identity"

    def __init__(self) -> None:
        self.metrics = {}

    def _encode(self, postures: np.ndarray) -> np.ndarray:
        return (postures[:, MOVING_DOF] - _CENTER[MOVING_DOF]) / _HALF_SPAN[MOVING_DOF]

    def _decode(self, latents: np.ndarray) -> np.ndarray:
        out = np.zeros((len(latents), N_DOF))
        out[:, MOVING_DOF] = _CENTER[MOVING_DOF] + latents * _HALF_SPAN[MOVING_DOF]
        return out


def check_latent_dim(k: object, per_arm: bool = False) -> int:
    """k must be a whole number from 1 to 10, and even for a per-arm VAE (one block per arm)."""
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_LATENT_DIM:
        raise ValueError(
            f"the latent dimension k (--latent-dim) must be a whole number from 1 to {MAX_LATENT_DIM}, got {k!r}"
        )
    if per_arm and k % 2:
        raise ValueError(f"a per-arm VAE splits k into two equal arm blocks: --latent-dim must be even, got {k}")
    return k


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
