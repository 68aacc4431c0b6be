"""The packaged posture codec (onnxruntime) and the showcase points."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mirror_imitation.core.joints import PAPER_RANGES_DEG, REST_POSTURE
from mirror_imitation.posture.codec import IdentityCodec, PostureCodec, VAECodec, choose_showcase, default_vae_dir
from mirror_imitation.posture.models import make_codec


def test_default_vae_ships_with_its_record(codec: PostureCodec) -> None:
    folder = default_vae_dir()
    for name in ("encoder.onnx", "decoder.onnx", "metrics.json", "showcase.json", "latent.png"):
        assert (folder / name).is_file(), name
    for key in ("test_nmae_percent", "latent_roundtrip", "train_seconds"):
        assert key in codec.metrics
    assert codec.metrics["config"]["seed"] == 0


def test_shapes_and_single_vs_batch(codec: PostureCodec) -> None:
    z = codec.encode(REST_POSTURE)
    assert z.shape == (2,) and z.dtype == np.float64
    batch = np.stack([REST_POSTURE, REST_POSTURE + 5])
    zb = codec.encode(batch)
    assert zb.shape == (2, 2)
    np.testing.assert_array_equal(zb[0], z)
    p = codec.decode(zb)
    assert p.shape == (2, 10)
    np.testing.assert_array_equal(codec.decode(zb[1]), p[1])


def test_decoded_postures_are_angles_in_degrees(codec: PostureCodec) -> None:
    z = np.random.default_rng(0).uniform(-1, 1, (500, 2))
    p = codec.decode(z)
    assert np.all(np.abs(p) <= 180.0)
    inside = (p >= PAPER_RANGES_DEG[:, 0] - 15) & (p <= PAPER_RANGES_DEG[:, 1] + 15)
    assert inside.mean() > 0.95, "G(z) for z in [-1,1]^2 should stay near the babbling ranges"


def test_round_trips(codec: PostureCodec) -> None:
    """H(G(z)) ~ z on [-1,1]^2 (the trained VAE measured 0.046), and G(H(.)) is idempotent-ish."""
    z = np.random.default_rng(1).uniform(-1, 1, (1000, 2))
    assert np.linalg.norm(codec.encode(codec.decode(z)) - z, axis=1).mean() < 0.1
    on_manifold = codec.decode(z[:50])
    again = codec.project(on_manifold)
    assert np.abs(again - np.clip(on_manifold, PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1])).mean() < 5.0


def test_bad_input_is_refused(codec: PostureCodec, tmp_path) -> None:
    with pytest.raises(ValueError, match="got 9 angle"):
        codec.encode(np.zeros(9))
    with pytest.raises(ValueError, match="non-finite"):
        codec.encode([np.nan] + [0.0] * 9)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        codec.decode(np.zeros(3))
    with pytest.raises(FileNotFoundError, match="train-vae --out"):
        VAECodec(tmp_path)


def test_showcase_points_are_distinct_and_fixed(codec: PostureCodec) -> None:
    z = codec.showcase_latents()
    assert z.shape == (8, 2)
    assert np.all(np.abs(z) <= 1.0)
    p = codec.decode(z)
    gaps = [np.abs(p[i] - p[j]).sum() for i in range(8) for j in range(i + 1, 8)]
    assert min(gaps) > 20.0, "showcase postures must differ clearly"
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5)), -1).reshape(-1, 2)
    here = choose_showcase(codec, grid, 4)
    assert len({tuple(z) for z in here}) == 4
    script = (
        "import json, numpy as np; from mirror_imitation.posture.codec import PostureCodec, choose_showcase; "
        "g = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 5)), -1).reshape(-1, 2); "
        "print(json.dumps(choose_showcase(PostureCodec.default(), g, 4).tolist()))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    np.testing.assert_array_equal(np.array(json.loads(out)), here)  # another process picks the same points


def test_the_identity_codec_is_the_moving_joints_scaled() -> None:
    codec = IdentityCodec()
    assert codec.latent_dim == 8 and codec.arm_blocks == (4, 4)
    rng = np.random.default_rng(0)
    p = rng.uniform(PAPER_RANGES_DEG[:, 0], PAPER_RANGES_DEG[:, 1], (20, 10))
    p[:, [4, 9]] = 0.0  # wrist_prosup does not move
    z = codec.encode(p)
    assert z.shape == (20, 8) and np.abs(z).max() <= 1.0
    np.testing.assert_allclose(codec.decode(z), p, atol=1e-9)
    np.testing.assert_allclose(codec.encode(PAPER_RANGES_DEG[:, 1]), np.ones(8))
    assert codec.showcase_latents().shape == (8, 8)


def test_make_codec_names_the_models() -> None:
    assert isinstance(make_codec("identity"), IdentityCodec)
    assert make_codec("vae").latent_dim == 2
    with pytest.raises(ValueError, match="unknown posture model 'pca'; known: identity, vae"):
        make_codec("pca")
