"""The model builder (card -> weights -> runner -> fingerprint in one call) and the
``--segmenter`` registry it serves."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import pytest
import torch

from cornermine.errors import ModelError
from cornermine.models import builder, registry
from cornermine.models.builder import BuiltModel, Loaded, ModelRequest, Usage, build_model
from cornermine.segment import registry as segmenters

HEAVY = {"torch", "cv2", "numpy", "pandas", "pyarrow"}


def test_the_segmenter_registry_imports_nothing_heavy():
    tree = ast.parse(Path(segmenters.__file__).read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported <= set(sys.stdlib_module_names) | {"__future__"}, imported & (HEAVY | {"cornermine"})


def test_the_specs_read_the_registry():
    named = "espnetv2 | espnetv2-s2-1024 | espnetv2-s2-512 | espnetv2-s1.5-512 | espnetv2-s1-512"
    assert segmenters.segmenter_specs() == f"{named} | none | torchscript:PATH | export:PATH.pt2 | onnx:PATH"
    assert segmenters.segmenter_specs(with_none=False) == f"{named} | torchscript:PATH | export:PATH.pt2 | onnx:PATH"
    assert set(segmenters.USER_MODEL_KINDS) <= set(builder.LOADERS)


@pytest.mark.parametrize("name", segmenters.pretrained_names())
def test_every_pretrained_segmenter_names_a_card(name):
    card = segmenters.SEGMENTERS[name].card
    assert card in registry.MODELS
    assert registry.get_card(name).name == card  # `cornermine models download NAME` agrees


def test_the_fingerprint_keeps_its_order():
    usage = Usage(inputs=("768x384", "s1"), outputs=("map@12345678",), schedule=("every3-dis-medium",),
                  tag_native=True)
    assert builder.fingerprint("m@abc", usage, "torch", "fp32", native=True) == \
        "m@abc:768x384:s1:native:map@12345678:fp32:every3-dis-medium"
    assert builder.fingerprint("m@abc", dataclasses.replace(usage, tag_native=False), "openvino", "bf16",
                               native=True) == "m@abc:768x384:s1:map@12345678:openvino-bf16:every3-dis-medium"


def test_a_card_of_another_kind_is_one_loader_entry(tmp_path, monkeypatch):
    """A network whose file is the model (an ONNX detector, say) needs a loader for its
    weights format and nothing else: the same call resolves, loads and fingerprints it."""
    weights = tmp_path / "detector.onnx"
    weights.write_bytes(b"not really onnx")
    card = dataclasses.replace(registry.MODELS["espnetv2_s2.city"], name="detector", build=None,
                               weights_format="fake-onnx", sha256="0" * 64)
    seen = {}

    def load(card, path, sha, request):
        seen.update(path=path, sha=sha)
        return Loaded(lambda x: x, "openvino", "fp32")

    monkeypatch.setitem(builder.LOADERS, "fake-onnx", load)
    built = build_model(card, ModelRequest(device=torch.device("cpu"), input_sizes=((416, 416),),
                                           weights=str(weights), usage=Usage(inputs=("416x416",))))
    assert isinstance(built, BuiltModel) and seen["path"] == weights
    assert built.fingerprint == f"detector@{seen['sha'][:16]}:416x416:openvino-fp32"


def test_an_unknown_weights_format_is_named(tmp_path):
    weights = tmp_path / "w.bin"
    weights.write_bytes(b"x")
    card = dataclasses.replace(registry.MODELS["espnetv2_s2.city"], weights_format="nope")
    with pytest.raises(ModelError, match="nope"):
        build_model(card, ModelRequest(device=torch.device("cpu"), input_sizes=(), weights=str(weights)))


def test_a_users_file_must_exist(tmp_path):
    with pytest.raises(ModelError, match="no such file"):
        builder.file_card("onnx", tmp_path / "absent.onnx")
    (tmp_path / "m.pt2").write_bytes(b"")
    assert builder.file_card("torchscript", tmp_path / "m.pt2").weights_format == "export"
