"""Training the posture VAE with PyTorch and exporting its encoder and decoder to ONNX.

The architecture is the paper's: 10 -> 6 (ReLU) -> 2 means + 2 log-sigmas;
2 -> 6 (ReLU) -> 10 (tanh); joint angles are divided by 180 so they lie in
[-1, 1]. The latent dimension k (``latent_dim``) and the hidden width are
knobs; ``per_arm`` trains one small VAE of one arm (5 -> hidden -> k/2),
shared by both arms (they are mirror-symmetric in joint space), and exports
it as a block-diagonal graph whose latent holds the right arm's block, then
the left's. Training follows the authors' code (Adam, lr 0.005, latent sampling
noise std 0.1) with the paper's 10 epochs and batch 32. torch is needed only
here (``pip install 'mirror-imitation[train]'``); the exported ONNX files are
run by :class:`mirror_imitation.posture.PostureCodec` with onnxruntime.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import __version__, fileio
from mirror_imitation.core.joints import MOVING_DOF, N_DOF, nmae_percent
from mirror_imitation.knobs import check_knobs, default_of, knob
from mirror_imitation.posture.babbling import BabblingConfig, BabblingDataset
from mirror_imitation.posture.codec import (
    DECODER_FILE,
    ENCODER_FILE,
    METRICS_FILE,
    SHOWCASE_FILE,
    PostureCodec,
    VAECodec,
    check_latent_dim,
    choose_showcase,
)
from mirror_imitation.torchload import require_torch

ANGLE_SCALE = 180.0
MAX_HIDDEN = 4096
"""The widest hidden layer ``train-vae`` trains (the defaults are 6 to 16 units): 4096 units take about
a megabyte of weights; a billion took torch's allocation error."""
BYTES_A_WEIGHT = 16
"""What one weight costs while training: float32 value, gradient and Adam's two moments."""


@dataclass(frozen=True)
class VAEConfig:
    """Knobs of VAE training (defaults: the paper's and the authors' code's; each knob gives ``train-vae`` an option)."""

    epochs: int = field(default=10, metadata=knob("--epochs", help="training epochs (the paper's)", minimum=1))
    batch_size: int = field(default=32, metadata=knob("--batch-size", help="batch size (the paper's)", minimum=1))
    lr: float = field(default=0.005, metadata=knob("--lr", help="Adam learning rate", positive=True))
    hidden: int | None = field(
        default=None,
        metadata=knob(
            "--hidden",
            help="width of the hidden layer",
            unset="6, the paper's, for k=2; 12 per arm; 16 otherwise",
            minimum=1,
        ),
    )
    noise_std: float = field(default=0.1, metadata=knob("--noise-std", help="std of the latent sampling noise"))
    kl_weight: float = field(default=0.03, metadata=knob("--kl-weight", help="weight of the KL term"))
    cycle_weight: float = field(
        default=1.0, metadata=knob("--cycle-weight", help="weight of ||H(G(z)) - z||^2 for z in [-1,1]^2")
    )
    seed: int = field(default=0, metadata=knob("--seed", help="training seed", minimum=0))
    latent_dim: int = field(
        default=2,
        metadata=knob("--latent-dim", help="k, the latent dimension, 1-10 (2: the paper's)", check=check_latent_dim),
    )
    per_arm: bool = field(
        default=False,
        metadata=knob(
            "--per-arm", help="one VAE of one arm shared by both arms: k/2 latent features each", option_default=True
        ),
    )
    dataset: BabblingConfig = field(default_factory=BabblingConfig)

    def __post_init__(self) -> None:
        check_knobs(self, "vae")
        check_latent_dim(self.latent_dim, self.per_arm)
        if self.hidden is None:
            object.__setattr__(self, "hidden", default_hidden(self.latent_dim, self.per_arm))
        check_hidden(int(self.hidden), self.latent_dim, self.per_arm)


