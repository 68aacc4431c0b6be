"""Training the self-model with PyTorch: one small CNN per arm on that arm's self-images, exported as numpy weights.

The network is :mod:`~mirror_imitation.perception.selfnet`'s (there without
torch, as the ONNX graph the runtime runs). Training is AdamW with a
one-cycle schedule on the arm's 4 moving joints over their ranges (the
wrist_prosup never moves: it has no weight in the loss or the score); the
last ``holdout`` of the babbling *movements* (whole movements: neighbouring
frames are near copies) is held out as validation. Deterministic on one
machine: ``torch.manual_seed``, deterministic algorithms, 2 threads, and the
batches' order and augmentation drawn from a numpy generator of the seed. A
loss that is not finite stops the training with an error that names the
epoch and the learning rate; nothing is written. torch is needed only here
(``pip install -e ".[train]"``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mirror_imitation.perception.selfaugment import Augmenter, parse_augment
from mirror_imitation.perception.selfnet import (
    ARM_MOVING,
    BN_EPS,
    GROUPS,
    NetSettings,
    NetWeights,
    feature_side,
    scaled_joints,
)
from mirror_imitation.torchload import require_torch as load_torch

THREADS = 2
"""Training threads (fixed, so a model is the same on every run of one machine)."""
SMOOTH_L1_BETA = 0.05
"""Where smooth L1 turns from quadratic to linear, in joint ranges over 2 (about 2.5% of a range)."""


class SelfModelDiverged(ValueError):
    """A training loss was not finite."""


def require_torch() -> Any:
    """torch (its threads waiting passively: :mod:`mirror_imitation.torchload`), or one error line that says which
    extra to install."""
    return load_torch(
        'training the self-model needs PyTorch: pip install -e ".[train]" (torch==2.13.0); '
        "a self-model already in the cache runs without it"
    )


@dataclass
class ArmTraining:
    """One arm's trained network (``weights``), its loss by epoch (``train_loss``, ``val_loss``; nan with no
    validation frames), its NMAE% on its training and held-out frames (moving joints), and the seconds taken."""

    weights: NetWeights
    train_loss: list[float]
    val_loss: list[float]
    train_nmae: float
    val_nmae: float
    seconds: float


def split_movements(movement: np.ndarray, holdout: float) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation frame indices: the last ``holdout`` of the movements (whole ones) held out."""
    moves = np.unique(movement)
    n_val = int(math.ceil(holdout * len(moves))) if holdout > 0 and len(moves) > 1 else 0
    n_val = min(n_val, len(moves) - 1)
    held = moves[len(moves) - n_val :] if n_val else moves[:0]
    val = np.isin(movement, held)
    return np.flatnonzero(~val), np.flatnonzero(val)


def build_net(settings: NetSettings, resolution: int) -> Any:
    """The arm network as a ``torch.nn.Module``: uint8-scaled images (N, 3, R, R) -> (embedding, scaled joints)."""
    torch = require_torch()
    nn = torch.nn
    layers: list[Any] = []
    cin = 3
    for cout in settings.channels():
        layers.append(nn.Conv2d(cin, cout, 3, stride=2, padding=1))
        layers.append(
            nn.BatchNorm2d(cout, eps=BN_EPS)
            if settings.norm == "batch"
            else nn.GroupNorm(max(1, cout // GROUPS), cout, eps=BN_EPS)
        )
        layers.append(nn.ReLU())
        cin = cout
    flat = cin if settings.pool == "avg" else cin * feature_side(resolution, settings.depth) ** 2

    class ArmNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = nn.Sequential(*layers)
            self.embed = nn.Linear(flat, settings.embed)
            self.head = nn.Linear(settings.embed, 5)

        def forward(self, x: Any) -> tuple[Any, Any]:
            h = self.features(x)
            h = h.mean(dim=(2, 3)) if settings.pool == "avg" else h.flatten(1)
            e = torch.relu(self.embed(h))
            return e, self.head(e)

    return ArmNet()


def to_weights(net: Any, settings: NetSettings, resolution: int) -> NetWeights:
    """The numpy inference weights of a trained network (batch norm folded into its convolution)."""
    convs, norms = [], []
    modules = list(net.features)
    for i in range(0, len(modules), 3):
        conv, norm = modules[i], modules[i + 1]
        w = conv.weight.detach().double().numpy()
        b = conv.bias.detach().double().numpy()
        gamma, beta = norm.weight.detach().double().numpy(), norm.bias.detach().double().numpy()
        if settings.norm == "batch":
            scale = gamma / np.sqrt(norm.running_var.detach().double().numpy() + BN_EPS)
            w = w * scale[:, None, None, None]
            b = (b - norm.running_mean.detach().double().numpy()) * scale + beta
            norms.append(None)
        else:
            norms.append((gamma.astype(np.float32), beta.astype(np.float32)))
        convs.append((w.astype(np.float32), b.astype(np.float32)))
    embed = (net.embed.weight.detach().numpy().copy(), net.embed.bias.detach().numpy().copy())
    head = (net.head.weight.detach().numpy().copy(), net.head.bias.detach().numpy().copy())
    return NetWeights(settings, resolution, convs, norms, embed, head)


def _inputs(torch: Any, images: np.ndarray) -> Any:
    """uint8 (N, R, R, 3) as the graph sees them: (N, 3, R, R) float in [-0.5, 0.5]."""
    x = torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))).float()
    return x * (1.0 / 255.0) - 0.5


