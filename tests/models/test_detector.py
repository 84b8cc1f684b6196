"""The packaged YOLOX-nano detector under OpenVINO (cornermine.detect.runner): the reference
example of ../shared/models/YOLOX.md, batches, the 320 reshape, and its card."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cornermine.config import ScanConfig
from cornermine.detect.runner import build_detector
from cornermine.models.registry import DETECTOR_MODELS, PACKAGED_DIR, sha256_file
from tests.conftest import CLIPS


@pytest.fixture(scope="module")
def frame20() -> np.ndarray:
    cap = cv2.VideoCapture(str(CLIPS / "vd_test_video.mp4"))
    for _ in range(21):
        ok, bgr = cap.read()
        assert ok
    cap.release()
    return bgr[..., ::-1].copy()  # RGB, as the scan decodes


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    # the package's own copy only: no CORNERMINE_MODELS, no downloads, a fresh compile cache
    return {"XDG_CACHE_HOME": str(tmp_path_factory.mktemp("cache")), "CORNERMINE_OFFLINE": "1"}


def test_the_packaged_weights_are_the_cards():
    card = DETECTOR_MODELS["yolox_nano.coco"]
    assert sha256_file(PACKAGED_DIR / card.filename) == card.sha256
    assert "Apache" in card.licence and "yolox_nano.onnx" in (PACKAGED_DIR / "NOTICE").read_text()
    assert (PACKAGED_DIR / "LICENSE-APACHE-2.0").is_file()


def test_the_reference_example_of_frame_20(frame20, cache):
    det = build_detector(ScanConfig(detector="yolox-nano", batch=4), threads=2, environ=cache)
    (found,) = det.detect(det.prepare(frame20[None]), 720, 1280)
    confident = [(label, s, box) for label, s, box in zip(found.labels, found.scores, found.boxes) if s > 0.3]
    assert [c[0] for c in confident] == ["car", "car"]
    px = np.array([1280, 720, 1280, 720])
    for (_, score, box), (want_score, want_xywh) in zip(
            confident, [(0.83, (1036, 404, 197, 105)), (0.81, (814, 407, 134, 88))]):
        x0, y0, x1, y1 = box * px
        assert score == pytest.approx(want_score, abs=0.01)
        np.testing.assert_allclose([x0, y0, x1 - x0, y1 - y0], want_xywh, atol=2.0)


def test_a_batch_gives_the_frames_one_by_one(frame20, cache):
    det = build_detector(ScanConfig(detector="yolox-nano", batch=3), threads=2, environ=cache)
    frames = np.stack([frame20, frame20[:, ::-1].copy(), frame20 // 2, frame20])
    boxed = det.prepare(frames)  # 4 frames: one call of 3 and one of 1
    together = det.raw(boxed)
    alone = np.concatenate([det.raw(boxed[i:i + 1]) for i in range(4)])
    np.testing.assert_allclose(together, alone, atol=1e-4)


def test_320_finds_the_two_cars_too(frame20, cache):
    det = build_detector(ScanConfig(detector="yolox-nano", detect_size=320, batch=1), threads=2,
                         environ=cache)
    (found,) = det.detect(det.prepare(frame20[None]), 720, 1280)
    assert det.raw(det.prepare(frame20[None])).shape == (1, 40 * 40 + 20 * 20 + 10 * 10, 85)
    assert sum(1 for s, label in zip(found.scores, found.labels) if s > 0.3 and label == "car") == 2


def test_no_detector():
    assert build_detector(ScanConfig(detector="none")) is None