def n_weights(hidden: int, latent_dim: int = 2, per_arm: bool = False) -> int:
    """The number of weights of :func:`build_model` (one arm's network with ``per_arm``)."""
    n_in, n_latent = (5, latent_dim // 2) if per_arm else (10, latent_dim)
    encoder = (n_in + 1) * hidden + 2 * (hidden + 1) * n_latent
    decoder = (n_latent + 1) * hidden + (hidden + 1) * n_in
    return encoder + decoder


def check_hidden(hidden: int, latent_dim: int = 2, per_arm: bool = False) -> None:
    """Refuse a hidden width above :data:`MAX_HIDDEN`, saying what it would cost to train.

    Raises:
        ValueError: one line naming ``--hidden``, the limit and the memory the width needs.
    """
    if hidden > MAX_HIDDEN:
        weights = n_weights(hidden, latent_dim, per_arm)
        raise ValueError(
            f"--hidden must be at most {MAX_HIDDEN} (the defaults are 6 to 16), got {hidden}: that width has "
            f"{weights:,} weights, {weights * BYTES_A_WEIGHT / 1e9:,.1f} GB while training"
        )


def default_hidden(latent_dim: int, per_arm: bool) -> int:
    """The hidden width when none is given: the paper's 6 for its k=2 VAE, 12 for a per-arm VAE, 16 otherwise.

    Measured on the test split (``train-vae``, seed 0): with 6 hidden units a
    k=6 VAE reconstructs to 7.47% NMAE, with 16 to 4.64%; a per-arm k=6 VAE
    to 5.87% with 6 per arm and 3.52% with 12.
    """
    if latent_dim == 2 and not per_arm:
        return 6
    return 12 if per_arm else 16


def _require_torch() -> Any:
    return require_torch("training the VAE needs PyTorch: pip install 'mirror-imitation[train]' (torch==2.13.0)")


def build_model(hidden: int = 6, latent_dim: int = 2, per_arm: bool = False) -> Any:
    """The VAE as a ``torch.nn.Module`` with ``encode(x) -> (mu, log_sigma)`` and ``decode(z)``.

    Inputs and outputs are angles divided by 180, (N, 10). With ``per_arm``
    one arm network (5 -> hidden -> k/2) codes each arm; the latent is the
    right arm's block, then the left arm's.
    """
    torch = _require_torch()
    nn = torch.nn
    arm = N_DOF // 2
    n_in, n_latent = (arm, latent_dim // 2) if per_arm else (N_DOF, latent_dim)

    class PostureVAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.per_arm = per_arm
            self.enc_hidden = nn.Linear(n_in, hidden)
            self.enc_mu = nn.Linear(hidden, n_latent)
            self.enc_log_sigma = nn.Linear(hidden, n_latent)
            self.dec_hidden = nn.Linear(n_latent, hidden)
            self.dec_out = nn.Linear(hidden, n_in)

        def _encode(self, x: Any) -> tuple[Any, Any]:
            h = torch.relu(self.enc_hidden(x))
            return self.enc_mu(h), self.enc_log_sigma(h)

        def _decode(self, z: Any) -> Any:
            return torch.tanh(self.dec_out(torch.relu(self.dec_hidden(z))))

        def encode(self, x: Any) -> tuple[Any, Any]:
            if not self.per_arm:
                return self._encode(x)
            (mu_r, ls_r), (mu_l, ls_l) = self._encode(x[:, :arm]), self._encode(x[:, arm:])
            return torch.cat([mu_r, mu_l], dim=1), torch.cat([ls_r, ls_l], dim=1)

        def decode(self, z: Any) -> Any:
            if not self.per_arm:
                return self._decode(z)
            return torch.cat([self._decode(z[:, :n_latent]), self._decode(z[:, n_latent:])], dim=1)

    return PostureVAE()


def train_model(
    train: np.ndarray, config: VAEConfig, log: Callable[[str], None] | None = None
) -> tuple[Any, list[float]]:
    """Train the VAE on postures (N, 10) in degrees; returns the model and the loss of each epoch."""
    torch = _require_torch()
    torch.manual_seed(config.seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a 10-6-2 network runs fastest and deterministically on one thread
    try:
        model = build_model(int(config.hidden or 6), config.latent_dim, config.per_arm)
        optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
        x_all = torch.tensor(train / ANGLE_SCALE, dtype=torch.float32)
        gen = torch.Generator().manual_seed(config.seed)
        losses: list[float] = []
        for epoch in range(config.epochs):
            order = torch.randperm(len(x_all), generator=gen)
            total = 0.0
            for start in range(0, len(x_all), config.batch_size):
                x = x_all[order[start : start + config.batch_size]]
                mu, log_sigma = model.encode(x)
                z = mu + torch.exp(log_sigma) * torch.randn(mu.shape, generator=gen) * config.noise_std
                recon = ((model.decode(z) - x) ** 2).sum(dim=1).mean()
                kl = (-0.5 * (1 + 2 * log_sigma - mu**2 - torch.exp(2 * log_sigma)).sum(dim=1)).mean()
                loss = recon + config.kl_weight * kl
                if config.cycle_weight > 0:
                    zr = torch.rand((len(x), config.latent_dim), generator=gen) * 2 - 1
                    loss = (
                        loss + config.cycle_weight * ((model.encode(model.decode(zr))[0] - zr) ** 2).sum(dim=1).mean()
                    )
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(x)
            losses.append(total / len(x_all))
            finite = math.isfinite(losses[-1]) and all(bool(torch.isfinite(w).all()) for w in model.parameters())
            if not finite:
                raise ValueError(_diverged(losses[-1], epoch + 1, config.lr))
            if log:
                log(f"epoch {epoch + 1}/{config.epochs}: loss {losses[-1]:.5f}")
        return model.eval(), losses
    finally:
        torch.set_num_threads(threads)


def _diverged(loss: float, epoch: int, lr: float) -> str:
    """The error of a training whose loss or weights stopped being finite."""
    what = f"loss is {loss}" if not math.isfinite(loss) else "weights are not finite"
    return (
        f"the VAE's training diverged at epoch {epoch} (its {what}) with --lr {lr:g}; nothing was written: "
        f"give a smaller --lr (the default is {default_of(VAEConfig, 'lr'):g})"
    )


def _dense(name: str, inp: str, out: str, layer: Any, nodes: list[Any], inits: list[Any], blocks: int = 1) -> None:
    """A Gemm node of a linear layer; ``blocks`` = 2 repeats its weights block-diagonally (one per arm)."""
    from onnx import helper, numpy_helper

    w = layer.weight.detach().numpy().astype(np.float32)
    b = layer.bias.detach().numpy().astype(np.float32)
    if blocks > 1:
        rows, cols = w.shape
        full = np.zeros((rows * blocks, cols * blocks), np.float32)
        for i in range(blocks):
            full[i * rows : (i + 1) * rows, i * cols : (i + 1) * cols] = w
        w, b = full, np.tile(b, blocks)
    inits += [numpy_helper.from_array(w, f"{name}.W"), numpy_helper.from_array(b, f"{name}.b")]
    nodes.append(helper.make_node("Gemm", [inp, f"{name}.W", f"{name}.b"], [out], transB=1, name=name))


def _graph_model(name: str, inp: tuple[str, int], out: tuple[str, int], nodes: list[Any], inits: list[Any]) -> Any:
    from onnx import TensorProto, checker, helper

    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(inp[0], TensorProto.FLOAT, ["N", inp[1]])],
        [helper.make_tensor_value_info(out[0], TensorProto.FLOAT, ["N", out[1]])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="mirror-imitation")
    model.ir_version = 8
    checker.check_model(model)
    return model


def export_onnx(model: Any, folder: str | Path) -> None:
    """Write the encoder (posture in degrees -> latent mean) and decoder (latent -> degrees) as ONNX files."""
    from onnx import helper, numpy_helper

    blocks = 2 if model.per_arm else 1
    k = model.enc_mu.out_features * blocks
    scale = np.array(1.0 / ANGLE_SCALE, np.float32)
    nodes: list[Any] = [helper.make_node("Mul", ["posture", "scale"], ["x"])]
    inits: list[Any] = [numpy_helper.from_array(scale, "scale")]
    _dense("enc_hidden", "x", "h_pre", model.enc_hidden, nodes, inits, blocks)
    nodes.append(helper.make_node("Relu", ["h_pre"], ["h"]))
    _dense("enc_mu", "h", "latent", model.enc_mu, nodes, inits, blocks)
    encoder = _graph_model("posture_encoder", ("posture", N_DOF), ("latent", k), nodes, inits)

    nodes = []
    inits = [numpy_helper.from_array(np.array(ANGLE_SCALE, np.float32), "scale")]
    _dense("dec_hidden", "latent", "h_pre", model.dec_hidden, nodes, inits, blocks)
    nodes.append(helper.make_node("Relu", ["h_pre"], ["h"]))
    _dense("dec_out", "h", "y_pre", model.dec_out, nodes, inits, blocks)
    nodes += [helper.make_node("Tanh", ["y_pre"], ["y"]), helper.make_node("Mul", ["y", "scale"], ["posture"])]
    decoder = _graph_model("posture_decoder", ("latent", k), ("posture", N_DOF), nodes, inits)

    out = Path(folder)
    fileio.write_bytes(out / ENCODER_FILE, encoder.SerializeToString())
    fileio.write_bytes(out / DECODER_FILE, decoder.SerializeToString())


def evaluate_codec(codec: PostureCodec, test: np.ndarray, seed: int = 0, n_latent: int = 10_000) -> dict[str, float]:
    """The codec's quality: NMAE of G(H(x)) against x on ``test``, and the latent round trip.

    ``latent_roundtrip`` is the mean ||H(G(z)) - z|| over z uniform in [-1, 1]^k,
    the accuracy the paper suggests also caring about.
    """
    recon = codec.project(test)
    z = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_latent, codec.latent_dim))
    roundtrip = np.linalg.norm(codec.encode(codec.decode(z)) - z, axis=1)
    return {
        "test_nmae_percent": round(nmae_percent(recon, test), 4),
        "test_nmae_moving_percent": round(nmae_percent(recon, test, MOVING_DOF), 4),
        "latent_roundtrip": round(float(roundtrip.mean()), 5),
    }


