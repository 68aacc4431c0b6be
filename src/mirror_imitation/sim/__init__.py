"""The simulated world: bodies, their camera and appearance, and the scene around them.

One module per concept: :mod:`~mirror_imitation.sim.body` (the :class:`Body`
protocol, :data:`BODIES`, :func:`make_body`, :func:`check_body`),
:mod:`~mirror_imitation.sim.camera` (:class:`Camera`),
:mod:`~mirror_imitation.sim.appearance` (:class:`Appearance`,
:func:`parse_color`), :mod:`~mirror_imitation.sim.scene` (:class:`Scene`,
:func:`parse_scene`, and the colour/background precedence :func:`look` and
:func:`twin_look`), :mod:`~mirror_imitation.sim.backdrop` (what a background
names, its picture and its wall in the world),
:mod:`~mirror_imitation.sim.painter` (how a body renders a scene) and
:mod:`~mirror_imitation.sim.motion` (smooth movement). The backends are
:mod:`~mirror_imitation.sim.pybullet_icub` and
:mod:`~mirror_imitation.sim.mujoco_icub`. The names below are re-exported
here for ``from mirror_imitation.sim import ...``.
"""

from __future__ import annotations

from mirror_imitation.sim.appearance import Appearance, parse_color
from mirror_imitation.sim.body import (
    BODIES,
    DEFAULT_BODY,
    Body,
    BodyFactory,
    background_fraction,
    check_body,
    make_body,
)
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import SCENES, Scene, look, parse_scene, twin_look

__all__ = [
    "BODIES",
    "DEFAULT_BODY",
    "SCENES",
    "Appearance",
    "Body",
    "BodyFactory",
    "Camera",
    "Scene",
    "background_fraction",
    "check_body",
    "look",
    "make_body",
    "parse_color",
    "parse_scene",
    "twin_look",
]
