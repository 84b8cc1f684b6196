"""Checkpoint files of the learned predictors (AE, PredNet, flow residual): one format
record, read with ``torch.load(..., weights_only=True)``, written atomically; and the
preprocessing record a checkpoint must match at scan time.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from cornermine.errors import ModelError
from cornermine.store.files import atomic_file


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (weights and biases)."""
    return sum(p.numel() for p in module.parameters())


# --- checkpoints --------------------------------------------------------------------------


def preprocess_dict(size: tuple[int, int], history: int, fps: float | None,
                    image_fps: float) -> dict:
    """The preprocessing a model was trained with; scans must match it exactly.

    size is (W, H) pixels of ``video.to_analysis_grey``; fps None = source rate.
    """
    return {"size": [int(size[0]), int(size[1])], "history": int(history), "greyscale": True,
            "fps": None if fps is None else float(fps), "image_fps": float(image_fps),
            "resize": "area", "grey": "bt601"}


def save_blob(path: str | os.PathLike, blob: dict) -> None:
    """``torch.save`` a checkpoint dict atomically (temporary file, fsync, rename)."""
    with atomic_file(Path(path)) as tmp:
        torch.save(blob, tmp)


# Checkpoint format -> the --predictor kind that reads it, for a helpful refusal.
AE_FORMAT = "cornermine.predae/1"
FORMAT_KINDS = {AE_FORMAT: "ae", "cornermine.prednet/1": "prednet",
                "cornermine.flowres/1": "flowres"}


def read_checkpoint(path: str | os.PathLike, fmt: str = AE_FORMAT) -> dict:
    """Load a cornermine checkpoint of format ``fmt``; ModelError if unusable or another kind."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"predictor checkpoint {path} does not exist")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated/foreign files
        raise ModelError(f"{path} is not a readable cornermine predictor checkpoint "
                         f"({type(e).__name__})") from e
    got = blob.get("format") if isinstance(blob, dict) else None
    if got != fmt:
        if got in FORMAT_KINDS:
            kind = FORMAT_KINDS[got]
            raise ModelError(f"{path} holds a {kind} model; use --predictor {kind}:{path} "
                             f"(or train with --arch {kind})")
        raise ModelError(f"{path} is not a cornermine predictor checkpoint "
                         f"(expected format {fmt})")
    return blob


def check_preprocess(stored: dict, wanted: dict, path: str | os.PathLike) -> None:
    """ModelError naming the first setting where the scan differs from training."""
    flags = {"size": "--size", "history": "--history", "fps": "--fps",
             "image_fps": "--image-fps", "greyscale": "greyscale", "resize": "resize",
             "grey": "grey conversion"}
    for key, flag in flags.items():
        a, b = stored.get(key), wanted.get(key)
        if a != b:
            show = lambda v: "x".join(map(str, v)) if isinstance(v, list) else str(v)  # noqa: E731
            raise ModelError(f"{path} was trained with {flag} {show(a)} but this run uses "
                             f"{show(b)}; rerun with {flag} {show(a)} or train a new model")
