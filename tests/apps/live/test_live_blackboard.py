"""The blackboard: ordering, waiting with a time-out, no lost update for a subscriber, no deadlock on shutdown."""

import threading
import time

import pytest

from mirror_imitation.apps.live.blackboard import Blackboard, BlackboardClosed


def _board() -> Blackboard:
    clock = iter(range(1_000_000))
    return Blackboard(lambda: float(next(clock)))


def test_latest_value_wins_and_sequence_numbers_grow() -> None:
    board = _board()
    assert board.read("x") is None and board.value("x", 7) == 7
    a = board.write("x", 1)
    b = board.write("y", 2, time=42.0)
    c = board.write("x", 3)
    assert a.seq < b.seq < c.seq
    assert board.read("x") == c and board.value("x") == 3
    assert board.read("y").time == 42.0
    assert a.time < c.time
    assert set(board.snapshot()) == {"x", "y"}


def test_wait_returns_only_a_newer_entry_and_times_out() -> None:
    board = _board()
    first = board.write("x", 1)
    assert board.wait("x", after=0, timeout=0.01) == first
    t0 = time.perf_counter()
    assert board.wait("x", after=first.seq, timeout=0.05) is None
    assert time.perf_counter() - t0 >= 0.04
    threading.Timer(0.05, lambda: board.write("x", 2)).start()
    got = board.wait("x", after=first.seq, timeout=5)
    assert got is not None and got.value == 2


def test_a_subscriber_gets_every_update_in_order() -> None:
    board = _board()
    sub = board.subscribe(["x"])
    n = 5000

    def writer() -> None:
        for i in range(n):
            board.write("x", i)
            board.write("other", i)

    threads = [threading.Thread(target=writer)]
    got: list[int] = []

    def reader() -> None:
        while len(got) < n:
            entry = sub.get(timeout=5)
            assert entry is not None
            got.append(entry.value)

    threads.append(threading.Thread(target=reader))
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert got == list(range(n))
    sub.close()
    board.write("x", -1)
    assert sub.drain() == []


def test_close_wakes_every_waiter_and_later_writes_are_ignored() -> None:
    board = _board()
    sub = board.subscribe()
    errors: list[type] = []

    def wait_entry() -> None:
        try:
            board.wait("never", timeout=None)
        except BlackboardClosed as err:
            errors.append(type(err))

    def wait_sub() -> None:
        try:
            sub.get(timeout=None)
        except BlackboardClosed as err:
            errors.append(type(err))

    threads = [threading.Thread(target=f) for f in (wait_entry, wait_sub, wait_entry)]
    for t in threads:
        t.start()
    time.sleep(0.05)
    board.close()
    for t in threads:
        t.join(2)
        assert not t.is_alive(), "a waiter was not woken by close()"
    assert errors == [BlackboardClosed] * 3
    board.write("x", 1)
    assert board.read("x") is None
    assert not board.sleep(10)


def test_queued_entries_are_still_delivered_after_close() -> None:
    board = _board()
    sub = board.subscribe(["x"])
    board.write("x", 1)
    board.close()
    assert sub.get(timeout=0).value == 1
    with pytest.raises(BlackboardClosed):
        sub.get(timeout=0)


def test_listeners_are_called_after_each_write() -> None:
    board = _board()
    seen: list[str] = []
    board.listen(lambda entry: seen.append(entry.name))
    board.write("a", 1)
    board.write("b", 2)
    assert seen == ["a", "b"]
