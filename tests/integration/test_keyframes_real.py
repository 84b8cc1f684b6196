"""--seg-every on a shipped real clip: carried class maps against per-frame segmentation,
and keyframe scans through the CLI (stored flags, hash, identical resumed output)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from cornermine.config import ScanConfig, config_hash
from cornermine.predict.base import HistoryWindows
from cornermine.predict.flow import FlowPredictor
from cornermine.relevance.keyframes import Keyframes
from cornermine.score import score_frames
from cornermine.segment.base import relevant_mask
from cornermine.segment.build import build_segmenter
from cornermine.video.decode import iter_chunks, to_analysis_grey
from cornermine.video.discover import discover

from ..conftest import CLIPS


@pytest.mark.slow  # decode, segment, predict and score a real clip's chunk: a scan by hand
def test_carried_masks_track_per_frame_segmentation(monkeypatch):
    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)  # the packaged weights
    cfg = ScanConfig(size=(256, 128), seg_size=(256, 128), history=2, runtime="torch")
    seg = build_segmenter(cfg)
    ref = discover([CLIPS / "solidWhiteRight.mp4"])[0]
    chunk = next(iter_chunks(ref, 24))
    grey = to_analysis_grey(chunk.rgb, cfg.size)
    windows, pos = HistoryWindows(cfg.history).push(grey)
    pred = FlowPredictor()
    x_hat = pred.predict(windows)
    masks, eps = {}, {}
    for k in (1, 2):
        maps, computed = Keyframes(k).maps(seg, chunk.rgb, grey, pos, (128, 256), pred.flows)
        assert computed.sum() == -(-len(pos) // k)
        masks[k] = relevant_mask(maps, cfg.relevant_ids, maps.shape)
        eps[k] = score_frames(x_hat, grey[pos], masks[k], cfg.blur, cfg.patch).eps_prime
    inter = (masks[1] & masks[2]).sum()
    iou = inter / (masks[1] | masks[2]).sum()
    assert iou > 0.8  # 0.885 at K = 2 on this clip at 1024x512
    # 22 frames at 256x128 gave 0.81 here (0.977 over 120 frames at 1024x512)
    assert spearmanr(eps[1], eps[2]).statistic > 0.75


def test_seg_every_enters_the_hash_but_the_batch_does_not():
    a, b = ScanConfig(), ScanConfig(seg_every=2)
    assert config_hash(a) != config_hash(b)
    assert config_hash(a) == config_hash(a.replace(batch=8))  # K = 1: batch changes nothing
    # K > 1: keyframes count from the video's start, so the chunk size changes nothing either
    assert config_hash(b) == config_hash(b.replace(batch=8))
    assert "seg_every" not in a.scoring_dict()  # older tables keep their hash
    assert "batch" not in b.scoring_dict()  # so no hash of an older K > 1 table (with it) recurs


def test_the_network_sized_frames_a_scan_holds_give_the_source_frames_maps(monkeypatch):
    """The scan keeps each chunk's colour frames at the network's input size
    (NetSegmenter.network_frames); segmenting those gives exactly the maps, probabilities and
    features of the source frames. Several scales each need the source: it stays."""
    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)
    cfg = ScanConfig(size=(256, 128), seg_size=(256, 128), runtime="torch")
    seg = build_segmenter(cfg)
    chunk = next(iter_chunks(discover([CLIPS / "solidWhiteRight.mp4"])[0], 3))
    small = seg.network_frames(chunk.rgb)
    assert small.shape == (3, 128, 256, 3) and chunk.rgb.shape[1:3] == (540, 960)
    source = seg.segment_features(chunk.rgb, (128, 256), cfg.relevant_ids)
    held = seg.segment_features(small, (128, 256), cfg.relevant_ids)
    assert all(np.array_equal(a, b) for a, b in zip(source, held))
    multi = build_segmenter(cfg.replace(seg_scales=(0.5, 1.0)))
    assert multi.network_frames(chunk.rgb) is chunk.rgb
