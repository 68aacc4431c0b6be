"""The user at the dashboard as one more agent: the twin takes what the page sets, through the blackboard.

The server checks a command (:mod:`.commands`) and hands it to
:meth:`UserAgent.submit`, which queues it merged with what is already waiting
(the latest posture or release wins; scene changes merge field by field, so a
flood of them rebuilds the twin once): at most one posture and one scene wait
for a step. The agent's next step publishes them
like any other agent's output: the twin's goal and ``user.twin`` (the posture
set, the joints that were clamped, the scene). While ``user.twin`` says the
user holds the twin, the :class:`~.agents.TwinDriver` shows no test posture;
``release`` hands the twin back. A step with nothing queued writes nothing,
so the simulated clock stays repeatable when nobody touches the page.

:class:`TwinLook` renders the twin (in a child process with the wall clock)
and rebuilds it when the page changes its colour, backdrop or camera offset.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from mirror_imitation.apps.live.blackboard import Entry, Reader
from mirror_imitation.apps.live.clock import Agent
from mirror_imitation.apps.live.commands import Command, CommandError
from mirror_imitation.apps.live.messages import BodyView, Goal
from mirror_imitation.apps.live.topics import TWIN, USER_TWIN
from mirror_imitation.experiment.pipeline import Pipeline
from mirror_imitation.perception.fitted import FittedFocus
from mirror_imitation.sim import make_body
from mirror_imitation.sim.backdrop import background_kind

log = logging.getLogger(__name__)


class TwinLook:
    """The twin's body and its renderer; :meth:`change` rebuilds it with another look (thread-safe).

    Args:
        pipe: builds the twin from ``pipe.config.phase2``.
        process: render in a child process (the wall clock: PyBullet holds the GIL while it renders).
    """

    def __init__(self, pipe: Pipeline, process: bool) -> None:
        self.pipe, self.process = pipe, process
        self._lock = threading.Lock()
        self._body, self._render, self._close = self._build(pipe)
        self._focus: FittedFocus | None = None

    def focus(self, learner: Any) -> FittedFocus:
        """The focus of the twin's stream as it looks now, fitted from the same warm-up the batch run's twin
        shows (:meth:`~mirror_imitation.experiment.pipeline.Pipeline.twin_focus`; aligned to ``learner``'s
        stream for ``align``); fitted once per look, again after :meth:`change`."""
        with self._lock:
            if self._focus is None:
                self._focus = self.pipe.twin_focus(self._body, learner)
            return self._focus

    def _build(self, pipe: Pipeline) -> tuple[Any, Callable[[np.ndarray], np.ndarray], Callable[[], None]]:
        body = pipe.twin()
        if not self.process:
            return body, BodyView(body).render, body.close
        from mirror_imitation.apps.live.render import RenderProcess

        try:
            proc = RenderProcess(
                pipe.config.body.twin_backend, body.appearance, body.camera, getattr(body, "scene", None)
            )
        except BaseException:
            body.close()
            raise

        def close() -> None:
            proc.close()
            body.close()

        return body, proc.render, close

    @property
    def body(self) -> Any:
        """The twin's body now."""
        return self._body

    def render(self, posture: np.ndarray) -> np.ndarray:
        """The imitator's camera's image of the twin in ``posture`` (never with a renderer being replaced)."""
        with self._lock:
            return self._render(posture)

    def check(self, changes: Mapping[str, Any]) -> None:
        """Refuse look ``changes`` (phase-2 config fields) the twin cannot take, before anything changes.

        Raises:
            CommandError: an invalid colour, offset or body, a body whose extra is not installed, or a
                background that names a file (the page reads no files).
        """
        background = changes.get("phase2.background")
        try:
            if background is not None and background_kind(background) == "file":
                raise ValueError(f"background {background!r}: the page may choose a colour or a photo, not a file")
            config = self.pipe.config.override(dict(changes))
            if config.body.twin_backend != self.pipe.config.body.twin_backend:
                make_body(config.body.twin_backend).close()  # a missing extra is named now, not mid-run
        except (ValueError, ModuleNotFoundError) as err:
            raise CommandError(400, str(err)) from None

    def change(self, changes: Mapping[str, Any]) -> None:
        """Rebuild the twin with the phase-2 config ``changes`` (checked with :meth:`check`)."""
        pipe = replace(self.pipe, config=self.pipe.config.override(dict(changes)))
        built = self._build(pipe)
        with self._lock:
            old = self._close
            self.pipe, (self._body, self._render, self._close) = pipe, built
            self._focus = None
        old()

    def close(self) -> None:
        """Close the body and its render process."""
        with self._lock:
            close = self._close
        close()


class UserAgent(Agent):
    """Publishes what the page sets on the twin; ``submit`` is called by the server's thread."""

    name = "user"
    phases = frozenset({2})
    writes = frozenset({TWIN.goal, USER_TWIN})

    def __init__(self, look: TwinLook | None, period: float) -> None:
        self.look = look
        self.period = period
        self.cost = 0.0
        self._lock = threading.Lock()
        self._pose: Command | None = None  # the latest joints/random/release command waiting
        self._scene: Command | None = None  # every scene change waiting, merged (the latest value of each field wins)
        self._waiting = 0  # how many commands the two stand for
        self.held = False
        self.posture: np.ndarray | None = None
        self.scene: dict[str, Any] = {}
        self.applied = 0

    def submit(self, command: Command) -> None:
        """Queue a checked command for the next step (a scene change is checked here, before it is queued)."""
        if command.kind == "scene":
            if self.look is None:
                raise CommandError(409, "there is no twin to restyle: the imitator watches a video or a webcam")
            self.look.check(command.scene)
        with self._lock:
            self._waiting += 1
            if command.kind != "scene":
                self._pose = command  # a later posture (or release) makes an earlier one moot
            elif self._scene is None:
                self._scene = command
            else:  # one rebuild of the twin for a burst of scene changes, not one each
                self._scene = Command("scene", clamped=command.clamped, scene={**self._scene.scene, **command.scene})

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Publish the queued commands (nothing when none came)."""
        with self._lock:
            queue = [c for c in (self._pose, self._scene) if c is not None]
            waiting, self._pose, self._scene, self._waiting = self._waiting, None, None, 0
        if not queue:
            return None
        out: dict[str, Any] = {}
        clamped: tuple[str, ...] = ()
        error = None
        for command in queue:
            if command.kind == "release":
                self.held, self.posture = False, None
                out.pop(TWIN.goal, None)
            elif command.kind == "scene":
                if self.look is None:  # submit() refuses scene commands without a twin
                    raise RuntimeError("a scene command reached a session without a twin to restyle")
                try:
                    self.look.change(command.scene)
                except Exception as err:  # noqa: BLE001 - a look the renderer cannot build must not stop the run
                    log.warning("the twin keeps its look: %s: %s", type(err).__name__, err)
                    error = f"the twin keeps its look: {type(err).__name__}: {err}"
                else:
                    self.scene.update(command.scene)
                    clamped = command.clamped
            else:
                self.held, self.posture, clamped = True, command.posture, command.clamped
                out[TWIN.goal] = Goal.to(command.posture)
        self.applied += waiting
        out[USER_TWIN] = {
            "held": self.held,
            "posture": None if self.posture is None else self.posture.tolist(),
            "clamped": list(clamped),
            "scene": {k: list(v) if isinstance(v, tuple) else v for k, v in self.scene.items()},
            "applied": self.applied,
            "error": error,
        }
        return out
