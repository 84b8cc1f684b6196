"""Fixtures for model tests: the shared material beside the repository (``../shared``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
MODELS = SHARED / "models"
CHECKPOINT = MODELS / "espnetv2_s_2.0_city_1024x512.pth"
REFERENCE = MODELS / "espnetv2_reference.npz"
VIDEOS = SHARED / "data" / "videos"


def need(path: Path) -> Path:
    """Skip the test, naming the file, when the shared material is absent."""
    if not path.exists():
        pytest.skip(f"shared test material not found: {path} (../shared beside the repo)")
    return path


@pytest.fixture(scope="session")
def checkpoint() -> Path:
    return need(CHECKPOINT)


@pytest.fixture(scope="session")
def keys_file() -> Path:
    return need(MODELS / "espnetv2_s_2.0_city_1024x512.keys.txt")


@pytest.fixture(scope="session")
def videos_dir() -> Path:
    return need(VIDEOS)


@pytest.fixture(scope="session")
def espnetv2_model(checkpoint):
    """The ESPNetv2 model with the published Cityscapes weights, eval mode, 2 threads."""
    from cornermine.models.espnetv2 import espnetv2_s2_city
    from cornermine.models.loading import load_strict

    torch.set_num_threads(2)
    return load_strict(espnetv2_s2_city(), checkpoint)


@pytest.fixture(scope="session")
def reference():
    with np.load(need(REFERENCE), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
