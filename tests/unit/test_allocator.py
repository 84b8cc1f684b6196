"""limit_malloc_arenas: set once on glibc, never over the user's MALLOC_ARENA_MAX."""

from __future__ import annotations

import platform

import pytest

from cornermine.scanning import allocator


def test_the_users_setting_wins(monkeypatch):
    monkeypatch.setattr(allocator, "_done", False)
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    assert allocator.limit_malloc_arenas() is False


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_set_once_per_process_on_glibc(monkeypatch):
    monkeypatch.setattr(allocator, "_done", False)
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    assert allocator.limit_malloc_arenas() is True
    assert allocator.limit_malloc_arenas() is False  # already set


def test_elsewhere_nothing_is_touched(monkeypatch):
    monkeypatch.setattr(allocator, "_done", False)
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    monkeypatch.setattr(allocator.platform, "libc_ver", lambda: ("", ""))
    assert allocator.limit_malloc_arenas() is False


def test_a_worker_that_builds_its_own_models_caps_its_process(monkeypatch, tmp_path):
    """Ray's workers are processes of their own: they cap their arenas as the driver does."""
    from cornermine.config import ScanConfig
    from cornermine.scanning import worker

    calls = []
    monkeypatch.setattr(worker, "limit_malloc_arenas", lambda: calls.append(1))
    cfg, predictor, segmenter, detector = worker.build_models(ScanConfig(segmenter="none", predictor="last"))
    job = worker.Job(str(tmp_path), cfg)
    worker.VideoWorker(job, models=(predictor, segmenter, detector))
    assert calls == []  # the local executor's worker shares the driver's process
    worker.VideoWorker(job)
    assert calls == [1]
