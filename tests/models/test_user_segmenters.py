"""Users' own models: TorchScript, torch.export .pt2 and ONNX files through build_segmenter,
class maps, multi-scale and the probability resize to the analysis size."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from cornermine.config import ScanConfig
from cornermine.errors import ModelError, UsageError
from cornermine.models.loading import module_runner
from cornermine.segment.base import load_class_map
from cornermine.segment.build import build_segmenter
from cornermine.segment.net import NetSegmenter

SEG = (64, 32)  # network input (w, h)
OUT = (16, 32)  # analysis (h, w)


def _net(outputs: int = 20, seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Conv2d(3, outputs, 1), nn.AvgPool2d(2))  # logits at half size
    return net.eval()


def _frames(n: int = 3) -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (n, 48, 80, 3), dtype=np.uint8)


def _save_torchscript(net, path):
    torch.jit.save(torch.jit.trace(net, torch.zeros(1, 3, SEG[1], SEG[0])), str(path))


def _save_export(net, path, static=False):
    x = torch.zeros(1 if static else 2, 3, SEG[1], SEG[0])
    auto = torch.export.Dim.AUTO
    dyn = None if static else ({0: auto, 2: auto, 3: auto},)
    torch.export.save(torch.export.export(net, (x,), dynamic_shapes=dyn), str(path))


def _save_onnx(net, path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    conv = net[0]
    w = numpy_helper.from_array(conv.weight.detach().numpy(), "w")
    b = numpy_helper.from_array(conv.bias.detach().numpy(), "b")
    graph = helper.make_graph(
        [helper.make_node("Conv", ["x", "w", "b"], ["c"]),
         helper.make_node("AveragePool", ["c"], ["y"], kernel_shape=[2, 2], strides=[2, 2])],
        "tiny", [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", 3, "h", "w"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", conv.out_channels, "h2", "w2"])],
        initializer=[w, b])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))


def _expected(net, cfg) -> np.ndarray:
    ids = tuple(range(19)) + (255,)
    seg = NetSegmenter(module_runner(net, torch.device("cpu"), False), name="eager", fingerprint="",
                       class_ids=ids, seg_size=cfg.seg_size, scales=cfg.seg_scales)
    return seg.segment(_frames(), OUT)


@pytest.mark.parametrize("kind,suffix", [("torchscript", ".pt"), ("torchscript", ".pt2"),
                                         ("export", ".pt2"), ("onnx", ".onnx")])
def test_user_model_kinds_agree_with_eager(tmp_path, kind, suffix):
    pytest.importorskip("onnxruntime") if kind == "onnx" else None
    net = _net()
    path = tmp_path / f"m{suffix}"
    {".pt": _save_torchscript, ".pt2": _save_export, ".onnx": _save_onnx}[suffix](net, path)
    cfg = ScanConfig(segmenter=f"{kind}:{path}", seg_size=SEG, device="cpu")
    seg = build_segmenter(cfg)
    assert seg.name.endswith(path.name) and "64x32" in seg.fingerprint
    labels = seg.segment(_frames(), OUT)
    assert labels.shape == (3, *OUT) and labels.dtype == np.uint8
    assert not (labels == 19).any()  # output 19 becomes void
    np.testing.assert_array_equal(labels, _expected(net, cfg))
    assert seg.feature_level is None  # users' own models hand over no features
    assert seg.segment_features(_frames(), OUT, (11, 13))[2] is None


def test_static_export_runs_frame_by_frame_and_checks_size(tmp_path):
    net = _net()
    _save_export(net, tmp_path / "s.pt2", static=True)
    seg = build_segmenter(ScanConfig(segmenter=f"export:{tmp_path / 's.pt2'}", seg_size=SEG))
    assert seg.max_batch == 1 and seg.segment(_frames(), OUT).shape == (3, *OUT)
    with pytest.raises(UsageError, match="--seg-size 64x32"):
        build_segmenter(ScanConfig(segmenter=f"export:{tmp_path / 's.pt2'}", seg_size=(128, 64)))


def test_class_map_file(tmp_path):
    net = _net(outputs=4)
    with torch.no_grad():
        net[0].weight.zero_()
        net[0].bias.copy_(torch.tensor([0.0, 0.0, 0.0, 5.0]))  # output 3 wins everywhere
    _save_torchscript(net, tmp_path / "m.pt")
    spec = f"torchscript:{tmp_path / 'm.pt'}"
    with pytest.raises(UsageError, match="--class-map"):
        build_segmenter(ScanConfig(segmenter=spec, seg_size=SEG))
    cmap = tmp_path / "map.json"
    cmap.write_text(json.dumps(["road", 1, None, "car"]))
    seg = build_segmenter(ScanConfig(segmenter=spec, seg_size=SEG, class_map=str(cmap)))
    assert (seg.segment(_frames(2), OUT) == 13).all()
    assert "map@" in seg.fingerprint
    cmap.write_text(json.dumps(["road", 1, None, "void"]))
    seg = build_segmenter(ScanConfig(segmenter=spec, seg_size=SEG, class_map=str(cmap)))
    assert (seg.segment(_frames(2), OUT) == 255).all()


def test_class_map_validation(tmp_path):
    f = tmp_path / "m.json"
    f.write_text(json.dumps([0, "sky", 255, None, "void"]))
    assert load_class_map(f) == (0, 10, 255, 255, 255)
    with pytest.raises(UsageError, match="3 outputs"):
        load_class_map(f, num_outputs=3)
    for bad in ([19], ["kangaroo"], [True], {}, []):
        f.write_text(json.dumps(bad))
        with pytest.raises(UsageError):
            load_class_map(f)


def test_multi_scale_sums_probabilities(tmp_path):
    net = _net()
    _save_torchscript(net, tmp_path / "m.pt")
    cfg = ScanConfig(segmenter=f"torchscript:{tmp_path / 'm.pt'}", seg_size=SEG, seg_scales=(0.5, 1.0, 1.5))
    seg = build_segmenter(cfg)
    assert seg.input_sizes() == [(32, 16), (64, 32), (96, 48)]
    scores = seg.scores(_frames(1), OUT)
    assert scores.shape == (1, 20, *OUT)
    assert torch.allclose(scores.sum(1), torch.full((1, *OUT), 3.0), atol=1e-5)


def test_bad_specs_and_files(tmp_path):
    with pytest.raises(UsageError, match="unknown --segmenter"):
        build_segmenter(ScanConfig(segmenter="deeplab"))
    with pytest.raises(ModelError, match="no such file"):
        build_segmenter(ScanConfig(segmenter=f"onnx:{tmp_path / 'absent.onnx'}"))
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ModelError, match="TorchScript"):
        build_segmenter(ScanConfig(segmenter=f"torchscript:{tmp_path / 'junk.pt'}", seg_size=SEG))
    _save_torchscript(_net(outputs=7), tmp_path / "m7.pt")
    with pytest.raises(UsageError, match="7 outputs"):
        build_segmenter(ScanConfig(segmenter=f"torchscript:{tmp_path / 'm7.pt'}", seg_size=SEG))


def test_onnx_without_onnxruntime_names_the_extra(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *a, **kw):
        if name == "onnxruntime":
            raise ImportError("no onnxruntime")
        return real_import(name, *a, **kw)

    (tmp_path / "m.onnx").write_bytes(b"x")
    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ModelError, match=r"cornermine\[onnx\]"):
        build_segmenter(ScanConfig(segmenter=f"onnx:{tmp_path / 'm.onnx'}"))
