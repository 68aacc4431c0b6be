"""Agents and the two clocks that run them: the wall clock (threads) and the simulated clock (events).

An :class:`Agent` does one ``step`` at a time: it reads the blackboard at
the step's start and returns what it produced; the runner publishes that at
the step's end. An agent runs every ``period`` seconds, or (with a
``trigger``) whenever a newer entry of the trigger name exists, and only in
its ``phases``.

- :class:`WallClockRunner` runs every agent in its own thread in real time
  (numpy, onnxruntime and PyBullet release the GIL), so slow and fast agents
  overlap as on the robot; a step lasts what it lasts.
- :class:`SimClockRunner` runs the same agents one step at a time in one
  thread, on a simulated clock in which each step lasts the agent's
  configured ``cost`` (:meth:`Agent.step_cost`; a batch: :class:`BatchCost`). Events are ordered by (time, order of scheduling), so
  a run is repeatable bit for bit and runs as fast as the machine allows.

Each agent declares the topics it ``reads`` and ``writes`` (names from
:mod:`.topics`); a runner checks the wiring when it is built and, while it
runs, gives each agent a :class:`~.blackboard.Reader` of its reads only and
refuses a value under a topic the agent did not declare. Both runners decide
whether an agent may step with the one :func:`readiness` check.

An agent that raises stops the run; the failure is kept by name in
:attr:`Runner.failures` and written to the blackboard under ``errors``.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from mirror_imitation.apps.live.blackboard import Blackboard, BlackboardClosed, Entry, Reader, UndeclaredTopic
from mirror_imitation.apps.live.topics import ERRORS, PHASE, check_wiring

log = logging.getLogger(__name__)

CLOCKS = ("wall", "sim")


class Agent:
    """One process of the live run: a ``step`` at a time, talking only through the blackboard.

    Subclasses set ``name``, ``period`` (seconds between two step starts),
    ``cost`` (the simulated seconds of a step), ``phases``, the topics it
    ``reads`` and ``writes`` (see :mod:`.topics`) and, for event-driven
    agents, override :meth:`trigger_for` (its topic must be among the reads).
    """

    name: str = "agent"
    period: float = 0.0
    cost: float = 0.0
    phases: frozenset[int] = frozenset({1, 2})
    reads: frozenset[str] = frozenset()
    writes: frozenset[str] = frozenset()

    def trigger_for(self, phase: int) -> str | None:
        """The name whose newer entries start a step in ``phase`` (None: a periodic agent)."""
        return None

    def step(self, board: Reader, now: float, trigger: Entry | None) -> Mapping[str, Any] | None:
        """Do one step at clock time ``now``; the values to publish (name -> value) or None."""
        raise NotImplementedError

    def step_cost(self) -> float:
        """The simulated seconds of the step just done: ``cost``, unless a step's work varies (a batch)."""
        return self.cost


@dataclass(frozen=True)
class BatchCost:
    """The simulated seconds of a step that handles ``n`` items in one call (a linear model).

    ``cost(n) = first_s * (1 + marginal * (n - 1))``: each item after the
    first adds ``marginal`` times the first one's cost. ``marginal`` 1 means
    batching saves nothing (an encoder that runs one image per call); for
    the fp32 ViT the bench gives about 0.71 (see
    :data:`~mirror_imitation.apps.live.vision.FP32_BATCH_MARGINAL`). A batch of one costs ``first_s`` exactly.
    """

    first_s: float
    marginal: float = 1.0

    def __call__(self, n: int) -> float:
        """The seconds of a batch of ``n`` (>= 1) items."""
        if n <= 1:
            return self.first_s
        return self.first_s * (1.0 + self.marginal * (n - 1))


@dataclass(frozen=True)
class Readiness:
    """Whether an agent may step now: ``waits_for`` a topic (None: ready) newer than ``after``, or the ``trigger``."""

    waits_for: str | None
    after: int = 0
    trigger: Entry | None = None


def readiness(board: Blackboard, agent: Agent, seen: int) -> Readiness:
    """May ``agent`` step now? It waits for its phase, then (if event-driven) for a trigger entry newer than ``seen``."""
    phase = board.value(PHASE, 1)
    if phase not in agent.phases:
        entry = board.read(PHASE)
        return Readiness(PHASE, 0 if entry is None else entry.seq)
    name = agent.trigger_for(phase)
    if name is None:
        return Readiness(None)
    entry = board.read(name)
    if entry is None or entry.seq <= seen:
        return Readiness(name, seen)
    return Readiness(None, seen, entry)


