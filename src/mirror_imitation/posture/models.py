"""The posture model of a config: the packaged VAE, a VAE folder, a cached VAE of another shape, or the identity.

The posture models are entries of :data:`POSTURE_MODELS` (a
:class:`~mirror_imitation.registry.Registry`; a package adds one through the
entry-point group ``mirror_imitation.posture_models``): each is a factory
``(vae_dir, latent_dim, per_arm) -> PostureCodec``. :func:`make_codec` builds
the codec a run asks for. VAEs of a latent
dimension k other than the packaged one's (k = 2), or with one latent block
per arm, are trained with ``train-vae``'s defaults (seed 0, the default
babbling dataset) the first time they are asked for and cached under the
package's cache folder, named by the hash of their training config; this
needs the ``train`` extra (torch). Later runs read the cached ONNX files.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from mirror_imitation import fileio
from mirror_imitation.posture.codec import (
    DECODER_FILE,
    ENCODER_FILE,
    IdentityCodec,
    PostureCodec,
    VAECodec,
    check_latent_dim,
    default_vae_dir,
)
from mirror_imitation.registry import Registry

_log = logging.getLogger(__name__)


def vae_cache_dir(latent_dim: int, per_arm: bool) -> Path:
    """Where the VAE of this shape, trained with the default config, lives in the cache."""
    from mirror_imitation.posture.vae import VAEConfig

    config = VAEConfig(latent_dim=latent_dim, per_arm=per_arm)
    digest = hashlib.sha256(json.dumps(asdict(config), sort_keys=True).encode()).hexdigest()[:12]
    return fileio.cache_dir() / "vae" / f"k{latent_dim}{'-arms' if per_arm else ''}-{digest}"


def shaped_vae(latent_dim: int, per_arm: bool) -> Path:
    """The folder of the VAE with ``latent_dim`` and ``per_arm`` (trained and cached on first use)."""
    check_latent_dim(latent_dim, per_arm)
    if latent_dim == 2 and not per_arm:
        return default_vae_dir()
    folder = vae_cache_dir(latent_dim, per_arm)
    if (folder / ENCODER_FILE).is_file() and (folder / DECODER_FILE).is_file():
        return folder
    try:
        from mirror_imitation.posture.vae import VAEConfig, train_vae
    except ModuleNotFoundError as err:  # pragma: no cover - the train extra is installed in CI
        raise ModuleNotFoundError(
            f"a VAE with k={latent_dim}{' per arm' if per_arm else ''} is not cached yet and training it needs "
            "PyTorch: pip install 'mirror-imitation[train]'"
        ) from err
    fileio.check_cache_writable(folder, f"the VAE with k={latent_dim}")
    _log.info("training the VAE with k=%d%s once (cached in %s)", latent_dim, " per arm" if per_arm else "", folder)
    scratch = folder.with_name(folder.name + ".partial")
    shutil.rmtree(scratch, ignore_errors=True)
    train_vae(scratch, VAEConfig(latent_dim=latent_dim, per_arm=per_arm))
    try:
        scratch.rename(folder)
    except OSError:  # another process finished the same VAE first
        shutil.rmtree(scratch, ignore_errors=True)
    return folder


def vae_codec(vae_dir: str | Path | None = None, latent_dim: int = 2, per_arm: bool = False) -> PostureCodec:
    """The VAE in ``vae_dir``, or else the VAE of ``latent_dim`` and ``per_arm`` (:func:`shaped_vae`)."""
    return VAECodec(vae_dir if vae_dir else shaped_vae(latent_dim, per_arm))


def identity_codec(vae_dir: str | Path | None = None, latent_dim: int = 2, per_arm: bool = False) -> PostureCodec:
    """The identity posture model (its latent is the 8 moving joints; the VAE settings do not apply)."""
    return IdentityCodec()


PostureModelFactory = Callable[..., PostureCodec]
"""``factory(vae_dir=None, latent_dim=2, per_arm=False) -> PostureCodec``."""

POSTURE_MODELS: Registry[PostureModelFactory] = Registry("posture model", "mirror_imitation.posture_models")
"""The posture models a config may name (``posture.model``), by name."""
POSTURE_MODELS.register(
    "vae", vae_codec, doc="the VAE: the packaged one (k = 2), posture.vae_dir, or one of another shape (trained once)"
)
POSTURE_MODELS.register("identity", identity_codec, doc="the joint angles scaled to [-1, 1]: 8 moving joints")


def make_codec(
    model: str = "vae", vae_dir: str | Path | None = None, latent_dim: int = 2, per_arm: bool = False
) -> PostureCodec:
    """The codec of the posture model ``model`` (an entry of :data:`POSTURE_MODELS`); the error lists the models."""
    factory = POSTURE_MODELS.load(model)
    return factory(vae_dir=vae_dir, latent_dim=latent_dim, per_arm=per_arm)
