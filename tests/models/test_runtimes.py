"""--runtime / --precision: choice rules, the export cache, and agreement with torch float32."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from cornermine.errors import UsageError
from cornermine.models import runtimes
from tests.conftest import CLIPS

CPU, CUDA = torch.device("cpu"), torch.device("cuda")


def test_auto_picks_openvino_fp32_on_cpu_when_installed(monkeypatch):
    monkeypatch.setattr(runtimes, "installed", lambda rt: True)
    assert runtimes.resolve("auto", None, CPU) == ("openvino", "fp32")
    assert runtimes.resolve("auto", None, CUDA) == ("torch", "fp16")
    monkeypatch.setattr(runtimes, "installed", lambda rt: rt == "torch")
    assert runtimes.resolve("auto", None, CPU) == ("torch", "fp32")
    assert runtimes.resolve("auto", "bf16", CPU) == ("torch", "bf16")


def test_bad_combinations_are_usage_errors(monkeypatch):
    monkeypatch.setattr(runtimes, "installed", lambda rt: rt != "onnxruntime")
    with pytest.raises(UsageError, match="not installed"):
        runtimes.resolve("onnxruntime", None, CPU)
    with pytest.raises(UsageError, match="not --precision fp16"):
        runtimes.resolve("torch", "fp16", CPU)
    with pytest.raises(UsageError, match="does not run on --device cuda"):
        runtimes.resolve("openvino", None, CUDA)
    with pytest.raises(UsageError, match="--runtime must be one of"):
        runtimes.resolve("tensorrt", None, CPU)


class Tiny(nn.Module):
    """Conv + adaptive pooling (which the legacy ONNX exporter cannot export)."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(3, 5, 3, padding=1)

    def forward(self, x):
        y = self.conv(x)
        return y + nn.functional.adaptive_avg_pool2d(y, (4, 4)).mean(dim=(2, 3), keepdim=True)


@pytest.mark.parametrize("runtime", ["openvino", "onnxruntime"])
def test_export_is_cached_and_matches_torch(runtime, tmp_path, monkeypatch):
    if not runtimes.installed(runtime):
        pytest.skip(f"{runtime} is not installed")
    model = Tiny().eval()
    x = torch.randn(2, 3, 32, 48)
    run = runtimes.ExportedRunner(model, "tiny-0", runtime, "fp32", tmp_path, CPU, 1)
    with torch.inference_mode():
        want, got = model(x), run(x)
    assert torch.allclose(got, want, atol=1e-4)
    path = runtimes.cache_path(tmp_path, "tiny-0", (48, 32), runtime, "fp32")
    assert path.is_file() and not list(path.parent.glob(".*tmp*"))
    assert runtimes.runtime_version(runtime) in path.name
    # a second runner loads the cache instead of exporting again
    monkeypatch.setitem(runtimes._EXPORTERS, runtime, lambda *a: pytest.fail("exported again"))
    again = runtimes.ExportedRunner(model, "tiny-0", runtime, "fp32", tmp_path, CPU, 1)
    assert torch.allclose(again(x), want, atol=1e-4)


class TwoOutputs(Tiny):
    """Tiny's output and its conv features at half the size, as (logits, features)."""

    def forward(self, x):
        y = self.conv(x)
        return y, nn.functional.avg_pool2d(y, 2)


@pytest.mark.parametrize("runtime", ["openvino", "onnxruntime"])
def test_a_two_output_model_exports_both_outputs(runtime, tmp_path):
    if not runtimes.installed(runtime):
        pytest.skip(f"{runtime} is not installed")
    model = TwoOutputs().eval()
    x = torch.randn(2, 3, 32, 48)
    got = runtimes.ExportedRunner(model, "two-0", runtime, "fp32", tmp_path, CPU, 1)(x)
    with torch.inference_mode():
        want = model(x)
    assert isinstance(got, tuple) and len(got) == 2
    for g, w in zip(got, want):
        assert g.shape == w.shape and g.dtype == torch.float32
        assert torch.allclose(g, w, atol=1e-4)


