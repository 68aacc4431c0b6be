"""VAE training with torch, ONNX export equality, and the train-vae outputs."""

import json
import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mirror_imitation.posture.babbling import BabblingConfig, build_dataset  # noqa: E402
from mirror_imitation.posture.codec import VAECodec  # noqa: E402
from mirror_imitation.posture.vae import VAEConfig, build_model, export_onnx, train_model, train_vae  # noqa: E402

SMALL = BabblingConfig(n=400, n_test=80, seed=3, batch=2000)


@pytest.fixture(scope="module")
def data():
    return build_dataset(SMALL)


def test_architecture_is_the_papers() -> None:
    model = build_model()
    shapes = [tuple(p.shape) for p in model.parameters()]
    assert shapes == [(6, 10), (6,), (2, 6), (2,), (2, 6), (2,), (6, 2), (6,), (10, 6), (10,)]


@pytest.mark.parametrize("k, per_arm", [(2, False), (3, False), (6, False), (4, True), (6, True)])
def test_onnx_export_gives_the_torch_outputs(tmp_path, data, k: int, per_arm: bool) -> None:
    model, losses = train_model(data.train, VAEConfig(epochs=1, dataset=SMALL, latent_dim=k, per_arm=per_arm))
    assert len(losses) == 1 and np.isfinite(losses[0])
    export_onnx(model, tmp_path)
    codec = VAECodec(tmp_path)
    assert codec.latent_dim == k
    x = data.test
    with torch.no_grad():
        mu, _ = model.encode(torch.tensor(x / 180.0, dtype=torch.float32))
        z = np.random.default_rng(0).uniform(-1, 1, (50, k))
        y = model.decode(torch.tensor(z, dtype=torch.float32)).numpy() * 180.0
    np.testing.assert_allclose(codec.encode(x), mu.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(codec.decode(z), y, rtol=1e-5, atol=1e-4)


def test_a_per_arm_vae_codes_each_arm_in_its_own_block(tmp_path, data) -> None:
    train_vae(tmp_path, VAEConfig(epochs=1, dataset=SMALL, latent_dim=4, per_arm=True), data=data)
    codec = VAECodec(tmp_path)
    assert codec.arm_blocks == (2, 2)
    a, b = data.test[0].copy(), data.test[0].copy()
    b[5:] = data.test[1][5:]  # another left arm
    za, zb = codec.encode(a), codec.encode(b)
    np.testing.assert_array_equal(za[:2], zb[:2])
    assert not np.allclose(za[2:], zb[2:])
    pa, pb = codec.decode(za), codec.decode(zb)
    np.testing.assert_array_equal(pa[:5], pb[:5])


def test_training_is_seeded(data) -> None:
    a, _ = train_model(data.train, VAEConfig(epochs=1, seed=7, dataset=SMALL))
    b, _ = train_model(data.train, VAEConfig(epochs=1, seed=7, dataset=SMALL))
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_train_vae_writes_models_metrics_and_figure(tmp_path, data) -> None:
    m = train_vae(tmp_path / "vae", VAEConfig(epochs=2, dataset=SMALL), data=data)
    folder = tmp_path / "vae"
    for name in ("encoder.onnx", "decoder.onnx", "metrics.json", "showcase.json", "latent.png"):
        assert (folder / name).is_file()
    saved = json.loads((folder / "metrics.json").read_text())
    assert saved["test_nmae_percent"] == m["test_nmae_percent"]
    assert 0 < m["test_nmae_percent"] < 40 and m["latent_roundtrip"] >= 0 and m["train_seconds"] > 0
    assert VAECodec(folder).showcase_latents().shape == (8, 2)


def test_bad_knobs() -> None:
    with pytest.raises(ValueError, match="epochs"):
        VAEConfig(epochs=0)
    for k in (0, 11, 2.5):
        with pytest.raises(ValueError, match="from 1 to 10"):
            VAEConfig(latent_dim=k)
    with pytest.raises(ValueError, match="must be even"):
        VAEConfig(latent_dim=3, per_arm=True)
    with pytest.raises(ValueError, match="lr"):
        VAEConfig(lr=0.0)
    for name in ("kl_weight", "cycle_weight", "noise_std"):  # NaN weights trained NaN models (issue 25)
        for bad in (float("nan"), float("inf")):
            with pytest.raises(ValueError, match=f"vae.{name} must be a finite number"):
                VAEConfig(**{name: bad})


def test_a_hidden_layer_too_wide_to_train_is_refused_with_its_cost() -> None:
    with pytest.raises(ValueError, match=r"--hidden must be at most 4096 .* 28,000,000,014 weights, 448\.0 GB"):
        VAEConfig(hidden=1_000_000_000)
    assert VAEConfig(hidden=4096).hidden == 4096


@pytest.mark.parametrize("lr", [100.0, 1e30])
def test_a_training_that_diverges_stops_and_writes_nothing(tmp_path, data, lr: float) -> None:
    out = tmp_path / "vae"
    with pytest.raises(
        ValueError, match=rf"diverged at epoch 1 .*--lr {re.escape(f'{lr:g}')}; nothing was written: give a smaller"
    ):
        train_vae(out, VAEConfig(epochs=3, lr=lr, dataset=SMALL), data=data)
    assert not out.exists()
