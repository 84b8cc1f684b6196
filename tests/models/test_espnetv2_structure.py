"""Structure of the ESPNetv2 module: checkpoint keys, strict loading, sizes, no NaNs."""

from __future__ import annotations

import pytest
import torch

from cornermine.errors import ModelError
from cornermine.models.espnetv2 import ESPNetv2Seg
from cornermine.models.loading import load_strict


def test_keys_and_shapes_match_the_published_checkpoint(checkpoint):
    """Every tensor name and shape of the shipped (sha256-verified) upstream checkpoint."""
    published = torch.load(checkpoint, map_location="cpu", weights_only=True)
    expected = {k: tuple(v.shape) for k, v in published.items()}
    ours = {k: tuple(v.shape) for k, v in ESPNetv2Seg().state_dict().items()}
    assert ours == expected
    assert len(ours) == 526


def test_strict_loading_rejects_missing_and_extra_keys(tmp_path, checkpoint):
    sd = torch.load(checkpoint, map_location="cpu", weights_only=True)
    sd.pop("bu_dec_l4.merge_layer.3.bias")
    torch.save(sd, tmp_path / "missing.pth")
    with pytest.raises(ModelError, match="missing"):
        load_strict(ESPNetv2Seg(), tmp_path / "missing.pth")
    sd = ESPNetv2Seg().state_dict()
    sd["base_net.level5.conv.weight"] = torch.zeros(1)
    torch.save({"state_dict": sd}, tmp_path / "extra.pth")
    with pytest.raises(ModelError, match="unexpected"):
        load_strict(ESPNetv2Seg(), tmp_path / "extra.pth")


def test_wrapped_and_prefixed_checkpoints_load(tmp_path):
    sd = {f"module.{k}": v for k, v in ESPNetv2Seg().state_dict().items()}
    torch.save({"state_dict": sd}, tmp_path / "wrapped.pth")
    load_strict(ESPNetv2Seg(), tmp_path / "wrapped.pth")


def test_not_a_checkpoint_is_a_model_error(tmp_path):
    (tmp_path / "junk.pth").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a loadable"):
        load_strict(ESPNetv2Seg(), tmp_path / "junk.pth")


def test_random_init_forward_sizes_and_finite():
    torch.manual_seed(0)
    model = ESPNetv2Seg().eval()
    with torch.inference_mode():
        y = model(torch.randn(2, 3, 32, 48))
    assert y.shape == (2, 20, 32, 48)
    assert torch.isfinite(y).all()
    with pytest.raises(ValueError, match="multiples of 16"):
        model(torch.randn(1, 3, 40, 48))