def train_vae(
    out: str | Path,
    config: VAEConfig = VAEConfig(),
    data: BabblingDataset | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train, export and evaluate a VAE into folder ``out``; returns the metrics written.

    Writes ``encoder.onnx``, ``decoder.onnx``, ``metrics.json`` (with the
    config and seed) and ``latent.png`` (the paper's Fig. 1 left).
    """
    from mirror_imitation.figures import plot_latent_plane
    from mirror_imitation.posture.babbling import load_or_build

    torch = _require_torch()
    data = data or load_or_build(config.dataset, log=log)
    t0 = time.perf_counter()
    model, losses = train_model(data.train, config, log)
    seconds = time.perf_counter() - t0
    out = Path(out)
    export_onnx(model, out)
    codec = VAECodec(out)
    metrics: dict[str, Any] = {
        **evaluate_codec(codec, data.test, seed=config.seed),
        "train_seconds": round(seconds, 2),
        "epoch_losses": [round(v, 6) for v in losses],
        "n_train": int(len(data.train)),
        "n_test": int(len(data.test)),
        "config": asdict(config),
        "torch_version": torch.__version__,
        "package_version": __version__,
    }
    fileio.write_json(out / METRICS_FILE, metrics)
    # Showcase postures: the most different of the codes of 2,000 real training postures.
    candidates = codec.encode(data.train[:2000])
    candidates = candidates[np.all(np.abs(candidates) <= 1.0, axis=1)]
    showcase = choose_showcase(codec, candidates)
    fileio.write_json(
        out / SHOWCASE_FILE, {"latents": showcase.round(6).tolist(), "how": choose_showcase.__doc__.splitlines()[0]}
    )
    plot_latent_plane(VAECodec(out), out / "latent.png")
    return metrics
