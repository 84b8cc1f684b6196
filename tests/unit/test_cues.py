"""Semantic prediction error and ego-motion shock (cornermine.cues.semantic, .ego), by hand."""

import math

import numpy as np
import pytest

from cornermine.cues import ego, semantic

REL = (11, 12, 13)  # person, rider, car: bins 0, 1, 2; anything else: bin 3


def test_js_terms_by_hand():
    # 0.5 * 1 * log2(2 * 1 / 1) = 0.5; q's term is 0
    assert semantic.js_terms(np.array(1.0), np.array(0.0)) == pytest.approx(0.5)
    # p = q: no divergence
    assert semantic.js_terms(np.array(0.3), np.array(0.3)) == pytest.approx(0.0)
    # p = 0.5, q = 0: 0.5 * 0.5 * log2(2) = 0.25
    assert semantic.js_terms(np.array(0.5), np.array(0.0)) == pytest.approx(0.25)


def test_bins():
    labels = np.array([11, 13, 0, 255, 12], dtype=np.uint8)
    assert semantic.semantic_bins(labels, REL).tolist() == [0, 2, 3, 3, 1]


@pytest.mark.parametrize("b_now, p, b_prev, q, want", [
    (2, 0.8, 2, 0.8, 0.0),  # the same class and mass: nothing unpredicted
    (2, 1.0, 2, 0.0, 1.0),  # a certain car where none was: JS of (1, 0) against (0, 1)
    (0, 1.0, 2, 1.0, 1.0),  # a certain car became a certain person
    (0, 0.5, 2, 0.5, 0.5),  # half person vs half car: 0.25 + 0.25, the "not relevant" halves agree
])
def test_pixel_divergence_by_hand(b_now, p, b_prev, q, want):
    got = semantic.pixel_divergence(np.array([b_now]), np.array([p]), np.array([b_prev]), np.array([q]))
    assert got[0] == pytest.approx(want, abs=1e-6)


def test_pixel_divergence_bounded_and_symmetric():
    rng = np.random.default_rng(0)
    b1, b2 = rng.integers(0, 4, 500), rng.integers(0, 4, 500)
    p, q = rng.random(500), rng.random(500)
    d12 = semantic.pixel_divergence(b1, p, b2, q)
    assert np.all(d12 >= -1e-7) and np.all(d12 <= 1 + 1e-6)
    np.testing.assert_allclose(d12, semantic.pixel_divergence(b2, q, b1, p), atol=1e-6)


def test_semantic_error_row_weighted_on_relevant_pixels():
    h, w = 3, 4  # row weights 0, 0.5, 1
    road = np.zeros((1, h, w), np.uint8)  # trainId 0: not relevant
    now, prev = road.copy(), road.copy()
    soft_now, soft_prev = np.zeros((1, h, w), np.float32), np.zeros((1, h, w), np.float32)
    now[0, 2, 1] = 13  # a car appears in the bottom row ...
    soft_now[0, 2, 1] = 1.0
    now[0, 1, 3] = prev[0, 1, 3] = 11  # ... and a person stays put, half certain, mid-height
    soft_now[0, 1, 3] = soft_prev[0, 1, 3] = 0.5
    soft_now[0, 0, 0] = 0.9  # background-argmax pixels do not count, whatever their mass
    got = semantic.semantic_error(now, soft_now, prev, soft_prev, REL)
    assert got.shape == (1,)
    assert got[0] == pytest.approx(1.0 * 1.0 + 0.0 * 0.5)
    # the car one row higher costs half
    now2, soft2 = road.copy(), np.zeros_like(soft_now)
    now2[0, 1, 1], soft2[0, 1, 1] = 13, 1.0
    assert semantic.semantic_error(now2, soft2, road, np.zeros_like(soft2), REL)[0] == pytest.approx(0.5)


def _affine_flow(h, w, a):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    fx = a[0, 0] * xs + a[0, 1] * ys + a[0, 2]
    fy = a[1, 0] * xs + a[1, 1] * ys + a[1, 2]
    return np.stack([fx, fy], axis=-1).astype(np.float32)


