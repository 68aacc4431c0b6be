"""The posture models are a registry: each entry has a doc, make_codec builds any of them, a config may name them."""

import pytest

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.posture.codec import IdentityCodec
from mirror_imitation.posture.models import POSTURE_MODELS, make_codec


def test_the_posture_models_are_a_registry_with_docs() -> None:
    assert {"vae", "identity"} <= set(POSTURE_MODELS.names())
    assert all(POSTURE_MODELS.get(name).doc for name in POSTURE_MODELS.names())


def test_a_registered_posture_model_is_a_config_choice() -> None:
    POSTURE_MODELS.register("joints", lambda **_: IdentityCodec(), doc="the identity under another name")
    try:
        assert isinstance(make_codec("joints"), IdentityCodec)
        assert ExperimentConfig.from_preset("paper", posture_model="joints").posture.model == "joints"
    finally:
        POSTURE_MODELS.unregister("joints")
    with pytest.raises(ValueError, match="posture.model must be one of identity, vae"):
        ExperimentConfig.from_preset("paper", posture_model="joints")
