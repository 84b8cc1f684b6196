"""Tests generated from the registries, as timm does: every pretrained segmentation model
and every predictor kind gets these checks by being registered, without a test of its own."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cornermine.config import ScanConfig
from cornermine.models import registry
from cornermine.predict.registry import PREDICTORS, build_predictor, learned_kinds
from cornermine.training.run import TrainConfig, recipe_class, train

from ..conftest import textured_background, write_video


@pytest.mark.parametrize("name", sorted(registry.MODELS))
def test_segmentation_model_matches_its_card(name):
    card = registry.MODELS[name]
    assert len(card.classes) == len(card.class_map)
    assert set(card.class_map) <= set(range(19)) | {255}
    torch.manual_seed(0)
    model = card.build().eval()
    with torch.inference_mode():
        y = model(torch.randn(1, 3, 64, 128))
    assert y.shape == (1, len(card.class_map), 64, 128)
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("alias", sorted(registry.ALIASES))
def test_every_alias_names_a_card(alias):
    assert registry.get_card(alias).name == registry.ALIASES[alias]


def _panning(n: int, w: int = 64, h: int = 32) -> np.ndarray:
    """(n, h, w) uint8 grey frames of a texture moving 1 px per frame."""
    base = textured_background(h, w + n, seed=3)[..., 0]
    return np.stack([base[:, i:i + w] for i in range(n)])


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, str]:
    """kind -> a checkpoint of each learned predictor, trained for one step (tiny preset)."""
    folder = tmp_path_factory.mktemp("registry_models")
    video = write_video(folder / "pan.mp4", list(_panning(12)), fps=10)
    paths = {}
    for kind in learned_kinds():
        out = folder / f"{kind}.pt"
        train([video], out, TrainConfig(size=(64, 32), history=2, preset="tiny", epochs=1,
                                        max_steps=1, arch=kind, device="cpu"))
        paths[kind] = str(out)
    return paths


@pytest.mark.parametrize("kind", sorted(PREDICTORS))
def test_every_predictor_streams_predictions_of_the_frame_size(kind, trained, one_torch_thread):
    entry = PREDICTORS[kind]
    spec = f"{kind}:{trained[kind]}" if entry.takes_model else kind
    pred = build_predictor(ScanConfig(size=(64, 32), history=2, predictor=spec, device="cpu"))
    assert pred.fingerprint and pred.name
    frames = _panning(10)
    stream = pred.open_stream(2)
    pos_a, a = stream.push(frames[:4])
    pos_b, b = stream.push(frames[4:])
    assert pos_a.tolist() == [2, 3] and pos_b.tolist() == list(range(6))  # n = 2 warm-up frames
    x_hat = np.concatenate([a, b])
    assert x_hat.shape == (8, 32, 64) and x_hat.dtype == np.float32
    assert np.isfinite(x_hat).all() and x_hat.min() >= 0 and x_hat.max() <= 255


@pytest.mark.parametrize("kind", learned_kinds())
def test_every_learned_kind_has_a_complete_recipe(kind):
    cls = recipe_class(kind)
    cfg = TrainConfig(size=(64, 32), history=2, preset="tiny", arch=kind)
    assert "parameters" in cls.describe(cfg)
    assert cls.default_batch(cfg) >= 1
    for method in ("load", "start", "train_mode", "step", "rates", "validate", "save"):
        assert callable(getattr(cls, method, None)), (kind, method)


@pytest.mark.parametrize("kind", [k for k, e in PREDICTORS.items() if e.size_multiple > 1])
def test_the_size_rule_of_a_kind_is_enforced_before_loading(kind):
    m = PREDICTORS[kind].size_multiple
    with pytest.raises(Exception, match=f"divisible by {m}"):
        build_predictor(ScanConfig(size=(64 + m // 2, 32), predictor=f"{kind}:/no/such/file.pt"))
