"""SegmentAhead: one chunk's segmentation made in a worker thread and handed over once, for
the positions it was made for; the positions the scan expects the predictor to score."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from cornermine.scanning.lookahead import SegmentAhead
from cornermine.scanning.pipeline import scored_positions


class FakeRelevance:
    """Records which thread segments what; ``fail`` makes one chunk's segmentation raise."""

    def __init__(self, fail: int | None = None, gate: threading.Event | None = None):
        self.calls: list[tuple[str, int]] = []
        self.fail, self.gate = fail, gate
        self.started = threading.Event()  # a segment call is under way

    def segment(self, segmenter, rgb, pos, start=0):
        self.started.set()
        if self.gate is not None:
            self.gate.wait(5)
        tag = int(rgb[0])
        self.calls.append((threading.current_thread().name, tag))
        if tag == self.fail:
            raise RuntimeError(f"segmenter failed on chunk {tag}")
        return ("segmented", tag, pos.tolist())


def test_take_hands_over_what_the_worker_thread_made_once():
    rel = FakeRelevance()
    with SegmentAhead(rel, segmenter=None) as ahead:
        ahead.submit(0, np.array([0]), np.array([2, 3]))
        ahead.submit(1, np.array([1]), np.array([0, 1, 2]))
        ahead.submit(1, np.array([9]), np.array([0, 1, 2]))  # already under way: ignored
        ahead.submit(2, np.array([2]), np.array([], dtype=np.int64))  # nothing to segment
        assert ahead.take(0, np.array([2, 3])) == ("segmented", 0, [2, 3])
        assert ahead.take(0, np.array([2, 3])) is None  # handed over once
        assert ahead.take(1, np.array([0, 1, 2])) == ("segmented", 1, [0, 1, 2])
        assert ahead.take(2, np.array([])) is None
    assert [tag for _, tag in rel.calls] == [0, 1]
    assert all(name.startswith("cornermine-segment") for name, _ in rel.calls)


def test_a_result_for_other_positions_is_not_used():
    with SegmentAhead(FakeRelevance(), segmenter=None) as ahead:
        ahead.submit(0, np.array([0]), np.array([2, 3]))
        assert ahead.take(0, np.array([3])) is None


def test_the_worker_threads_error_is_raised_where_the_chunk_is_taken():
    with SegmentAhead(FakeRelevance(fail=1), segmenter=None) as ahead:
        ahead.submit(0, np.array([0]), np.array([0]))
        ahead.submit(1, np.array([1]), np.array([0]))
        assert ahead.take(0, np.array([0]))[1] == 0
        with pytest.raises(RuntimeError, match="chunk 1"):
            ahead.take(1, np.array([0]))


def test_closing_waits_for_the_call_under_way_and_drops_the_queued_ones():
    gate = threading.Event()
    rel = FakeRelevance(gate=gate)
    ahead = SegmentAhead(rel, segmenter=None)
    for i in range(3):
        ahead.submit(i, np.array([i]), np.array([0]))
    assert rel.started.wait(5)  # chunk 0's call is under way, held at the gate
    closer = threading.Thread(target=ahead.close)
    closer.start()
    closer.join(0.2)
    assert closer.is_alive()  # close waits for the call under way ...
    gate.set()
    closer.join(5)
    assert not closer.is_alive()  # ... returns once it is done; 1 and 2 never start
    assert [tag for _, tag in rel.calls] == [0]
    ahead.submit(3, np.array([3]), np.array([0]))  # closed: runs nothing more
    assert ahead.take(3, np.array([0])) is None


def test_disabled_runs_nothing_ahead():
    rel = FakeRelevance()
    with SegmentAhead(rel, segmenter=None, enabled=False) as ahead:
        ahead.submit(0, np.array([0]), np.array([0]))
        assert ahead.take(0, np.array([0])) is None
    assert rel.calls == []


def test_scored_positions_are_those_with_history_among_the_new_frames():
    every = np.ones(4, dtype=bool)
    assert scored_positions(2, 0, every).tolist() == [2, 3]  # the video's first chunk
    assert scored_positions(2, 1, every).tolist() == [1, 2, 3]
    assert scored_positions(2, 8, every).tolist() == [0, 1, 2, 3]
    assert scored_positions(2, 8, np.array([False, False, True, True])).tolist() == [2, 3]
    assert scored_positions(5, 0, every).tolist() == []