@dataclass
class AgentStats:
    """What one agent did: its steps, their clock seconds and real seconds, the first and last start."""

    name: str
    steps: int = 0
    busy_s: float = 0.0
    real_s: float = 0.0
    first: float | None = None
    last: float | None = None

    def record(self, start: float, seconds: float, real: float) -> None:
        """Count one step that began at ``start`` and lasted ``seconds`` (``real`` wall seconds)."""
        self.steps += 1
        self.busy_s += seconds
        self.real_s += real
        self.first = start if self.first is None else self.first
        self.last = start

    def summary(self, elapsed: float) -> dict[str, float | int | str]:
        """Rate (steps per clock second while the agent ran), mean clock ms of a step
        (its latency), mean real ms of a step, and the percent of the run's ``elapsed`` clock time it was busy."""
        n = max(self.steps, 1)
        span = 0.0 if self.first is None or self.last is None else self.last - self.first
        rate = (self.steps - 1) / span if self.steps > 1 and span > 0 else 0.0
        return {
            "agent": self.name,
            "steps": self.steps,
            "rate_hz": round(rate, 3),
            "latency_ms": round(1000 * self.busy_s / n, 2),
            "real_ms": round(1000 * self.real_s / n, 2),
            "busy_percent": round(min(100.0, 100 * self.busy_s / elapsed), 1) if elapsed > 0 else 0.0,
        }


@dataclass(frozen=True)
class AgentFailure:
    """An agent that raised: its name and the error."""

    agent: str
    error: str


class Runner:
    """What both runners share: the agents, their stats, the stop condition and the failures."""

    def __init__(
        self, board: Blackboard, agents: list[Agent], stop: Callable[[], bool], given: frozenset[str] = frozenset()
    ) -> None:
        names = [a.name for a in agents]
        if len(set(names)) != len(names):
            raise ValueError(f"agent names must be unique, got {names}")
        check_wiring(agents, given | {ERRORS})
        self.board = board
        self.agents = agents
        self.readers = [board.reader(a.reads, a.name) for a in agents]
        self.should_stop = stop
        self.stats = {a.name: AgentStats(a.name) for a in agents}
        self.failures: list[AgentFailure] = []
        self._lock = threading.Lock()

    def now(self) -> float:
        """The clock's time in seconds since the run began."""
        raise NotImplementedError

    def _fail(self, agent: Agent, err: BaseException) -> None:
        log.error("agent %s failed: %s: %s", agent.name, type(err).__name__, err, exc_info=err)
        with self._lock:
            self.failures.append(AgentFailure(agent.name, f"{type(err).__name__}: {err}"))
            failures = [{"agent": f.agent, "error": f.error} for f in self.failures]
        self.board.write(ERRORS, failures)

    def _publish(self, outputs: Mapping[str, Any] | None, at: float) -> None:
        for name, value in (outputs or {}).items():
            self.board.write(name, value, time=at)

    @staticmethod
    def _declared(agent: Agent, outputs: Mapping[str, Any] | None) -> dict[str, Any]:
        """``outputs`` as a dict, once every name in it is among the agent's declared writes."""
        out = dict(outputs or {})
        undeclared = sorted(set(out) - agent.writes)
        if undeclared:
            raise UndeclaredTopic(
                f"agent {agent.name} writes {undeclared[0]!r}, which it does not declare in its writes"
            )
        return out

    def agent_summary(self) -> list[dict[str, float | int | str]]:
        """Each agent's rate and latency over the run so far."""
        elapsed = self.now()
        return [self.stats[a.name].summary(elapsed) for a in self.agents]