def test_fit_recovers_an_affine_flow_despite_a_moving_object():
    h, w = 64, 128
    a = np.array([[-0.02, 0.0, 1.3], [0.0, -0.02, 0.6]])  # a zoom (driving ahead) plus a pan
    flow = _affine_flow(h, w, a)
    flow[20:40, 30:60] = (9.0, -4.0)  # a car moving on its own
    background = np.ones((h, w), bool)
    background[20:40, 30:60] = False
    np.testing.assert_allclose(ego.fit_camera_motion(flow, background), a, atol=1e-4)
    # unmasked, the refit without the worst residuals still finds it
    np.testing.assert_allclose(ego.fit_camera_motion(flow, None), a, atol=1e-3)


def test_motion_size_and_shock_by_hand():
    h, w = 50, 100
    pan2 = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])  # every pixel came from 2 px right
    pan5 = np.array([[0.0, 0.0, -3.0], [0.0, 0.0, 4.0]])
    assert ego.motion_size(pan2, h, w) == pytest.approx(2.0)
    assert ego.motion_size(pan5, h, w) == pytest.approx(5.0)
    # change at every reference point: (3, -4) - (-2, 0) = (5, -4)
    assert ego.motion_shock(pan5, pan2, h, w) == pytest.approx(math.hypot(5, 4))
    assert ego.motion_shock(pan2, pan2, h, w) == pytest.approx(0.0)
    np.testing.assert_allclose(ego.displacement(pan2, h, w), np.tile([-2.0, 0.0], (9, 1)))


def test_positive_robust_z_by_hand():
    from cornermine.cues.fuse import positive_robust_z

    # median 2, |v - 2| = 1 1 0 1 8 -> MAD 1, sigma 1.4826
    v = np.array([1.0, 3.0, 2.0, 1.0, 10.0, np.nan])
    z = positive_robust_z(v)
    np.testing.assert_allclose(z[:5], [0.0, 1 / 1.4826, 0.0, 0.0, 8 / 1.4826])
    assert np.isnan(z[5])


def test_fuse_weights_and_nan():
    from cornermine.cues.fuse import fuse

    a = np.array([1.0, 3.0, 2.0, 1.0, 10.0])
    b = np.array([0.0, 0.0, 0.0, 5.0, np.nan])  # MAD 0: mean absolute deviation from 0 = 1.25
    got = fuse({"a": a, "b": b, "c": a}, {"a": 1.0, "b": 2.0, "c": 0.0})
    want_b = np.array([0.0, 0.0, 0.0, 5.0 / (1.2533 * 1.25), np.nan])
    np.testing.assert_allclose(got[:4], (np.maximum(a - 2, 0) / 1.4826 + 2 * want_b)[:4])
    assert np.isnan(got[4])
    with pytest.raises(ValueError):
        fuse({"a": a}, {"a": 0.0})


# --- one video's cues across chunks (cornermine.cues.video) ---------------------------------

CAR = 13


class BrightSegmenter:
    """Labels only: "car" wherever the frame is brighter than 240, "person" from 200 to 240,
    road elsewhere."""

    name = fingerprint = "bright"

    def segment(self, frames, out_hw):
        grey = frames[..., 0]
        return np.where(grey > 240, CAR, np.where(grey > 200, PERSON, 0)).astype(np.uint8)


PERSON = 11


