"""The segmentation CLI end to end: overlays of real frames, ``models list/import``, the
offline message, and scans with ESPNetv2 and with users' own TorchScript/export/ONNX files."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn
from typer.testing import CliRunner

from cornermine.cli.main import app
from tests.conftest import CHECKPOINT
from tests.conftest import CLIPS as VIDEOS

ROAD, BUILDING, VEGETATION, SKY, CAR = 0, 2, 8, 10, 13


def _invoke(args, env):
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    return result


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One user cache for the module: the exported runtime models (OpenVINO) are built once."""
    return tmp_path_factory.mktemp("xdg")


@pytest.fixture
def env_packaged(shared_cache):
    """A user's environment: no CORNERMINE_MODELS, offline; the packaged weights are found."""
    return {"CORNERMINE_MODELS": None, "XDG_CACHE_HOME": str(shared_cache),
            "CORNERMINE_OFFLINE": "1"}


@pytest.fixture
def env_empty(tmp_path, monkeypatch):
    """No copy anywhere: not even the packaged one."""
    from cornermine.models import registry

    monkeypatch.setattr(registry, "PACKAGED_DIR", tmp_path / "no-package")
    return {"CORNERMINE_MODELS": None, "XDG_CACHE_HOME": str(tmp_path / "xdg"),
            "HOME": str(tmp_path / "home"), "CORNERMINE_OFFLINE": "1"}


def _labels(out: Path, stem: str, frame: int) -> np.ndarray:
    lab = cv2.imread(str(out / f"{stem}_f{frame:06d}_labels.png"), cv2.IMREAD_UNCHANGED)
    assert lab is not None and lab.dtype == np.uint8 and lab.ndim == 2
    assert (out / f"{stem}_f{frame:06d}.png").is_file()
    return lab


def _share(region: np.ndarray, classes) -> float:
    return float(np.isin(region, classes).mean())


@pytest.mark.parametrize("video,frame,want_car", [("vd_test_video.mp4", 20, True),
                                                  ("solidWhiteRight.mp4", 100, False)])
def test_overlay_of_a_real_frame(tmp_path, env_packaged, video, frame, want_car):
    src = VIDEOS / video
    r = _invoke(["segment", src, "--dest", tmp_path / "seg", "--frames", frame,
                 "--seg-size", "512x256", "--device", "cpu"], env_packaged)
    assert r.exit_code == 0, r.output
    lab = _labels(tmp_path / "seg", src.stem, frame)
    h, w = lab.shape
    assert (h, w) == cv2.imread(str(tmp_path / "seg" / f"{src.stem}_f{frame:06d}.png")).shape[:2]
    bottom_centre = lab[int(0.85 * h):, int(0.4 * w):int(0.6 * w)]
    assert np.bincount(bottom_centre.ravel(), minlength=256).argmax() == ROAD
    assert _share(lab[: h // 8], [SKY, BUILDING, VEGETATION]) > 0.8
    if want_car:
        assert (lab == CAR).mean() > 0.005
    assert not (lab == 19).any()


def test_overlay_of_an_image(tmp_path, env_packaged):
    cap = cv2.VideoCapture(str(VIDEOS / "vd_test_video.mp4"))
    ok, bgr = cap.read()
    cap.release()
    assert ok
    cv2.imwrite(str(tmp_path / "frame.jpg"), bgr)
    r = _invoke(["segment", tmp_path / "frame.jpg", "--dest", tmp_path / "seg", "--seg-size", "256x128"], env_packaged)
    assert r.exit_code == 0, r.output
    assert _labels(tmp_path / "seg", "frame", 0).shape == bgr.shape[:2]


def test_models_list_and_import(tmp_path, env_packaged, env_empty):
    # env_empty hides the packaged copy for the whole test: name its folder instead
    r = _invoke(["models", "list"], {**env_packaged, "CORNERMINE_MODELS": str(CHECKPOINT.parent)})
    assert r.exit_code == 0, r.output
    assert "espnetv2_s2.city" in r.output and str(CHECKPOINT) in r.output
    assert "a72d59699801c7ce8e8b89a53af9097eaaa60dc12180ecde86fd700ba1222fe8" in r.output
    assert "MIT" in r.output and "non-commercial" in r.output
    assert "missing" in _invoke(["models", "list"], env_empty).output
    copy = tmp_path / "download" / "weights.pth"
    copy.parent.mkdir()
    shutil.copyfile(CHECKPOINT, copy)
    r = _invoke(["models", "import", copy], env_empty)
    assert r.exit_code == 0, r.output
    cached = tmp_path / "xdg" / "cornermine" / CHECKPOINT.name
    assert cached.read_bytes() == CHECKPOINT.read_bytes()
    assert str(cached) in _invoke(["models", "list"], env_empty).output
    (tmp_path / "bad.pth").write_bytes(b"nope")
    r = _invoke(["models", "import", tmp_path / "bad.pth"], env_empty)
    assert r.exit_code == 5 and "matches no known model" in r.output


OUT_FLAG = {"scan": "--out", "segment": "--dest"}


@pytest.mark.parametrize("command", ["scan", "segment"])
def test_offline_without_weights_fails_first_with_one_line(tmp_path, env_empty, command):
    src = VIDEOS / "vd_test_video.mp4"
    r = _invoke([command, src, OUT_FLAG[command], tmp_path / "out"], env_empty)
    assert r.exit_code == 5
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "cornermine models import" in lines[0]
    out = tmp_path / "out"  # models are resolved before OUT is created
    assert not out.exists()


def _make_video(path: Path, n: int = 12, size=(128, 64)) -> Path:
    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (w, h))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (h, w + n * 2, 3), dtype=np.uint8)
    for i in range(n):
        writer.write(np.ascontiguousarray(base[:, 2 * i:2 * i + w]))
    writer.release()
    return path