class SimClock:
    """A simulated clock: its time moves only when the runner moves it."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class SimClockRunner(Runner):
    """All agents in one thread on a simulated clock: each step lasts the agent's ``cost``; repeatable."""

    def __init__(
        self,
        board: Blackboard,
        agents: list[Agent],
        stop: Callable[[], bool],
        clock: SimClock,
        until: float,
        given: frozenset[str] = frozenset(),
    ) -> None:
        super().__init__(board, agents, stop, given)
        self.clock = clock
        self.until = until
        self._events: list[tuple[float, int, int, Mapping[str, Any] | None]] = []
        self._order = 0
        self._parked: dict[int, str] = {}
        self._seen: dict[int, int] = {}
        self._next_start: dict[int, float] = {}

    def now(self) -> float:
        """The simulated time."""
        return self.clock.t

    def _schedule(self, at: float, index: int, outputs: Mapping[str, Any] | None = None) -> None:
        self._order += 1
        heapq.heappush(self._events, (at, self._order, index, outputs))

    def run(self) -> None:
        """Run events until the stop condition holds, an agent fails, or the clock passes ``until``."""
        for index in range(len(self.agents)):
            self._schedule(0.0, index)
        while self._events and not self.failures and not self.board.closed:
            at, _, index, outputs = heapq.heappop(self._events)
            if at > self.until:
                break
            self.clock.t = at
            if outputs is not None:
                self._finish(index, at, outputs)
            else:
                self._start(index, at)
            if self.should_stop():
                break

    def _start(self, index: int, at: float) -> None:
        agent = self.agents[index]
        ready = readiness(self.board, agent, self._seen.get(index, 0))
        if ready.waits_for is not None:
            self._parked[index] = ready.waits_for
            return
        if ready.trigger is not None:
            self._seen[index] = ready.trigger.seq
        t0 = time.perf_counter()
        try:
            outputs = self._declared(agent, agent.step(self.readers[index], at, ready.trigger))
        except Exception as err:  # noqa: BLE001 - any agent error stops the run and is reported by name
            self._fail(agent, err)
            return
        cost = agent.step_cost()
        self.stats[agent.name].record(at, cost, time.perf_counter() - t0)
        self._schedule(at + cost, index, outputs)
        self._next_start[index] = at + max(agent.period, cost)

    def _finish(self, index: int, at: float, outputs: Mapping[str, Any]) -> None:
        self._publish(outputs, at)
        written = set(outputs)
        for parked, name in sorted(self._parked.items()):
            if name in written:
                del self._parked[parked]
                self._schedule(at, parked)
        self._schedule(max(at, self._next_start.pop(index, at)), index)


class WallClock:
    """Seconds of real time since the clock was made."""

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self._t0


class WallClockRunner(Runner):
    """Every agent in its own thread, in real time."""

    POLL_S = 0.2
    """How long a waiting agent sleeps before it looks at the stop condition again."""

    def __init__(
        self,
        board: Blackboard,
        agents: list[Agent],
        stop: Callable[[], bool],
        clock: WallClock,
        until: float,
        given: frozenset[str] = frozenset(),
    ) -> None:
        super().__init__(board, agents, stop, given)
        self.clock = clock
        self.until = until
        self._threads: list[threading.Thread] = []

    def now(self) -> float:
        """Real seconds since the run began."""
        return self.clock()

    def _loop(self, agent: Agent, reader: Reader) -> None:
        seen = 0
        board = self.board
        try:
            while not board.closed:
                ready = readiness(board, agent, seen)
                if ready.waits_for is not None:
                    board.wait(ready.waits_for, after=ready.after, timeout=self.POLL_S)
                    continue
                if ready.trigger is not None:
                    seen = ready.trigger.seq
                start = self.clock()
                t0 = time.perf_counter()
                outputs = self._declared(agent, agent.step(reader, start, ready.trigger))
                end = self.clock()
                self._publish(outputs, end)
                self.stats[agent.name].record(start, end - start, time.perf_counter() - t0)
                rest = agent.period - (end - start)
                if rest > 0:
                    board.sleep(rest)
        except BlackboardClosed:
            return
        except Exception as err:  # noqa: BLE001 - any agent error stops the run and is reported by name
            self._fail(agent, err)
            board.close()

    def run(self) -> None:
        """Start every agent's thread, wait for the stop condition (or ``until``), then stop them all."""
        self._threads = [
            threading.Thread(target=self._loop, args=(a, r), name=f"live-{a.name}", daemon=True)
            for a, r in zip(self.agents, self.readers, strict=True)
        ]
        for thread in self._threads:
            thread.start()
        try:
            while not self.board.closed and not self.should_stop() and self.clock() < self.until:
                self.board.sleep(0.02)
        finally:
            self.shutdown()

    def shutdown(self, timeout: float = 10.0) -> None:
        """Close the board and join every agent thread (each finishes its current step)."""
        self.board.close()
        for thread in self._threads:
            thread.join(timeout)
            if thread.is_alive():
                log.warning("agent thread %s did not stop within %.0f s", thread.name, timeout)