class FeatureSegmenter(BrightSegmenter):
    """BrightSegmenter with features on 8 x 8 cells, channels-last: the share of each class
    band (car, person, road) and the mean grey level, as a network's encoder might give."""

    def segment_features(self, frames, out_hw, relevant_ids):
        labels = self.segment(frames, out_hw)
        soft = np.isin(labels, relevant_ids).astype(np.float32)
        n, h, w = labels.shape
        bands = np.stack([labels == CAR, labels == PERSON, labels == 0,
                          frames[..., 0] / 255.0], axis=-1).astype(np.float32)
        cells = bands.reshape(n, h // 8, 8, w // 8, 8, 4).mean(axis=(2, 4))
        return labels, soft, cells


PERSON = 11


def _square_video(n=20, h=64, w=128, jump_at=12, turn_at=16):
    """A car (bright square) driving right 2 px a frame over still texture, that jumps 14 px
    down at frame ``jump_at`` (an object that departs from its track) and is a person from
    frame ``turn_at`` on (a change of class, as a rider falling off becomes a person)."""
    import cv2

    rng = np.random.default_rng(3)
    back = cv2.GaussianBlur(rng.integers(20, 160, (h, w), np.uint8), (5, 5), 0)
    frames = []
    for t in range(n):
        f = back.copy()
        x, y = 20 + 2 * t, 24 + (14 if t >= jump_at else 0)
        f[y:y + 12, x:x + 14] = 255 if t < turn_at else 220
        frames.append(f)
    grey = np.stack(frames)
    return np.repeat(grey[..., None], 3, axis=3), grey


def _cues_over(cfg, chunks, replay_before=None, seg=BrightSegmenter):
    from cornermine.cues.video import VideoCues, replay_tail
    from cornermine.relevance.video import VideoRelevance

    rel, cues = VideoRelevance(cfg), VideoCues(cfg.size[1], cfg.size[0], cfg.relevant_ids)
    out, seen, committed = [], 0, []
    for k, (rgb, grey) in enumerate(chunks):
        pos = np.arange(max(0, cfg.history - seen), len(grey))
        if replay_before is not None and k == replay_before:  # resume: chunks before k are committed
            for replayed in rel.replay(seg(), replay_tail(committed)):
                cues.chunk(replayed)
        observed = rel.observe(grey)
        seen += len(grey)
        committed.append((rgb, grey, pos, observed))
        if replay_before is None or k >= replay_before:
            out.append(cues.chunk(rel.chunk(seg(), rgb, grey, pos)))
    return out


def test_video_cues_find_the_jump_and_a_resumed_scan_gets_the_same_cues():
    from cornermine.config import ScanConfig

    cfg = ScanConfig(size=(128, 64), history=2, segmenter="x", patch=16)
    rgb, grey = _square_video()
    chunks = [(rgb[i:i + 5], grey[i:i + 5]) for i in range(0, 20, 5)]
    full = _cues_over(cfg, chunks)
    obj = np.concatenate([c.obj_max for c in full])  # frames 2..19
    sem = np.concatenate([c.sem_js for c in full])
    assert obj[0] == 0.0 and sem[0] == 0.0  # frame 2: nothing to compare with
    assert int(np.argmax(obj)) + 2 == 12  # the jump is the most unpredictable object frame
    assert int(np.argmax(sem)) + 2 == 16  # the change of class: the most unpredicted map
    assert sem[16 - 2] > 3 * np.median(sem)
    assert obj[12 - 2] > 5 * np.median(obj)
    top = [o for c in full for o in c.objects][12 - 2][0]
    assert top[5] in ("moved", "appeared", "vanished", "merged", "split")
    x0, y0, x1, y1 = top[:4]  # fractions of the frame: the square after the jump
    assert x0 == pytest.approx((20 + 24) / 128, abs=0.05) and y0 == pytest.approx(38 / 64, abs=0.05)
    shock = np.concatenate([c.ego_shock for c in full])
    assert np.nanmax(shock) < 0.5  # the camera never moves
    assert np.isnan(np.concatenate([c.feat_err for c in full])).all()  # labels only: no features
    resumed = _cues_over(cfg, chunks, replay_before=2)
    for a, b in zip(full[2:], resumed):
        for col in ("sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock", "feat_err"):
            np.testing.assert_array_equal(getattr(a, col), getattr(b, col))
        assert a.objects == b.objects


@pytest.mark.parametrize("batch", [1, 2, 4])
def test_a_resumed_scan_gets_the_same_cues_with_chunks_of_any_size(batch):
    """Chunks shorter than the tracker's 3-frame memory: the replay spans several of them."""
    from cornermine.config import ScanConfig
    from cornermine.cues.video import replay_tail

    cfg = ScanConfig(size=(128, 64), history=2, segmenter="x", patch=16)
    rgb, grey = _square_video()
    chunks = [(rgb[i:i + batch], grey[i:i + batch]) for i in range(0, 20, batch)]
    full = _cues_over(cfg, chunks)
    for resume_at in (1, 3, 6, 11, len(chunks) - 1):
        resumed = _cues_over(cfg, chunks, replay_before=resume_at)
        for a, b in zip(full[resume_at:], resumed, strict=True):
            for col in ("sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock"):
                np.testing.assert_array_equal(getattr(a, col), getattr(b, col), err_msg=f"{col} at {resume_at}")
            assert a.objects == b.objects, resume_at
    tail = replay_tail([(None, None, np.arange(batch), None)] * 5)
    assert len(tail) == -(-3 // batch)  # as few chunks as hold 3 scoreable frames


def test_feature_error_finds_the_change_of_class_and_resumes_the_same():
    from cornermine.config import ScanConfig

    cfg = ScanConfig(size=(128, 64), history=2, segmenter="x", patch=16)
    rgb, grey = _square_video()
    chunks = [(rgb[i:i + 5], grey[i:i + 5]) for i in range(0, 20, 5)]
    full = _cues_over(cfg, chunks, seg=FeatureSegmenter)
    feat = np.concatenate([c.feat_err for c in full])  # frames 2..19
    assert np.isfinite(feat).all() and (feat >= 0).all()
    assert feat[0] == 0.0  # frame 2: nothing to compare with
    # the change of class is the most unpredicted frame; the jump is not (the flow follows
    # the square, so its carried features land where it went: that is the tracker's cue)
    assert int(np.argmax(feat)) + 2 == 16 and feat[16 - 2] > 10 * np.median(feat)
    # the other cues do not change with features at hand
    plain = _cues_over(cfg, chunks)
    for a, b in zip(full, plain):
        np.testing.assert_array_equal(a.sem_js, b.sem_js)
    resumed = _cues_over(cfg, chunks, replay_before=2, seg=FeatureSegmenter)
    for a, b in zip(full[2:], resumed):
        np.testing.assert_array_equal(a.feat_err, b.feat_err)


def test_feature_error_is_missing_where_class_maps_were_carried():
    from cornermine.config import ScanConfig

    cfg = ScanConfig(size=(128, 64), history=2, segmenter="x", patch=16, seg_every=2)
    rgb, grey = _square_video(10)
    got = _cues_over(cfg, [(rgb, grey)], seg=FeatureSegmenter)[0].feat_err  # frames 2..9
    # keyframes at 2, 4, ...: the first has no predecessor (0); the carried frames and the
    # keyframes after one have no features to compare
    assert got[0] == 0.0 and np.isnan(got[1:]).all()


def test_without_a_segmenter_the_object_and_semantic_cues_are_missing():
    from cornermine.config import ScanConfig
    from cornermine.cues.video import VideoCues
    from cornermine.relevance.video import VideoRelevance
    from cornermine.segment.base import NoSegmenter

    cfg = ScanConfig(size=(128, 64), history=2, segmenter="none", patch=16)
    rgb, grey = _square_video(8)
    rel, cues = VideoRelevance(cfg), VideoCues(64, 128, cfg.relevant_ids)
    rel.observe(grey)
    got = cues.chunk(rel.chunk(NoSegmenter(), rgb, grey, np.arange(2, 8)))
    assert np.isnan(got.sem_js).all() and np.isnan(got.obj_max).all()
    assert np.isfinite(got.ego_motion).all() and got.objects == [()] * 6


def test_shock_level_by_hand():
    assert ego.shock_level(np.array([0.0]))[0] == 0.0
    assert ego.shock_level(np.array([2.0]))[0] == pytest.approx(1 - math.exp(-1))
    assert np.isnan(ego.shock_level(np.array([np.nan]))[0])
