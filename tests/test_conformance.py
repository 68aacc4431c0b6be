"""Every registered encoder, rule, pooling and body passes its public conformance check."""

import numpy as np
import pytest

from mirror_imitation.core.rules import RULES, check_rule
from mirror_imitation.perception import ENCODERS, as_image_batch, check_encoder, make_encoder
from mirror_imitation.perception.pooling import POOLINGS, pool_tokens
from mirror_imitation.sim import BODIES, check_body, make_body

ENCODER_SPECS = {"dinov2-vits14": "dinov2-vits14", "random-vit": "random-vit", "pixels": "pixels:8"}


def _spec(name: str) -> str:
    if name == "onnx":
        from mirror_imitation.perception.vit_files import dinov2_backbone_path

        return f"onnx:{dinov2_backbone_path()}"
    return ENCODER_SPECS.get(name, name)


@pytest.mark.parametrize("name", ENCODERS.names())
def test_every_encoder_conforms(name: str) -> None:
    check_encoder(make_encoder(_spec(name)))


@pytest.mark.parametrize("name", RULES.names())
def test_every_rule_conforms(name: str) -> None:
    check_rule(RULES.load(name))


@pytest.mark.parametrize("name", POOLINGS.names())
def test_every_pooling_gives_one_vector_per_image(name: str) -> None:
    rng = np.random.default_rng(0)
    tokens = rng.normal(size=(3, 1 + 16, 5)).astype(np.float32)
    spec = f"{name}:2" if POOLINGS.get(name).accepts.arg is not None else name
    coverage = (rng.random((3, 4, 4)) < 0.5) * rng.random((3, 4, 4))  # the body's share of each patch
    coverage[2] = 0  # an image with no body
    out = pool_tokens(tokens, spec, coverage)
    assert out.ndim == 2 and out.shape[0] == 3 and np.isfinite(out).all()


@pytest.mark.parametrize("name", BODIES.names())
def test_every_body_conforms(name: str) -> None:
    check_body(make_body(name))


def test_the_checks_say_what_to_fix() -> None:
    class NoDim:
        name = "x"

        def encode(self, images: np.ndarray) -> np.ndarray:
            return np.zeros((len(as_image_batch(images)), 4), np.float32)

    with pytest.raises(TypeError, match="needs 'dim'"):
        check_encoder(NoDim())

    class Constant(NoDim):
        dim = 4

    with pytest.raises(ValueError, match="different images gave the same features"):
        check_encoder(Constant())
    with pytest.raises(TypeError, match="is a mirror_imitation.core.rules.Rule"):
        check_rule(lambda q, k: q)
    from mirror_imitation.core.rules import Rule

    with pytest.raises(ValueError, match="divide by its scale"):
        check_rule(Rule(lambda k: k, lambda q, k, s: q @ k.T, "ignores scale"))
    with pytest.raises(TypeError, match="needs a 'posture' attribute"):
        check_body(object())


def test_check_body_catches_a_wrong_robot_mask() -> None:
    from mirror_imitation.sim.camera import Camera
    from mirror_imitation.sim.pybullet_icub import PyBulletICub

    class EverythingIsRobot(PyBulletICub):
        def render_with_mask(self) -> tuple[np.ndarray, np.ndarray]:
            image, mask = super().render_with_mask()
            return image, np.ones_like(mask)

    class OtherImage(PyBulletICub):
        def render_with_mask(self) -> tuple[np.ndarray, np.ndarray]:
            image, mask = super().render_with_mask()
            return image[::-1], mask

    with pytest.raises(ValueError, match="True on the robot's pixels only; it covers 100.0%"):
        check_body(EverythingIsRobot(camera=Camera(size=64)))
    with pytest.raises(ValueError, match="render\\(\\)'s image bit for bit"):
        check_body(OtherImage(camera=Camera(size=64)))
