"""A thread-safe blackboard of named, timestamped values: how the live agents talk to each other.

The paper combines slower and faster processes through a blackboard: every
agent writes what it produced under a name and reads the newest value of
the names it needs, at its own rate. :class:`Blackboard` keeps the latest
:class:`Entry` of each name (its value, the clock time it was written at
and a sequence number that grows with every write), lets a reader wait for
an entry newer than the one it has, and hands every write to subscribers
in order (a subscriber's queue never drops an update). :meth:`Blackboard.close`
wakes every waiter, so no agent blocks a shutdown.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Entry:
    """One written value: its ``name``, ``value``, clock ``time`` (seconds) and global ``seq`` number."""

    name: str
    value: Any
    time: float
    seq: int


class BlackboardClosed(Exception):
    """The blackboard was closed: the run is stopping."""


class Subscription:
    """Every entry written to some names since the subscription began, in write order, none dropped."""

    def __init__(self, board: Blackboard, names: frozenset[str] | None) -> None:
        self._board = board
        self.names = names
        self._queue: deque[Entry] = deque()

    def _offer(self, entry: Entry) -> None:
        if self.names is None or entry.name in self.names:
            self._queue.append(entry)

    def get(self, timeout: float | None = None) -> Entry | None:
        """The next entry, waiting up to ``timeout`` seconds (None: for ever); None on time-out.

        Raises:
            BlackboardClosed: the board was closed and every queued entry was taken.
        """
        with self._board._cond:
            if not self._board._cond.wait_for(lambda: self._queue or self._board.closed, timeout):
                return None
            if self._queue:
                return self._queue.popleft()
            raise BlackboardClosed("the blackboard is closed")

    def drain(self) -> list[Entry]:
        """Every entry queued now, without waiting."""
        with self._board._cond:
            out = list(self._queue)
            self._queue.clear()
            return out

    def close(self) -> None:
        """Stop receiving entries."""
        self._board._unsubscribe(self)


class UndeclaredTopic(LookupError):
    """An agent read or wrote a topic it did not declare."""


class Reader:
    """What an agent sees of the board: the latest entries of the topics it declared it ``reads``."""

    def __init__(self, board: Blackboard, names: frozenset[str], who: str) -> None:
        self._board, self.names, self.who = board, names, who

    def _check(self, name: str) -> None:
        if name not in self.names:
            raise UndeclaredTopic(f"agent {self.who} reads {name!r}, which it does not declare in its reads")

    def read(self, name: str) -> Entry | None:
        """The latest entry of ``name``, or None if nothing was written under it."""
        self._check(name)
        return self._board.read(name)

    def value(self, name: str, default: Any = None) -> Any:
        """The latest value of ``name``, or ``default``."""
        self._check(name)
        return self._board.value(name, default)


class Blackboard:
    """Named, timestamped values shared by the agents of a live run.

    Args:
        clock: gives the time stamped on a write when the writer gives none.
    """

    def __init__(self, clock: Callable[[], float]) -> None:
        self._clock = clock
        self._cond = threading.Condition()
        self._latest: dict[str, Entry] = {}
        self._seq = 0
        self._subscribers: list[Subscription] = []
        self._listeners: list[Callable[[Entry], None]] = []
        self.closed = False

    def write(self, name: str, value: Any, time: float | None = None) -> Entry:
        """Publish ``value`` under ``name`` at ``time`` (default: the clock's now); the new entry.

        Writes after :meth:`close` are ignored (the entry is still returned).
        """
        with self._cond:
            self._seq += 1
            entry = Entry(name, value, self._clock() if time is None else float(time), self._seq)
            if self.closed:
                return entry
            self._latest[name] = entry
            for sub in self._subscribers:
                sub._offer(entry)
            listeners = list(self._listeners)
            self._cond.notify_all()
        for listener in listeners:
            listener(entry)
        return entry

    def read(self, name: str) -> Entry | None:
        """The latest entry of ``name``, or None if nothing was written under it."""
        with self._cond:
            return self._latest.get(name)

    def value(self, name: str, default: Any = None) -> Any:
        """The latest value of ``name``, or ``default``."""
        entry = self.read(name)
        return default if entry is None else entry.value

    def wait(self, name: str, after: int = 0, timeout: float | None = None) -> Entry | None:
        """The latest entry of ``name`` once its ``seq`` is greater than ``after``; None on time-out.

        Raises:
            BlackboardClosed: the board is closed before such an entry appears.
        """

        def newer() -> bool:
            entry = self._latest.get(name)
            return self.closed or (entry is not None and entry.seq > after)

        with self._cond:
            if not self._cond.wait_for(newer, timeout):
                return None
            entry = self._latest.get(name)
            if entry is not None and entry.seq > after:
                return entry
            raise BlackboardClosed("the blackboard is closed")

    def subscribe(self, names: Iterable[str] | None = None) -> Subscription:
        """A queue of every entry written from now on under ``names`` (None: every name)."""
        sub = Subscription(self, None if names is None else frozenset(names))
        with self._cond:
            self._subscribers.append(sub)
        return sub

    def listen(self, listener: Callable[[Entry], None]) -> None:
        """Call ``listener(entry)`` after every write, in the writer's thread (the simulated clock uses it)."""
        with self._cond:
            self._listeners.append(listener)

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._cond:
            if sub in self._subscribers:
                self._subscribers.remove(sub)

    def snapshot(self) -> dict[str, Entry]:
        """The latest entry of every name."""
        with self._cond:
            return dict(self._latest)

    def close(self) -> None:
        """Stop the board: wake every waiter and subscriber; later writes are ignored."""
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    def reader(self, names: frozenset[str], who: str) -> Reader:
        """A read-only view of this board that refuses every name not in ``names`` (an agent's declared reads)."""
        return Reader(self, names, who)

    def sleep(self, seconds: float) -> bool:
        """Wait ``seconds`` of wall time or until the board closes; whether it is still open."""
        with self._cond:
            self._cond.wait_for(lambda: self.closed, max(0.0, seconds))
            return not self.closed
