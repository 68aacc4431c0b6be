"""Provenance: versions and model-file hashes beside the config, never in its hash."""

import hashlib
import json

import numpy as np

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build_encoder, load_codec
from mirror_imitation.experiment.provenance import encoder_file, model_files, run_provenance, sha256_file, versions
from mirror_imitation.perception import make_encoder


def test_versions_name_the_simulator_of_the_body() -> None:
    pybullet = versions("pybullet-icub")
    assert pybullet["pybullet"] == "3.2.7" and pybullet["icub-models"] == "3.2.0"
    assert pybullet["numpy"] == np.__version__ and pybullet["onnxruntime"] and pybullet["mirror-imitation"]
    assert "mujoco" not in pybullet
    assert "mujoco" in versions("mujoco-icub") and "pybullet" not in versions("mujoco-icub")


def test_sha256_is_that_of_the_bytes_and_follows_a_change(tmp_path) -> None:
    path = tmp_path / "m.onnx"
    path.write_bytes(b"first")
    assert sha256_file(path) == hashlib.sha256(b"first").hexdigest()
    path.write_bytes(b"second, longer")
    assert sha256_file(path) == hashlib.sha256(b"second, longer").hexdigest()


def test_the_model_files_of_the_vae_and_the_vit_are_hashed() -> None:
    config = ExperimentConfig.from_preset("paper")
    codec = load_codec(config)
    files = model_files(make_encoder("pixels:8"), codec)
    assert set(files) == {"vae_encoder", "vae_decoder"}  # pixels read no model file
    prov = run_provenance("pybullet-icub", make_encoder("pixels:8"), codec)
    assert prov["models"]["vae_decoder"]["sha256"] == hashlib.sha256(files["vae_decoder"].read_bytes()).hexdigest()
    assert json.loads(json.dumps(prov)) == prov
    vit = build_encoder(ExperimentConfig.from_preset("best-vit"))  # per arm: the ViT behind the halves
    assert encoder_file(vit) is not None and encoder_file(vit).suffix == ".onnx"


def test_the_config_hash_ignores_the_provenance_and_the_config_loads_with_it() -> None:
    config = ExperimentConfig.from_preset("paper", t=7)
    data = {**config.to_dict(), "provenance": {"versions": {"numpy": "0"}, "models": {}}}
    again = ExperimentConfig.from_dict(json.loads(json.dumps(data)))
    assert again == config and again.config_hash() == config.config_hash()
