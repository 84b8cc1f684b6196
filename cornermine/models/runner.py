"""A ready runner for a pretrained segmentation model: the one place that turns a model
card, a runtime and a precision into something that maps normalised RGB to logits (and,
for a card that can, one level of the network's features from the same call).

Weights are found (or fetched) and verified by :mod:`cornermine.models.registry`, loaded
strictly, their batch norms folded into the convolutions (exact up to float rounding,
<= 2e-5 on the logits), and the model wrapped for the chosen runtime
(:mod:`cornermine.models.runtimes`); exported runtimes compile every input size now, so a
broken runtime fails before any video is decoded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from cornermine.models import loading, runtimes
from cornermine.models.registry import (
    ModelCard,
    ModelLocations,
    resolve_weights,
    sha256_file,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReadyRunner:
    """run: (n, 3, h, w) float32 normalised RGB -> (n, C, h', w') float32 logits, or with
    ``feature_level`` the pair (logits, (n, C_f, h_f, w_f) float32 features of that level);
    weights: the file loaded and its sha256; runtime and precision as they run (a CPU
    without native bf16 runs fp32 under an exported runtime)."""

    run: object
    weights: Path
    sha256: str
    runtime: str
    precision: str
    native: bool = False  # logits at the network's own output resolution (see ModelCard)
    align_corners: bool = False  # how to upsample them as the network would
    feature_level: str | None = None  # the features run hands over beside the logits


def pretrained_runner(card: ModelCard, *, runtime: str, precision: str | None,
                      device: torch.device, locations: ModelLocations,
                      input_sizes: Sequence[tuple[int, int]], analysis_wh: tuple[int, int],
                      explicit_weights: str | None = None, features: bool = True) -> ReadyRunner:
    """The runner of ``card`` for ``runtime`` (``auto`` resolves by device) and ``precision``
    (None: the runtime's default), compiled for every (w, h) of ``input_sizes``; its logits
    are brought to ``analysis_wh`` = (w, h) by the caller. With ``features`` and a card that
    has a ``feature_output``, it also returns the card's ``feature_level`` (an exported model
    with two outputs, cached under its own name)."""
    weights = resolve_weights(card, explicit=explicit_weights, models_dir=locations.models_dir,
                              cache_dir=locations.cache_dir, allow_download=locations.allow_download,
                              packaged_dir=locations.packaged_dir)
    sha = sha256_file(weights)
    if explicit_weights and sha != card.sha256:
        log.warning("--seg-weights %s is not the published %s (sha256 %s)", weights, card.name, sha[:12])
    model = loading.fuse_conv_bn(loading.load_strict(card.build(), weights))
    # One resize of the logits, never up and then down. Where the network's full output is
    # the analysis size (512x256 for the 512x256 default) it resizes them itself, in its own
    # graph. Where it is larger but its own output resolution (half the sides) is smaller
    # (768x384), that output is upsampled once, as the network would, outside: labels 99.74 %
    # identical to up-then-down on 34 frames of the shipped clips. Where that half-size
    # output equals the analysis size (1024x512), up-and-antialiased-down smooths the logits
    # and taking them unresized kept only 99.34 % of the labels, under the 99.5 % asked of a
    # change of maps, so that path stays there.
    def native_fits(w: int, h: int) -> bool:
        stride = card.native_output.output_stride
        larger = w > analysis_wh[0] or h > analysis_wh[1]  # the full output would shrink
        return larger and w // stride < analysis_wh[0] and h // stride < analysis_wh[1]

    native = card.native_output is not None and all(native_fits(w, h) for w, h in input_sizes)
    level = card.feature_level if features and card.feature_output is not None else None
    if level is not None:
        model = card.feature_output(model, level, native)
    elif native:
        model = card.native_output(model)
    extra = dict(native=native, align_corners=card.native_align_corners if native else False,
                 feature_level=level)
    runtime, precision = runtimes.resolve(runtime, precision, device)
    if runtime == "torch":
        run = loading.module_runner(model, device, precision == "fp16", channels_last=True,
                                    dtype=torch.bfloat16 if precision == "bf16" else None,
                                    all_outputs=level is not None)
        return ReadyRunner(run, Path(weights), sha, runtime, precision, **extra)
    # A two-output model is another file: a logits-only cache is never read as one.
    key = (f"{card.name}-{sha[:16]}" + ("-native" if native else "")
           + (f"-feat-{level}" if level is not None else ""))
    run = runtimes.ExportedRunner(model, key, runtime, precision,
                                  locations.cache_dir, device, torch.get_num_threads())
    for size in input_sizes:  # export/compile now: a broken runtime fails before any video
        run.runner(size)
    if run.effective_precision != precision:
        log.warning("--precision %s: this CPU has no native %s, so %s runs %s", precision,
                    precision, runtime, run.effective_precision)
        precision = run.effective_precision
    return ReadyRunner(run, Path(weights), sha, runtime, precision, **extra)