def _loss(torch: Any, kind: str, predicted: Any, target: Any) -> Any:
    """The loss on the moving joints (the wrist has no weight)."""
    f = torch.nn.functional
    p, t = predicted[:, :ARM_MOVING], target[:, :ARM_MOVING]
    if kind == "smooth_l1":
        return f.smooth_l1_loss(p, t, beta=SMOOTH_L1_BETA)
    if kind == "l1":
        return f.l1_loss(p, t)
    return f.mse_loss(p, t)


def _predict(torch: Any, net: Any, images: np.ndarray, chunk: int = 256) -> np.ndarray:
    """The scaled joints (N, 5) the network in eval mode gives for uint8 images."""
    out = []
    with torch.no_grad():
        for i in range(0, len(images), chunk):
            out.append(net(_inputs(torch, images[i : i + chunk]))[1].numpy())
    return np.concatenate(out) if out else np.zeros((0, 5), np.float32)


def nmae_scaled(predicted: np.ndarray, target: np.ndarray) -> float:
    """NMAE% over the moving joints of scaled joints (a range is 2 wide there)."""
    if len(target) == 0:
        return float("nan")
    return float(np.abs(predicted[:, :ARM_MOVING] - target[:, :ARM_MOVING]).mean() / 2.0 * 100.0)


def train_arm(
    images: np.ndarray,
    masks: np.ndarray,
    joints: np.ndarray,
    movement: np.ndarray,
    settings: NetSettings,
    *,
    arm: int = 0,
    log: Callable[[str], None] | None = None,
) -> ArmTraining:
    """Train one arm's network on its halves (N, R, R, 3) uint8, masks (N, R, R) and joints (N, 5) degrees."""
    torch = require_torch()
    resolution = int(images.shape[1])
    settings.check_resolution(resolution)
    train_idx, val_idx = split_movements(movement, settings.holdout)
    target = scaled_joints(joints)
    spec = parse_augment(settings.augment)
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(THREADS)
    torch.use_deterministic_algorithms(True)
    t0 = time.perf_counter()
    try:
        torch.manual_seed(settings.train_seed * 2 + arm)
        rng = np.random.default_rng([settings.train_seed, arm])
        net = build_net(settings, resolution)
        optimiser = torch.optim.AdamW(net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
        steps = max(1, -(-len(train_idx) // settings.batch_size))
        schedule = torch.optim.lr_scheduler.OneCycleLR(
            optimiser, max_lr=settings.lr, total_steps=settings.epochs * steps
        )
        augmenter = Augmenter(spec, rng, resolution)
        train_curve, val_curve = [], []
        for epoch in range(settings.epochs):
            net.train()
            order = train_idx[rng.permutation(len(train_idx))]
            total = 0.0
            for start in range(0, len(order), settings.batch_size):
                batch = order[start : start + settings.batch_size]
                x, _ = augmenter(images[batch], masks[batch])
                _, predicted = net(_inputs(torch, x))
                loss = _loss(torch, settings.loss, predicted, torch.from_numpy(target[batch]))
                value = float(loss.detach())
                if not math.isfinite(value):
                    raise SelfModelDiverged(
                        f"the self-model's training diverged at epoch {epoch + 1} of {settings.epochs} (arm "
                        f"{'right' if arm == 0 else 'left'}: a loss that is not finite); lower its learning rate "
                        f"(--self-lr, now {settings.lr:g}); no model was written"
                    )
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                schedule.step()
                total += value * len(batch)
            train_curve.append(total / max(1, len(order)))
            net.eval()
            if len(val_idx):
                with torch.no_grad():
                    _, p = net(_inputs(torch, images[val_idx]))
                    val_curve.append(float(_loss(torch, settings.loss, p, torch.from_numpy(target[val_idx]))))
            else:
                val_curve.append(float("nan"))
            if log:
                log(
                    f"self-model {'right' if arm == 0 else 'left'} arm, epoch {epoch + 1}/{settings.epochs}: "
                    f"loss {train_curve[-1]:.5f}, held out {val_curve[-1]:.5f}"
                )
        net.eval()
        train_nmae = nmae_scaled(_predict(torch, net, images[train_idx]), target[train_idx])
        val_nmae = nmae_scaled(_predict(torch, net, images[val_idx]), target[val_idx])
        weights = to_weights(net, settings, resolution)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
    return ArmTraining(weights, train_curve, val_curve, train_nmae, val_nmae, time.perf_counter() - t0)
