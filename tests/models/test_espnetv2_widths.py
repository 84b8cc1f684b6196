"""ESPNetv2 at every width: the published Cityscapes checkpoints of s = 1.0 and 1.5 load
strictly into the network built at that width and segment a frame; the width comes from a
card's ``build``. The checkpoints sit in ``$CORNERMINE_MODELS`` or ``../shared/models``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from cornermine.models import espnetv2, registry
from cornermine.models.loading import load_strict

from .conftest import SHARED, need

WIDTH_FILES = {1.0: "espnetv2_s_1.0_city_512x256.pth", 1.5: "espnetv2_s_1.5_city_512x256.pth"}


def _models_dir() -> Path:
    return Path(os.environ.get("CORNERMINE_MODELS") or SHARED / "models")


@pytest.mark.parametrize("width", sorted(WIDTH_FILES))
def test_a_checkpoint_of_another_width_loads_and_runs(width, videos_dir):
    path = need(_models_dir() / WIDTH_FILES[width])
    state = torch.load(path, map_location="cpu", weights_only=True)
    net = espnetv2.espnetv2_city(width)
    net.load_state_dict(state, strict=True)
    assert load_strict(espnetv2.espnetv2_city(width), path).base_net.level4_0.act.weight.numel() \
        == espnetv2.encoder_channels(width)[3]
    from cornermine.segment.base import IMAGENET_MEAN, IMAGENET_STD, preprocess
    from cornermine.video.decode import iter_chunks
    from cornermine.video.discover import discover

    rgb = next(iter_chunks(discover([videos_dir / "solidWhiteRight.mp4"])[0], 1)).rgb
    x = preprocess(rgb[:1], (512, 256), IMAGENET_MEAN, IMAGENET_STD, torch.device("cpu"))
    with torch.inference_mode():
        y = net.eval()(x)
    assert y.shape == (1, espnetv2.NUM_OUTPUTS, 256, 512)
    labels = y.argmax(1)
    road, sky = 0, 10  # Cityscapes trainIds; a road-and-sky frame at any width
    assert (labels == road).float().mean() > 0.2 and (labels == sky).float().mean() > 0.2


def test_the_network_refuses_a_width_it_does_not_know():
    with pytest.raises(ValueError, match="width"):
        espnetv2.espnetv2_city(0.5)


def test_the_default_card_builds_its_width():
    net = registry.MODELS["espnetv2_s2.city"].build()
    assert net.width == 2.0 and espnetv2.encoder_channels(2.0) == (32, 128, 256, 512)
