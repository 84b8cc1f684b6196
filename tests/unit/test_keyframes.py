"""--seg-every: the class-map carry (hand-computed) and which frames the segmenter sees."""

from __future__ import annotations

import cv2
import numpy as np

from cornermine.predict.flow import FlowPredictor
from cornermine.relevance.keyframes import Keyframes, propagate


def test_propagate_moves_labels_by_the_flow_nearest_neighbour():
    labels = np.zeros((4, 6), np.uint8)
    labels[1, 2] = 13
    flow = np.zeros((4, 6, 2), np.float32)
    flow[..., 0] = -1.0  # every pixel of frame t was one pixel to the left in t-1
    out = propagate(labels, flow)
    expect = np.zeros((4, 6), np.uint8)
    expect[1, 3] = 13
    assert np.array_equal(out, expect)
    flow[..., 0] = -0.6  # rounds to the nearest source pixel, never blends labels
    assert set(np.unique(propagate(labels, flow))) <= {0, 13}


class RecordingSegmenter:
    name = fingerprint = "recording"

    def __init__(self):
        self.seen = []

    def segment(self, frames, out_hw):
        self.seen.extend(int(f[0, 0, 0]) for f in frames)
        return np.stack([np.full(out_hw, f[0, 0, 0] % 19, np.uint8) for f in frames])


def _chunk(n=10, h=32, w=48):
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w), dtype=np.uint8), (5, 5), 0)
    grey = np.stack([np.roll(base, i, axis=1) for i in range(n)])  # moves 1 px right per frame
    rgb = np.repeat(grey[..., None], 3, axis=3).copy()
    rgb[:, 0, 0, 0] = np.arange(n)  # tag: the frame number, read back by the segmenter
    return rgb, grey


def test_keyframes_every_third_scored_frame_and_carried_maps():
    rgb, grey = _chunk()
    pos = np.arange(2, 10)
    seg = RecordingSegmenter()
    maps, computed = Keyframes(3, first=2).maps(seg, rgb, grey, pos, (32, 48))
    assert seg.seen == [2, 5, 8]
    assert computed.tolist() == [True, False, False, True, False, False, True, False]
    assert (maps[1] == 2).mean() > 0.99  # carried from keyframe 2 (a constant map stays)


def test_k1_segments_every_frame():
    rgb, grey = _chunk()
    seg = RecordingSegmenter()
    maps, computed = Keyframes(1).maps(seg, rgb, grey, np.arange(3, 10), (32, 48))
    assert seg.seen == list(range(3, 10)) and computed.all()


def test_reusing_the_flow_predictors_flows_gives_the_same_maps():
    rgb, grey = _chunk()
    # a map with structure, so that the flow matters: left half car, right half road
    class Halves(RecordingSegmenter):
        def segment(self, frames, out_hw):
            m = np.zeros((len(frames), *out_hw), np.uint8)
            m[:, :, : out_hw[1] // 2] = 13
            return m
    pos = np.arange(2, 10)
    windows = np.stack([grey[p - 2:p] for p in pos])
    pred = FlowPredictor()
    pred.predict(windows)
    reused, _ = Keyframes(4).maps(Halves(), rgb, grey, pos, (32, 48), pred.flows)
    fresh, _ = Keyframes(4).maps(Halves(), rgb, grey, pos, (32, 48), None)
    assert np.array_equal(reused, fresh)
    # the car edge follows the texture one pixel right per frame
    assert (reused[1][:, 24] == 13).mean() > 0.8 and (reused[0][:, 24] == 13).mean() == 0


def test_keyframes_count_from_the_videos_first_scored_frame_not_the_chunks():
    kf, seg = Keyframes(3, first=2), RecordingSegmenter()
    # a chunk of frames 8..11 of the video: 8 and 11 are keyframes ((8 - 2) % 3 == 0)
    assert kf.key_mask(seg, np.arange(4), start=8).tolist() == [True, False, False, True]
    # frames 9..12, with the map of frame 8 carried in: 11 only
    assert kf.key_mask(seg, np.arange(4), start=9).tolist() == [False, False, True, False]
    # ... without it (a resume that could not rebuild it), the first frame is one too
    assert kf.key_mask(seg, np.arange(4), start=9, carried=False).tolist() == [True, False, True, False]
    # the video's first scored frame, a frame after an unscored one and one after a gap
    assert kf.key_mask(seg, np.array([2, 3, 4]), start=0).tolist() == [True, False, False]
    assert kf.key_mask(seg, np.array([1, 2, 3]), start=9).tolist() == [True, True, False]
    assert kf.key_mask(seg, np.array([0, 1, 3, 4]), start=9).tolist() == [False, False, True, False]


def test_a_chunks_first_frame_takes_the_map_carried_from_the_chunk_before():
    rgb, grey = _chunk()
    kf, seg = Keyframes(4, first=0), RecordingSegmenter()
    pos = np.arange(0, 4)  # frames 5..8 of the video: 8 is the keyframe
    before = (np.full((32, 48), 7, np.uint8), np.full((32, 48), 0.25, np.float32))
    flows = kf.chunk_flows(grey[5:9], pos, None, before=grey[4])
    labels, soft, computed, _ = kf.relevance(seg, rgb[5:9], pos, (32, 48), flows, (11, 13),
                                             kf.segment(seg, rgb[5:9], pos, (32, 48), (11, 13),
                                                        start=5),
                                             before=before)
    assert computed.tolist() == [False, False, False, True] and seg.seen == [8]
    assert (labels[:3] == 7).all() and np.allclose(soft[:3], 0.25)  # a constant map stays
