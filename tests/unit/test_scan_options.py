"""scan(roots, out, cfg, options): a complete ScanOptions, the old keywords still taken with a
DeprecationWarning; the config carries its own hash, with the values older OUTs stored."""

from __future__ import annotations

import pickle

import pytest

from cornermine.api import scan
from cornermine.config import ScanConfig, ScanOptions, config_hash
from cornermine.errors import UsageError
from cornermine.scanning import executors

CHEAP = ScanConfig(segmenter="none", predictor="last")


def _options_seen(monkeypatch) -> list[ScanOptions]:
    """The options the local executor is handed, one per scan."""
    seen: list[ScanOptions] = []
    real = executors.EXECUTORS["local"]

    def spy(job, tasks, on_result, options, *, models=None):
        seen.append(options)
        return real(job, tasks, on_result, options, models=models)

    monkeypatch.setitem(executors.EXECUTORS, "local", spy)
    return seen


def test_scan_takes_a_complete_scan_options(tmp_path, monkeypatch):
    seen = _options_seen(monkeypatch)
    (tmp_path / "vids").mkdir()
    opts = ScanOptions(prune=True, retry_failed=True, checkpoint_frames=64, progress=False)
    summary = scan([tmp_path / "vids"], tmp_path / "out", CHEAP, opts)
    assert summary.videos_found == 0 and (tmp_path / "out" / "runs.jsonl").exists()
    assert seen == [opts]


def test_the_option_keywords_still_work_with_a_deprecation_warning(tmp_path, monkeypatch):
    seen = _options_seen(monkeypatch)
    (tmp_path / "vids").mkdir()
    with pytest.warns(DeprecationWarning, match=r"ScanOptions\(prune=\.\.\., progress=\.\.\.\)"):
        scan([tmp_path / "vids"], tmp_path / "out", CHEAP, prune=True, progress=False)
    assert seen == [ScanOptions(prune=True, progress=False)]


def test_options_and_keywords_together_or_an_unknown_keyword_are_refused(tmp_path):
    with pytest.raises(TypeError, match="not both"):
        scan([tmp_path], tmp_path / "out", CHEAP, ScanOptions(), prune=True)
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="prunes"):
        scan([tmp_path], tmp_path / "out", CHEAP, prunes=True)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("change,message", [({"executor": "slurm"}, "--executor must be one of local, ray"),
                                            ({"verify": "deep"}, "--verify must be one of quick, full")])
def test_scan_options_are_checked_when_made(change, message):
    with pytest.raises(UsageError, match=message):
        ScanOptions(**change)


def test_a_config_carries_the_hash_older_outs_stored():
    # Values of the config hash as tables scanned before the hash moved onto the config hold
    # them: a changed value would make every existing OUT "another configuration".
    old_default = ScanConfig(detector="none")  # the defaults before the detector
    assert old_default.config_hash == config_hash(old_default) == "b4aecf580af84fe5"
    # the detector is a new configuration: an OUT of the old defaults keeps it until asked
    assert ScanConfig().config_hash == "dc9c28b7795a4ccc" != old_default.config_hash
    cfg = ScanConfig(detector="none", seg_every=3, batch=4, auto_mask=True,
                     model_fingerprints=(("predictor", "p1"), ("segmenter", "s1")))
    # Scans whose keyframes restarted per chunk stored "f2d9890ab69e2ae2" (batch in the hash);
    # keyframes now count from the video's start, so such tables read as another configuration.
    assert cfg.config_hash == "bc46a3f9d7dcab4f" != "f2d9890ab69e2ae2"
    assert cfg.replace(batch=8).config_hash == cfg.config_hash  # the batch changes no keyframe
    assert cfg.replace(blur=5).config_hash != cfg.config_hash  # not carried over by replace
    assert cfg.replace(device="cpu").config_hash == cfg.config_hash  # not a scoring field
    again = pickle.loads(pickle.dumps(cfg))  # as Ray ships it to a worker
    assert again == cfg and again.config_hash == cfg.config_hash
