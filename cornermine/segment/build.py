"""``--segmenter`` specs -> ready segmenters:

* ``none``: every pixel is relevant;
* ``espnetv2`` (the default; also any card name of ``models.registry.MODELS``);
* ``torchscript:PATH`` (``torch.jit.save``), ``export:PATH`` or ``torchscript:PATH.pt2``
  (``torch.export.save``), ``onnx:PATH`` (needs ``cornermine[onnx]``).

Weights are resolved and loaded here, so a missing model fails before any video is decoded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from cornermine.config import VOID_ID, ScanConfig
from cornermine.errors import ModelError, UsageError, first_line
from cornermine.models import loading
from cornermine.models.loading import pick_device
from cornermine.models.runner import pretrained_runner
from cornermine.segment.base import (
    INPUT_ROUNDING,
    NoSegmenter,
    Segmenter,
    load_class_map,
)
from cornermine.segment.net import NetSegmenter

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UserModelKind:
    """A ``--segmenter KIND:PATH`` for a user's own network: its file placeholder, a help
    line and the loader (path, device) -> callable on (B, 3, H, W) float tensors."""

    placeholder: str
    help: str
    load: Callable[[Path, torch.device], Callable]


USER_MODEL_KINDS: dict[str, UserModelKind] = {
    "torchscript": UserModelKind("PATH", "torch.jit.save (a .pt2 file is read as torch.export)",
                                 loading.load_torchscript),
    "export": UserModelKind("PATH.pt2", "torch.export.save", loading.load_exported),
    "onnx": UserModelKind("PATH", "ONNX, run by ONNX Runtime (cornermine[onnx])", loading.OnnxRunner),
}


def segmenter_specs(with_none: bool = True) -> str:
    """The ``--segmenter`` choices as help and errors spell them."""
    from cornermine.models import registry

    names = [*registry.ALIASES, *(["none"] if with_none else [])]
    return " | ".join(names + [f"{k}:{u.placeholder}" for k, u in USER_MODEL_KINDS.items()])


def build_segmenter(cfg: ScanConfig, *, locations=None, threads: int | None = None,
                    max_batch: int | None = None, features: bool = True) -> Segmenter:
    """Turn ``cfg.segmenter`` into a ready segmenter; weights are resolved and loaded here,
    so a missing model fails before any video is decoded.

    locations: a :class:`cornermine.models.registry.ModelLocations` (models dir, cache dir,
    downloads on/off); None means ``registry.default_locations()`` (the environment).
    threads: torch CPU threads (None keeps torch's default, one per physical core).
    max_batch: frames per forward pass (default 1 on CPU, where larger batches only
        thrash the cache: 16 frames at 1024x512 ran 2.4 fps at 4 vs 3.0-3.5 fps at 1;
        ``cfg.batch`` on CUDA).
    features: a pretrained model also hands over its features for the feature-space
        prediction error (``NetSegmenter.feature_level``); users' models never do.
    """
    spec = cfg.segmenter
    if spec == "none":
        return NoSegmenter()
    if threads:
        torch.set_num_threads(threads)
    device = pick_device(cfg.device)
    batch = max_batch or (cfg.batch if device.type == "cuda" else 1)
    kind, _, path = spec.partition(":")
    if path and kind in USER_MODEL_KINDS:
        return _build_user_model(cfg, kind, path, device, batch)
    from cornermine.models import registry

    if spec not in registry.ALIASES and spec not in registry.MODELS:
        raise UsageError(f"unknown --segmenter {spec!r}; choose {segmenter_specs()}")
    return _build_pretrained(cfg, registry.get_card(spec), device, batch,
                             locations or registry.default_locations(), features)


def _build_pretrained(cfg: ScanConfig, card, device: torch.device, batch: int,
                      locations, features: bool = True) -> NetSegmenter:
    _check_sizes(cfg.seg_size, card.name)
    class_ids = load_class_map(cfg.class_map, len(card.class_map)) if cfg.class_map else card.class_map
    seg = NetSegmenter(None, name=card.name, fingerprint="", class_ids=class_ids,
                       seg_size=cfg.seg_size, scales=cfg.seg_scales, mean=card.mean,
                       std=card.std, device=device, max_batch=batch)
    ready = pretrained_runner(card, runtime=cfg.runtime, precision=cfg.precision, device=device,
                              locations=locations, input_sizes=seg.input_sizes(),
                              analysis_wh=cfg.size,
                              explicit_weights=cfg.seg_weights, features=features)
    seg.run, seg.align_corners = ready.run, ready.align_corners
    seg.feature_level = ready.feature_level
    seg.fingerprint = _fingerprint(f"{card.name}@{ready.sha256[:16]}", cfg, ready.runtime,
                                   ready.precision, native=ready.native)
    log.info("segmenter %s from %s on %s (%s, %s)", card.name, ready.weights, device,
             ready.runtime, ready.precision)
    return seg


def _build_user_model(cfg: ScanConfig, kind: str, path: str, device: torch.device,
                      batch: int) -> NetSegmenter:
    from cornermine.models import registry

    p = Path(path).expanduser()
    if not p.is_file():
        raise ModelError(f"--segmenter {kind}:{path}: no such file")
    # a .pt2 is a torch.export archive whatever kind it was given as
    run = USER_MODEL_KINDS["export" if p.suffix == ".pt2" and kind != "onnx" else kind].load(p, device)
    n_static, h_static, w_static = run.static_shape
    w, h = cfg.seg_size
    if (h_static and h_static != h) or (w_static and w_static != w):
        raise UsageError(f"{p} takes fixed {w_static}x{h_static} inputs; pass --seg-size {w_static}x{h_static}")
    if len(cfg.seg_scales) > 1 and (h_static or w_static):
        raise UsageError(f"{p} takes fixed input sizes, so --seg-scales must be 1")
    if n_static:
        batch = n_static
    with torch.inference_mode():  # a probe run: the number of outputs and a working model
        try:
            probe = run(torch.zeros(n_static or 1, 3, h, w, device=device))
        except Exception as e:
            raise ModelError(f"{p} fails on a 1x3x{h}x{w} input: {first_line(e)}") from e
    if probe.ndim != 4:
        raise ModelError(f"{p} returns shape {tuple(probe.shape)}; expected (N, C, H, W) logits")
    c = probe.shape[1]
    if cfg.class_map:
        class_ids = load_class_map(cfg.class_map, c)
    elif c in (19, 20):
        class_ids = tuple(range(19)) + ((VOID_ID,) if c == 20 else ())
    else:
        raise UsageError(f"{p} has {c} outputs, not Cityscapes' 19 (or 20 with void); pass --class-map FILE")
    sha = registry.sha256_file(p)
    fp = _fingerprint(f"{kind}@{sha[:16]}", cfg, "torch", "fp32")
    return NetSegmenter(run, name=f"{kind}:{p.name}", fingerprint=fp, class_ids=class_ids,
                        seg_size=cfg.seg_size, scales=cfg.seg_scales, device=device, max_batch=batch)


def _check_sizes(seg_size: tuple[int, int], name: str) -> None:
    w, h = seg_size
    if w % INPUT_ROUNDING or h % INPUT_ROUNDING:
        raise UsageError(f"--seg-size {w}x{h}: {name} needs sides that are multiples of {INPUT_ROUNDING}")


def _fingerprint(model: str, cfg: ScanConfig, runtime: str, precision: str,
                 native: bool = False) -> str:
    """Everything that changes the class maps: weights, input size, scales, class map,
    runtime and precision (eager torch keeps its earlier bare ``fp32``/``fp16`` tag, so
    tables scanned before runtimes existed still match), keyframes (``--seg-every``), and
    whether the logits were resized once from the network's own output resolution
    (``native``: tagged only where that differs from the network's upsampling to an input
    size that is the analysis size, so such tables keep matching)."""
    w, h = cfg.seg_size
    parts = [model, f"{w}x{h}", "s" + ",".join(f"{s:g}" for s in cfg.seg_scales)]
    if native and (tuple(cfg.seg_size) != tuple(cfg.size) or len(cfg.seg_scales) > 1):
        parts.append("native")
    if cfg.class_map:
        from cornermine.models.registry import sha256_file

        parts.append("map@" + sha256_file(cfg.class_map)[:8])
    parts.append(precision if runtime == "torch" else f"{runtime}-{precision}")
    if cfg.seg_every > 1:
        parts.append(f"every{cfg.seg_every}-dis-medium")
    return ":".join(parts)


# What this module defines or re-exports; masks, colours and the protocol live in segment.base.
__all__ = ["Segmenter", "NoSegmenter", "NetSegmenter", "build_segmenter", "segmenter_specs",
           "load_class_map", "pick_device"]
