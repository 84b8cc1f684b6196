"""How ``cornermine train`` trains: :class:`TrainConfig`, checked where it is built, and the
recipe of each learned predictor kind. Imports no torch: ``cornermine train --help`` reads the
defaults here."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from cornermine.config import ScanConfig
from cornermine.errors import UsageError
from cornermine.lazy import import_object
from cornermine.predict.registry import PREDICTORS, learned_kinds

SCHEDULES = ("paper", "fast")
ARCHS = learned_kinds()  # from the predictor registry (cornermine.predict.registry.PREDICTORS)
DEFAULT_BATCH = {"paper": 3, "fast": 4}
PREDNET_BATCH = 4  # Lotter et al.
FAST_LR = 2e-4  # Adam, generator and discriminator (betas 0.5, 0.999)


@dataclass(frozen=True)
class TrainConfig:
    """How to train. ``size`` is (W, H) pixels; ``fps`` None keeps the source rate.

    ``preset`` "auto" is "paper" where ``device`` resolves to CUDA and "small" on a CPU,
    where the paper sizes take hours per epoch (docs/models.md has the figures).
    batch None takes the schedule's default (paper 3, fast 4); lr None the fast
    schedule's Adam rate FAST_LR (the paper schedule fixes its own). ``arch`` "prednet"
    trains PredNet instead (batch 4, Adam 1e-3, see ``train_prednet``), with
    ``upper_weight`` the loss weight of the layers above 0 (0 = Lotter's L_0,
    0.1 = L_all); residual, schedule and lambda_adv are the AE's. ``max_steps``
    caps the optimiser steps per epoch (None = a full pass), for tests and
    benchmarks. ``shuffle_buffer`` is in samples; each holds n + 1 frames.
    """

    # what the frames look like: the scan's defaults, so a default model fits a default scan
    size: tuple[int, int] = ScanConfig.size
    history: int = ScanConfig.history
    fps: float | None = ScanConfig.fps
    image_fps: float = ScanConfig.image_fps
    preset: str = "auto"
    residual: bool = True
    schedule: str = "fast"
    epochs: int = 5
    batch: int | None = None
    lr: float | None = None
    lambda_adv: float = 0.25
    val_fraction: float = 0.1
    shuffle_buffer: int = 64
    chunk: int = 8
    seed: int = 0
    device: str = "auto"
    max_steps: int | None = None
    arch: str = "ae"
    upper_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.preset == "auto":  # stored resolved, so a checkpoint names what it trained
            object.__setattr__(self, "preset", auto_preset(self.device))
        recipe_class(self.arch).check_config(self)
        if self.history < 1:
            raise UsageError(f"the predictor needs --history >= 1, got {self.history}")
        if not (0.0 <= self.upper_weight <= 1.0):
            raise UsageError(f"--upper-weight must lie in [0, 1], got {self.upper_weight}")
        if self.schedule not in SCHEDULES:
            raise UsageError(f"unknown --schedule {self.schedule!r}; choose {', '.join(SCHEDULES)}")
        if self.epochs < 1:
            raise UsageError(f"--epochs must be >= 1, got {self.epochs}")
        if self.batch is not None and self.batch < 1:
            raise UsageError(f"--batch-size must be >= 1, got {self.batch}")
        if self.lr is not None and (self.schedule == "paper" or not (0 < self.lr < 1)):
            raise UsageError("--lr applies to --schedule fast only and must lie in (0, 1)")
        if not (0.0 <= self.val_fraction < 1.0):
            raise UsageError(f"--val-fraction must lie in [0, 1), got {self.val_fraction}")
        if self.shuffle_buffer < 1 or self.chunk < 1:
            raise UsageError("--shuffle-buffer and the decode chunk must be >= 1")

    @property
    def batch_size(self) -> int:
        return self.batch or recipe_class(self.arch).default_batch(self)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["size"] = list(self.size)
        return d


def auto_preset(device: str) -> str:
    """The model size ``--preset auto`` trains on ``device``: paper on CUDA, small on a CPU."""
    from cornermine.predict import predae  # torch: only when a config is made

    return "paper" if predae.pick_device(device).type == "cuda" else "small"


def recipe_class(arch: str) -> type:
    """The training recipe of predictor kind ``arch`` (its registry entry names it)."""
    if arch not in ARCHS:
        raise UsageError(f"unknown --arch {arch!r}; choose {', '.join(ARCHS)}")
    return import_object(PREDICTORS[arch].recipe)
