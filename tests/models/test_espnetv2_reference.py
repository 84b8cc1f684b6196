"""ESPNetv2 against the reference vectors of ``../shared/models/espnetv2_reference.npz``.

Tolerances from ``espnetv2_reference.md``: float32 logits and stage outputs max|d| <= 1e-4,
float16-stored 1024x512 logits <= 1e-2, argmax identical wherever our top-2 gap >= 1e-3
and on at least 99.99 % of pixels.
"""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import pytest
import torch

from cornermine.segment.base import IMAGENET_MEAN, IMAGENET_STD, preprocess
from tests.models.conftest import REFERENCE

if not REFERENCE.exists():  # one skip for the module, not one per case
    pytest.skip(f"the reference vectors {REFERENCE} are not here (CI has ../shared beside the "
                "clone); the shipped checkpoint is tested without them", allow_module_level=True)

CASES = ["swr_f100_512x256", "vd_f20_512x256", "swr_f100_1024x512", "vd_f20_1024x512"]
STAGES = ["enc_l1", "enc_l2", "enc_l3_0", "enc_l3", "enc_l4_0", "enc_l4", "dec_l1", "merge_l2",
          "dec_l2", "merge_l3", "dec_l3", "merge_l4", "dec_l4"]


def _check_argmax(logits: np.ndarray, ref_argmax: np.ndarray) -> None:
    ours = logits.argmax(0)
    top2 = np.sort(logits, axis=0)[-2:]
    clear = (top2[1] - top2[0]) >= 1e-3
    assert np.array_equal(ours[clear], ref_argmax[clear])
    assert (ours == ref_argmax).mean() >= 0.9999


def test_synthetic_stages_and_logits(espnetv2_model, reference):
    x = torch.from_numpy(reference["synthetic_64x128_input"])
    with torch.inference_mode():
        stages = espnetv2_model.forward_stages(x)
    for name in STAGES:
        ref = reference[f"synthetic_64x128_stage_{name}"]
        assert stages[name].shape == ref.shape, name
        assert np.abs(stages[name].numpy() - ref).max() <= 1e-4, name
    logits = stages["logits"].numpy()
    assert np.abs(logits - reference["synthetic_64x128_logits"]).max() <= 1e-4


@pytest.mark.parametrize("case", CASES)
def test_real_frames(espnetv2_model, reference, case):
    x = torch.from_numpy(reference[f"{case}_input"])
    with torch.inference_mode():
        y = espnetv2_model(x).numpy()
    assert y.shape == (1, 20, *x.shape[-2:])
    rows, cols = reference[f"{case}_rows"], reference[f"{case}_cols"]
    ref = reference[f"{case}_logits"]
    tol = 1e-2 if ref.dtype == np.float16 else 1e-4
    assert np.abs(y[0][:, rows][:, :, cols] - ref[0].astype(np.float32)).max() <= tol
    _check_argmax(y[0], reference[f"{case}_argmax"])
    assert not (y[0].argmax(0) == 19).any()  # background never wins on these frames


@pytest.mark.parametrize("video,frame,case,sha", [
    ("vd_test_video.mp4", 20, "vd_f20_512x256", "516517e0d6583bf6f70cf9ddaffed828f94b04564232335f3e6c8df396eb5a53"),
])
def test_preprocess_matches_reference_input(reference, videos_dir, video, frame, case, sha):
    cap = cv2.VideoCapture(str(videos_dir / video))
    for _ in range(frame + 1):
        ok, bgr = cap.read()
        assert ok
    cap.release()
    if hashlib.sha256(bgr.tobytes()).hexdigest() != sha:
        pytest.skip(f"this OpenCV/FFmpeg decodes frame {frame} of {video} differently from the reference")
    x = preprocess(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)[None], (512, 256), IMAGENET_MEAN, IMAGENET_STD)
    assert np.array_equal(x.numpy(), reference[f"{case}_input"])


def test_feature_output_is_the_reference_encoder_level(espnetv2_model, reference):
    """WithFeatures: the logits of the plain forward and the reference enc_l3, from one call;
    its native variant ends at dec_l4 as NativeResolution does."""
    from cornermine.models.espnetv2 import NativeResolution, WithFeatures

    x = torch.from_numpy(reference["synthetic_64x128_input"])
    with torch.inference_mode():
        logits, feats = WithFeatures(espnetv2_model)(x)
        assert torch.equal(logits, espnetv2_model(x))
        native, feats2 = WithFeatures(espnetv2_model, native=True)(x)
        assert torch.equal(native, NativeResolution(espnetv2_model)(x)) and torch.equal(feats, feats2)
    ref = reference["synthetic_64x128_stage_enc_l3"]
    assert feats.shape == ref.shape and np.abs(feats.numpy() - ref).max() <= 1e-4


@pytest.mark.parametrize("case", ["vd_f20_512x256", "swr_f100_512x256"])
def test_segmenter_pipeline_matches_reference(reference, checkpoint, espnetv2_model, case):
    """build_segmenter (BN folded, channels_last) on the uint8 image inside ``*_input``."""
    from cornermine.config import ScanConfig
    from cornermine.models.registry import ModelLocations
    from cornermine.segment.build import build_segmenter

    x = reference[f"{case}_input"][0]
    mean, std = np.array(IMAGENET_MEAN)[:, None, None], np.array(IMAGENET_STD)[:, None, None]
    rgb = np.rint((x * std + mean) * 255).astype(np.uint8).transpose(1, 2, 0)
    h, w = rgb.shape[:2]
    locations = ModelLocations(checkpoint.parent, checkpoint.parent / "no-cache", allow_download=False)
    # the reference logits are eager torch float32's; other runtimes: test_runtimes.py
    seg = build_segmenter(ScanConfig(seg_size=(w, h), device="cpu", runtime="torch"),
                          locations=locations)
    assert seg.fingerprint.startswith("espnetv2_s2.city@a72d59699801c7ce:")
    with torch.inference_mode():
        logits = seg.scores(rgb[None], (h, w))[0].numpy()
    rows, cols = reference[f"{case}_rows"], reference[f"{case}_cols"]
    assert np.abs(logits[:, rows][:, :, cols] - reference[f"{case}_logits"][0]).max() <= 1e-4
    _check_argmax(logits, reference[f"{case}_argmax"])
    labels = seg.segment(rgb[None], (h, w))[0]
    assert np.array_equal(labels, np.where(logits.argmax(0) == 19, 255, logits.argmax(0)))
    # the same call hands over the encoder features, channels-last, as forward_stages has them
    assert seg.feature_level == "enc_l3"
    labels2, _, feats = seg.segment_features(rgb[None], (h, w), tuple(range(11, 19)))
    assert np.array_equal(labels2[0], labels)
    assert feats.shape == (1, h // 8, w // 8, 256) and feats.dtype == np.float32
    with torch.inference_mode():
        want = espnetv2_model.forward_stages(preprocess(rgb[None], (w, h), IMAGENET_MEAN,
                                                        IMAGENET_STD))["enc_l3"][0]
    assert np.abs(feats[0] - want.permute(1, 2, 0).numpy()).max() <= 1e-3  # BN folded
