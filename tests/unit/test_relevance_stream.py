"""One video's relevance across chunks: flicker removed by temporal consistency, state
carried over chunk boundaries and rebuilt on resume, the static-pixel estimate, the mask PNG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cornermine.config import ScanConfig
from cornermine.cues.video import replay_tail
from cornermine.errors import UsageError
from cornermine.relevance.ignore import (
    StaticPixelEstimator,
    ignore_mask_fingerprint,
    load_ignore_mask,
)
from cornermine.relevance.video import VideoRelevance

H, W = 16, 32
CAR = 13


class FlickerSegmenter:
    """Labels only (no logits): "car" in the left half on every frame, and in the right half
    on the frames whose tag (pixel 0, 0 of red) is odd, i.e. a one-frame false positive."""

    name = fingerprint = "flicker"

    def segment(self, frames, out_hw):
        out = np.zeros((len(frames), *out_hw), np.uint8)
        for k, f in enumerate(frames):
            out[k, :, : out_hw[1] // 2] = CAR
            if f[0, 0, 0] % 2:
                out[k, :, out_hw[1] // 2:] = CAR
        return out


def _video(n=12):
    """A static textured scene (zero flow), tagged with the frame number in pixel 0, 0."""
    rng = np.random.default_rng(1)
    grey = np.repeat(cv2.GaussianBlur(rng.integers(0, 255, (H, W), np.uint8), (3, 3), 0)[None],
                     n, axis=0)
    rgb = np.repeat(grey[..., None], 3, axis=3).copy()
    rgb[:, 0, 0, 0] = np.arange(n)
    return rgb, grey


def _run(cfg, chunks, replay_before=None):
    rel = VideoRelevance(cfg)
    out, seen, committed = [], 0, []
    for k, (rgb, grey) in enumerate(chunks):
        pos = np.arange(max(0, cfg.history - seen), len(grey))
        if replay_before is not None and k == replay_before:  # resume: chunks before k are committed
            rel.replay(FlickerSegmenter(), replay_tail(committed))
        observed = rel.observe(grey)
        seen += len(grey)
        committed.append((rgb, grey, pos, observed))
        if replay_before is None or k >= replay_before:
            out.append(rel.chunk(FlickerSegmenter(), rgb, grey, pos))
    return out


def test_one_frame_flicker_does_not_count_and_state_crosses_chunks():
    cfg = ScanConfig(size=(W, H), history=2, segmenter="x", patch=8)
    rgb, grey = _video()
    res = _run(cfg, [(rgb[:6], grey[:6]), (rgb[6:], grey[6:])])
    right = np.s_[:, W // 2:]
    # chunk 1 scores frames 2..5; frame 2 has no scored predecessor and keeps its own mask
    first = res[0]
    assert first.mask[1][right].all() and not first.maps.consistent[1][right].any()  # frame 3
    assert first.maps.consistent[0][right].sum() == 0  # frame 2: even, nothing on the right
    assert first.maps.consistent[:, :, : W // 2].all()  # the stable car always counts
    # chunk 2's first frame (6, even) and second (7, odd: flicker after an even frame)
    second = res[1]
    assert not second.maps.consistent[1][right].any() and second.mask[1][right].all()
    # labels only: the soft map is the hard mask as 0/1
    np.testing.assert_array_equal(second.maps.soft, second.mask.astype(np.float32))


def test_a_resumed_video_gets_the_maps_of_an_uninterrupted_one():
    cfg = ScanConfig(size=(W, H), history=2, segmenter="x", patch=8)
    rgb, grey = _video()
    chunks = [(rgb[:5], grey[:5]), (rgb[5:9], grey[5:9]), (rgb[9:], grey[9:])]
    full = _run(cfg, chunks)
    resumed = _run(cfg, chunks, replay_before=1)
    for a, b in zip(full[1:], resumed):
        np.testing.assert_array_equal(a.maps.consistent, b.maps.consistent)
        np.testing.assert_array_equal(a.maps.consistent_soft, b.maps.consistent_soft)


def _moving_scene(n, hood_rows=4, seed=0):
    """Texture scrolling 2 px per frame (the scene moves) over a static dark hood band."""
    rng = np.random.default_rng(seed)
    wide = cv2.GaussianBlur(rng.integers(0, 255, (H, W + 2 * n), np.uint8), (3, 3), 0)
    frames = np.stack([wide[:, 2 * t: 2 * t + W] for t in range(n)])
    frames[:, H - hood_rows:] = 30
    return frames


def test_static_band_is_found_only_once_the_scene_has_moved_long_enough():
    est = StaticPixelEstimator()
    got = est.push(_moving_scene(40))
    assert not got[:20].any()  # the rate starts at 1: it needs ~32 moving frames
    assert est.mask[H - 4:].all() and not est.mask[: H - 4].any()  # the band is static
    # ignored: the band less its top row, which touches the changing scene (3x3)
    assert got[-1][H - 3:].all() and not got[-1][: H - 3].any()
    assert est.moving_frames == 39


def test_everything_static_teaches_nothing():
    est = StaticPixelEstimator()
    stopped = np.repeat(_moving_scene(1), 60, axis=0)  # ego car stopped: identical frames
    assert not est.push(stopped).any() and est.moving_frames == 0 and est.mask is None


def test_something_appearing_over_a_static_region_counts_at_once():
    est = StaticPixelEstimator()
    frames = _moving_scene(41)
    frames[-1, H - 3:, 10:14] = 250  # an object appears on the hood band
    got = est.push(frames)
    assert not got[-1][H - 3:, 10:14].any() and got[-1][H - 3:, 20:].all()


def test_ignore_mask_png(tmp_path):
    img = np.zeros((40, 80), np.uint8)
    img[30:] = 255  # the bottom quarter: a hood
    p = tmp_path / "hood.png"
    cv2.imwrite(str(p), img)
    mask = load_ignore_mask(p, (W, H))
    assert mask.shape == (H, W) and mask[12:].all() and not mask[:12].any()
    assert ignore_mask_fingerprint(p).startswith("sha256:")
    with pytest.raises(UsageError, match="no such file"):
        load_ignore_mask(tmp_path / "nope.png", (W, H))
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(UsageError, match="not a readable image"):
        load_ignore_mask(bad, (W, H))
    cv2.imwrite(str(tmp_path / "all.png"), np.full((4, 4), 255, np.uint8))
    with pytest.raises(UsageError, match="ignores every pixel"):
        load_ignore_mask(tmp_path / "all.png", (W, H))