def test_a_damaged_cache_is_rebuilt(tmp_path):
    if not runtimes.installed("openvino"):
        pytest.skip("openvino is not installed")
    path = runtimes.cache_path(tmp_path, "tiny-0", (48, 32), "openvino", "fp32")
    path.parent.mkdir(parents=True)
    path.write_text("not an IR")
    run = runtimes.ExportedRunner(Tiny().eval(), "tiny-0", "openvino", "fp32", tmp_path, CPU, 1)
    assert run(torch.zeros(1, 3, 32, 48)).shape == (1, 5, 32, 48)


def _clip_frame(name: str, frame: int, size: tuple[int, int]) -> np.ndarray:
    """Frame ``frame`` of a shipped clip as (H, W, 3) uint8 RGB at ``size`` (W, H), area-resized."""
    cap = cv2.VideoCapture(str(CLIPS / name))
    for _ in range(frame + 1):
        ok, bgr = cap.read()
        assert ok, (name, frame)
    cap.release()
    return cv2.cvtColor(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)


@pytest.mark.skipif(not runtimes.installed("openvino"), reason="openvino is not installed")
def test_openvino_agrees_with_torch_on_real_frames(checkpoint, tmp_path):
    """The auto choice on CPU: >= 99.5 % of the pixels of real frames get torch float32's
    class (the shipped clips' frames 20 and 100 at 512x256)."""
    from cornermine.config import ScanConfig
    from cornermine.models.registry import ModelLocations
    from cornermine.segment.build import build_segmenter

    locations = ModelLocations(checkpoint.parent, tmp_path, allow_download=False)
    segs = {rt: build_segmenter(ScanConfig(seg_size=(512, 256), device="cpu", runtime=rt),
                                locations=locations) for rt in ("torch", "openvino")}
    assert segs["openvino"].fingerprint.endswith(":openvino-fp32")
    assert segs["torch"].fingerprint.endswith(":fp32")
    for name, frame in (("vd_test_video.mp4", 20), ("solidWhiteRight.mp4", 100)):
        rgb = _clip_frame(name, frame, (512, 256))[None]
        maps = {rt: s.segment(rgb, (256, 512)) for rt, s in segs.items()}
        assert (maps["openvino"] == maps["torch"]).mean() >= runtimes.MIN_AGREEMENT
        # soft relevance comes from the same logits, whatever runtime gave them
        soft = {rt: s.segment_soft(rgb, (256, 512), tuple(range(11, 19))) for rt, s in segs.items()}
        assert np.array_equal(soft["torch"][0], maps["torch"])
        assert np.abs(soft["openvino"][1] - soft["torch"][1]).mean() < 1e-3
        assert 0 < soft["torch"][1].mean() < 1


@pytest.mark.skipif(not runtimes.installed("openvino"), reason="openvino is not installed")
def test_openvino_feature_model_is_cached_apart_and_gives_torchs_features(checkpoint, tmp_path):
    """The two-output export (logits + enc_l3) has its own cache file, the same class maps
    as the logits-only export, and torch float32's features."""
    from cornermine.config import ScanConfig
    from cornermine.models.registry import ModelLocations
    from cornermine.segment.build import build_segmenter

    locations = ModelLocations(checkpoint.parent, tmp_path, allow_download=False)
    cfg = ScanConfig(size=(256, 128), seg_size=(256, 128), device="cpu", runtime="openvino")
    with_f = build_segmenter(cfg, locations=locations)
    plain = build_segmenter(cfg, locations=locations, features=False)
    torch_f = build_segmenter(cfg.replace(runtime="torch"), locations=locations)
    names = sorted(p.name for p in (tmp_path / "runtimes").glob("*.xml"))
    assert len(names) == 2 and sum("-feat-enc_l3-" in n for n in names) == 1
    assert with_f.feature_level == "enc_l3" and plain.feature_level is None
    assert with_f.fingerprint == plain.fingerprint  # the class maps do not change
    rgb = _clip_frame("vd_test_video.mp4", 20, (256, 128))[None]
    rel = tuple(range(11, 19))
    la, sa, fa = with_f.segment_features(rgb, (128, 256), rel)
    lb, sb, fb = plain.segment_features(rgb, (128, 256), rel)
    lt, _, ft = torch_f.segment_features(rgb, (128, 256), rel)
    assert fb is None and fa.shape == ft.shape == (1, 16, 32, 256)
    assert (la == lb).mean() >= 0.9999 and np.abs(sa - sb).max() < 1e-4
    assert np.abs(fa - ft).max() <= 1e-3 * np.abs(ft).max()
