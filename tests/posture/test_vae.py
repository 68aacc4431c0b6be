"""VAE training with torch, ONNX export equality, and the train-vae outputs."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mirror_imitation.posture.babbling import BabblingConfig, build_dataset  # noqa: E402
from mirror_imitation.posture.codec import PostureCodec  # noqa: E402
from mirror_imitation.posture.vae import VAEConfig, build_model, export_onnx, train_model, train_vae  # noqa: E402

SMALL = BabblingConfig(n=400, n_test=80, seed=3, batch=2000)


@pytest.fixture(scope="module")
def data():
    return build_dataset(SMALL)


def test_architecture_is_the_papers() -> None:
    model = build_model()
    shapes = [tuple(p.shape) for p in model.parameters()]
    assert shapes == [(6, 10), (6,), (2, 6), (2,), (2, 6), (2,), (6, 2), (6,), (10, 6), (10,)]


def test_onnx_export_gives_the_torch_outputs(tmp_path, data) -> None:
    model, losses = train_model(data.train, VAEConfig(epochs=1, dataset=SMALL))
    assert len(losses) == 1 and np.isfinite(losses[0])
    export_onnx(model, tmp_path)
    codec = PostureCodec(tmp_path)
    x = data.test
    with torch.no_grad():
        mu, _ = model.encode(torch.tensor(x / 180.0, dtype=torch.float32))
        z = np.random.default_rng(0).uniform(-1, 1, (50, 2))
        y = model.decode(torch.tensor(z, dtype=torch.float32)).numpy() * 180.0
    np.testing.assert_allclose(codec.encode(x), mu.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(codec.decode(z), y, rtol=1e-5, atol=1e-4)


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
    assert PostureCodec(folder).showcase_latents().shape == (8, 2)


def test_bad_knobs() -> None:
    with pytest.raises(ValueError, match="epochs"):
        VAEConfig(epochs=0)
    with pytest.raises(ValueError, match="lr"):
        VAEConfig(lr=0.0)
