"""Fixtures for model tests: the shipped checkpoint and clips, and the reference vectors
that only ``../shared`` beside the repository holds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.conftest import CHECKPOINT, CLIPS, SHARED

REFERENCE = SHARED / "models" / "espnetv2_reference.npz"


def need(path: Path) -> Path:
    """Skip the test, naming the file, when the shared material is absent."""
    if not path.exists():
        pytest.skip(f"shared test material not found: {path} (../shared beside the repo)")
    return path


@pytest.fixture(scope="session")
def checkpoint() -> Path:
    """The packaged ESPNetv2 checkpoint (it ships with every clone and install)."""
    return CHECKPOINT


@pytest.fixture(scope="session")
def videos_dir() -> Path:
    """The shipped real clips (``examples/data``)."""
    return CLIPS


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