def _save_user_model(kind: str, path: Path) -> None:
    torch.manual_seed(0)
    net = nn.Conv2d(3, 19, 1).eval()
    x = torch.zeros(2, 3, 64, 128)
    if kind == "torchscript":
        torch.jit.save(torch.jit.trace(net, x), str(path))
    elif kind == "export":
        auto = torch.export.Dim.AUTO
        torch.export.save(torch.export.export(net, (x,), dynamic_shapes=({0: auto, 2: auto, 3: auto},)), str(path))
    else:
        onnx = pytest.importorskip("onnx")
        pytest.importorskip("onnxruntime")
        from onnx import TensorProto, helper, numpy_helper

        graph = helper.make_graph(
            [helper.make_node("Conv", ["x", "w", "b"], ["y"])], "tiny",
            [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", 3, "h", "w"])],
            [helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", 19, "h", "w"])],
            initializer=[numpy_helper.from_array(net.weight.detach().numpy(), "w"),
                         numpy_helper.from_array(net.bias.detach().numpy(), "b")])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        model.ir_version = 8
        onnx.save(model, str(path))


@pytest.mark.slow
@pytest.mark.parametrize("kind,name", [("torchscript", "m.pt"), ("export", "m.pt2"), ("onnx", "m.onnx")])
def test_scan_with_a_user_model(tmp_path, env_empty, kind, name):
    from cornermine import read_corpus

    video = _make_video(tmp_path / "clip.mp4")
    _save_user_model(kind, tmp_path / name)
    out = tmp_path / "out"
    r = _invoke(["scan", video, "--out", out, "--segmenter", f"{kind}:{tmp_path / name}",
                 "--seg-size", "128x64", "--size", "128x64", "--patch", "16", "--detector", "none",
                 "--quiet"], env_empty)
    assert r.exit_code == 0, r.output
    corpus = read_corpus(out)
    assert len(corpus) == 12 and "rel_frac" in corpus.columns


@pytest.mark.slow
def test_scan_with_espnetv2_on_a_real_clip(tmp_path, env_packaged):
    from cornermine import read_corpus

    video = VIDEOS / "vd_test_video.mp4"
    r = _invoke(["scan", video, "--out", tmp_path / "out", "--seg-size", "512x256", "--fps", "5", "--history", "2",
                 "--device", "cpu", "--quiet"], env_packaged)
    assert r.exit_code == 0, r.output
    corpus = read_corpus(tmp_path / "out").dropna(subset=["rel_frac"])  # the first frames are unscored
    assert len(corpus) >= 5
    assert (corpus["rel_frac"] > 0).all()  # two cars ahead in every frame


@pytest.mark.parametrize("command", ["scan", "segment"])
@pytest.mark.parametrize("how", ["env", "flag"])
def test_missing_models_folder_or_weights_file_is_one_line_naming_it(tmp_path, env_empty,
                                                                     command, how):
    src = VIDEOS / "vd_test_video.mp4"
    missing = tmp_path / "not-there"
    env = {**env_empty, "CORNERMINE_MODELS": str(missing)} if how == "env" else env_empty
    extra = ["--seg-weights", missing / "w.pth"] if how == "flag" else []
    r = _invoke([command, src, OUT_FLAG[command], tmp_path / "out", *extra], env)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 5 and len(lines) == 1, r.output
    assert str(missing) in lines[0] and not (tmp_path / "out").exists()
