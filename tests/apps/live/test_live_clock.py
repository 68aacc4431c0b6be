"""The two runners: a fast camera and a slow perception on the simulated and on the wall clock."""

import time

import pytest

from mirror_imitation.apps.live.blackboard import Blackboard, UndeclaredTopic
from mirror_imitation.apps.live.clock import Agent, SimClock, SimClockRunner, WallClock, WallClockRunner
from mirror_imitation.apps.live.topics import ERRORS, MIRROR_FRAME, PERCEPT, PHASE


class Camera(Agent):
    name = "camera"
    writes = frozenset({MIRROR_FRAME})

    def __init__(self, period: float) -> None:
        self.period = self.cost = period
        self.index = 0

    def step(self, board, now, trigger):
        self.index += 1
        return {MIRROR_FRAME: (self.index, now)}


class Slow(Agent):
    name = "slow"
    reads = frozenset({MIRROR_FRAME})
    writes = frozenset({PERCEPT})

    def __init__(self, cost: float, work_s: float = 0.0) -> None:
        self.cost = cost
        self.work_s = work_s
        self.seen: list[int] = []

    def trigger_for(self, phase):
        return MIRROR_FRAME

    def step(self, board, now, trigger):
        time.sleep(self.work_s)
        self.seen.append(trigger.value[0])
        return {PERCEPT: trigger.value[0]}


class Late(Agent):
    name = "late"
    period = cost = 0.1
    phases = frozenset({2})

    def __init__(self) -> None:
        self.starts: list[float] = []

    def step(self, board, now, trigger):
        self.starts.append(now)
        return None


class Switch(Agent):
    name = "switch"
    writes = frozenset({PHASE})
    period = cost = 0.5
    phases = frozenset({1})

    def step(self, board, now, trigger):
        return {PHASE: 2} if now >= 0.5 else None


class Boom(Agent):
    name = "boom"
    period = cost = 0.05

    def step(self, board, now, trigger):
        if now > 0.2:
            raise ValueError("broken sensor")
        return None


def _sim(agents, until=1.0, given=frozenset()):
    clock = SimClock()
    board = Blackboard(clock)
    return SimClockRunner(board, agents, lambda: False, clock, until, given), board


def test_simulated_clock_drops_the_frames_a_slow_agent_has_no_time_for() -> None:
    camera, slow = Camera(0.01), Slow(0.035)
    runner, board = _sim([camera, slow])
    runner.run()
    assert runner.now() <= 1.0
    assert camera.index == 100
    # The slow agent takes the newest frame whenever it is free: every 35 ms about the 3.5th frame.
    assert 25 <= len(slow.seen) <= 30
    assert slow.seen == sorted(set(slow.seen))
    assert max(b - a for a, b in zip(slow.seen, slow.seen[1:], strict=False)) >= 3
    again_camera, again_slow = Camera(0.01), Slow(0.035)
    runner2, _ = _sim([again_camera, again_slow])
    runner2.run()
    assert again_slow.seen == slow.seen
    stats = {s["agent"]: s for s in runner.agent_summary()}
    assert stats["camera"]["rate_hz"] == pytest.approx(100, rel=0.02)
    assert stats["slow"]["latency_ms"] == pytest.approx(35.0)


def test_an_agent_waits_for_its_phase() -> None:
    late = Late()
    runner, board = _sim([Switch(), late], until=2.0)
    runner.run()
    assert board.value(PHASE) == 2
    # The switch decides at 0.5 s; what a step produces is published when the step ends, 0.5 s later.
    assert late.starts and late.starts[0] == pytest.approx(1.0)


def test_a_failing_agent_stops_the_simulated_run_and_is_named() -> None:
    runner, board = _sim([Camera(0.01), Boom()], until=10.0)
    runner.run()
    assert runner.now() < 0.5
    assert [f.agent for f in runner.failures] == ["boom"]
    assert board.value(ERRORS) == [{"agent": "boom", "error": "ValueError: broken sensor"}]


def test_wall_clock_runs_agents_in_threads_in_real_time() -> None:
    clock = WallClock()
    board = Blackboard(clock)
    camera, slow = Camera(0.01), Slow(0.0, work_s=0.04)
    runner = WallClockRunner(board, [camera, slow], lambda: False, clock, until=0.6)
    t0 = time.perf_counter()
    runner.run()
    assert 0.55 <= time.perf_counter() - t0 < 3.0
    assert board.closed
    assert 20 <= camera.index <= 61
    assert 5 <= len(slow.seen) <= 16 and slow.seen == sorted(set(slow.seen))
    stats = {s["agent"]: s for s in runner.agent_summary()}
    assert stats["slow"]["latency_ms"] >= 39


def test_a_failing_agent_stops_the_wall_clock_run_without_deadlock() -> None:
    clock = WallClock()
    board = Blackboard(clock)
    runner = WallClockRunner(board, [Camera(0.01), Slow(0.0), Boom()], lambda: False, clock, until=30.0)
    t0 = time.perf_counter()
    runner.run()
    assert time.perf_counter() - t0 < 5.0
    assert [f.agent for f in runner.failures] == ["boom"]


def test_agent_names_must_be_unique() -> None:
    with pytest.raises(ValueError, match="unique"):
        _sim([Camera(0.01), Camera(0.02)])


class Reads(Agent):
    """Reads what it is told to, declaring ``declared``."""

    name = "reads"
    period = cost = 0.1

    def __init__(self, declared: frozenset[str], reads: str, writes: dict | None = None) -> None:
        self.reads, self.what, self.out = declared, reads, writes

    def step(self, board, now, trigger):
        board.value(self.what)
        return self.out


def test_a_read_topic_without_a_writer_is_refused_when_the_runner_is_built() -> None:
    with pytest.raises(ValueError, match=r"agent slow reads 'mirror.frame', which no agent of this run writes"):
        _sim([Slow(0.1)])
    with pytest.raises(ValueError, match=r"agent reads declares the unknown topic 'framez'"):
        _sim([Reads(frozenset({"framez"}), "framez")])
    _sim([Reads(frozenset({PHASE}), PHASE)], given=frozenset({PHASE}))  # written by the session


def test_a_trigger_must_be_declared() -> None:
    class Sneaky(Slow):
        reads = frozenset()

    with pytest.raises(ValueError, match=r"agent slow is triggered by 'mirror.frame' but does not declare it"):
        _sim([Camera(0.01), Sneaky(0.1)])


@pytest.mark.parametrize(
    ("declared", "reads", "writes", "message"),
    [
        (frozenset({MIRROR_FRAME}), PERCEPT, None, "agent reads reads 'percept', which it does not declare"),
        (frozenset({MIRROR_FRAME}), MIRROR_FRAME, {PERCEPT: 1}, "agent reads writes 'percept', which it does not"),
    ],
)
def test_undeclared_reads_and_writes_stop_the_run_and_name_the_agent(declared, reads, writes, message) -> None:
    runner, board = _sim([Camera(0.01), Reads(declared, reads, writes)], until=1.0)
    runner.run()
    assert [f.agent for f in runner.failures] == ["reads"]
    assert message in runner.failures[0].error and UndeclaredTopic.__name__ in runner.failures[0].error
