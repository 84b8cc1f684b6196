"""cornermine.progress: a bar on a terminal, else one log line per finished item."""

from __future__ import annotations

import logging

from cornermine.progress import Progress


def test_without_a_bar_each_finished_item_is_one_info_line(caplog):
    with caplog.at_level(logging.INFO, logger="cornermine"):
        with Progress(3, "events", "event", bar=False, event="event_exported") as p:
            for name in ("a", "b", "c"):
                p.done(name)
    lines = [r for r in caplog.records if r.name == "cornermine"]
    assert [r.getMessage() for r in lines] == ["events 1/3: a", "events 2/3: b", "events 3/3: c"]
    assert all(r.event == "event_exported" and r.total == 3 for r in lines)


def test_with_a_bar_nothing_is_logged_and_the_bar_counts(caplog, capsys):
    with caplog.at_level(logging.INFO, logger="cornermine"):
        with Progress(2, "frames", "frame", bar=True, event="frame_segmented") as p:
            p.done("f0")
            p.done("f1")
            assert p._bar.n == 2
    assert not [r for r in caplog.records if r.name == "cornermine"]
    assert "frames" in capsys.readouterr().err  # tqdm draws on stderr
