"""The decode-ahead thread: same items in order, errors where they happened, bounded."""

from __future__ import annotations

import threading

import pytest

from cornermine.scanning.prefetch import prefetch


def test_yields_every_item_in_order():
    assert list(prefetch(iter(range(50)), depth=2)) == list(range(50))


def test_an_error_is_raised_at_its_position():
    def items():
        yield 1
        yield 2
        raise ValueError("corrupt packet")

    got = []
    with pytest.raises(ValueError, match="corrupt packet"):
        for x in prefetch(items()):
            got.append(x)
    assert got == [1, 2]


def test_runs_at_most_depth_items_ahead_and_stops_when_closed():
    made = []
    bound = 1 + 2 + 1  # the one taken, the queue, the one waiting to be put
    reached, overran = threading.Event(), threading.Event()

    def items():
        for i in range(1000):
            made.append(i)
            if len(made) == bound:
                reached.set()
            elif len(made) > bound:
                overran.set()
            yield i

    before = set(threading.enumerate())
    gen = prefetch(items(), depth=2)
    assert next(gen) == 0
    (worker,) = [t for t in set(threading.enumerate()) - before if t.name == "cornermine-prefetch"]
    assert reached.wait(5)  # it runs ahead as far as it may ...
    assert not overran.wait(0.2)  # ... and no further while nothing is taken
    gen.close()  # joins the thread
    assert not worker.is_alive()
