"""``--segmenter`` specs -> ready segmenters (the names: :mod:`cornermine.segment.registry`):

* ``none``: every pixel is relevant;
* ``espnetv2`` (the default; also any card name of ``models.registry.MODELS``);
* ``torchscript:PATH`` (``torch.jit.save``), ``export:PATH`` or ``torchscript:PATH.pt2``
  (``torch.export.save``), ``onnx:PATH`` (needs ``cornermine[onnx]``).

The network comes ready from :func:`cornermine.models.builder.build_model` (card, weights,
runner and fingerprint in one call), so a missing model fails before any video is decoded;
this module only says what the segmenter asks of it and wraps it in a :class:`NetSegmenter`.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from cornermine.config import VOID_ID, ScanConfig
from cornermine.errors import ModelError, UsageError, first_line
from cornermine.lazy import import_object
from cornermine.models.builder import ModelRequest, Usage, build_model, file_card
from cornermine.models.loading import pick_device
from cornermine.models.registry import MODELS, ModelLocations, get_card, sha256_file
from cornermine.segment.base import (
    INPUT_ROUNDING,
    NoSegmenter,
    Segmenter,
    load_class_map,
)
from cornermine.segment.net import NetSegmenter
from cornermine.segment.registry import (
    SEGMENTERS,
    USER_MODEL_BUILD,
    USER_MODEL_KINDS,
    SegmenterKind,
    segmenter_specs,
)

log = logging.getLogger(__name__)


def build_segmenter(cfg: ScanConfig, *, locations: ModelLocations | None = None,
                    threads: int | None = None, max_batch: int | None = None,
                    features: bool = True, post_process: bool = True) -> Segmenter:
    """Turn ``cfg.segmenter`` into a ready segmenter; weights are resolved and loaded here,
    so a missing model fails before any video is decoded.

    locations: where weights are looked for (models dir, cache dir, downloads on/off); None
        means ``registry.default_locations()`` (the environment).
    threads: torch CPU threads (None keeps torch's default, one per physical core).
    max_batch: frames per forward pass (default 1 on CPU, where larger batches only
        thrash the cache: 16 frames at 1024x512 ran 2.4 fps at 4 vs 3.0-3.5 fps at 1;
        ``cfg.batch`` on CUDA).
    features: a pretrained model also hands over its features for the feature-space
        prediction error (``NetSegmenter.feature_level``); users' models never do.
    post_process: an exported runtime computes the argmax and the relevant-class
        probability inside its graph where that gives the scan's maps (``NetSegmenter.post``);
        False keeps every map coming from the logits (for comparing the two).
    """
    spec = cfg.segmenter
    named = SEGMENTERS.get(spec)
    if named is not None and named.card is None:
        return import_object(named.build)(cfg)
    if threads:
        torch.set_num_threads(threads)
    device = pick_device(cfg.device)
    batch = max_batch or (cfg.batch if device.type == "cuda" else 1)
    kind, _, path = spec.partition(":")
    if path and kind in USER_MODEL_KINDS:
        return import_object(USER_MODEL_BUILD)(cfg, kind, path, device, batch)
    if named is None:
        if spec not in MODELS:
            raise UsageError(f"unknown --segmenter {spec!r}; choose {segmenter_specs()}")
        named = SegmenterKind("", card=spec)  # a card's own name runs as its alias does
    return import_object(named.build)(cfg, named.card, device, batch, locations, features,
                                      post_process)


def build_none(cfg: ScanConfig) -> NoSegmenter:
    """``--segmenter none``: no network."""
    return NoSegmenter()


def build_pretrained(cfg: ScanConfig, card_name: str, device: torch.device, batch: int,
                     locations: ModelLocations | None, features: bool = True,
                     post_process: bool = True) -> NetSegmenter:
    """A pretrained card's network, built for ``cfg``'s sizes, runtime and precision;
    ``post_process``: an exported runtime also compiles it with the argmax and the
    relevant-class probability in its graph, where its output is the analysis size."""
    card = get_card(card_name)
    check_sizes(cfg.seg_size, card.name)
    class_ids = load_class_map(cfg.class_map, len(card.class_map)) if cfg.class_map else card.class_map
    seg = NetSegmenter(None, name=card.name, fingerprint="", class_ids=class_ids,
                       seg_size=cfg.seg_size, scales=cfg.seg_scales, mean=card.mean,
                       std=card.std, device=device, max_batch=batch)
    # The scan's maps straight from the compiled graph where its output is the analysis size.
    single = len(cfg.seg_scales) == 1 and cfg.seg_scales[0] == 1.0
    post = single and tuple(cfg.seg_size) == tuple(cfg.size) and post_process
    relevant = tuple(c in cfg.relevant_ids for c in class_ids) if post else None
    built = build_model(card, ModelRequest(
        device=device, input_sizes=tuple(seg.input_sizes()), runtime=cfg.runtime,
        precision=cfg.precision, output_wh=tuple(cfg.size), weights=cfg.seg_weights,
        features=features, locations=locations, usage=usage(cfg), relevant_outputs=relevant))
    seg.run, seg.align_corners = built.run, built.align_corners
    seg.feature_level = built.feature_level
    if built.post is not None:
        seg.post, seg.post_relevant = built.post, frozenset(cfg.relevant_ids)
    seg.fingerprint = built.fingerprint
    log.info("segmenter %s from %s on %s (%s, %s)", card.name, built.weights, device,
             built.runtime, built.precision)
    return seg


def build_user_model(cfg: ScanConfig, kind: str, path: str, device: torch.device,
                     batch: int) -> NetSegmenter:
    """A user's own network file, probed once: its fixed sizes must fit ``--seg-size`` and
    ``--seg-scales``, and its outputs be Cityscapes' 19 (or 20 with void) or ``--class-map``'s."""
    built = build_model(file_card(kind, path), ModelRequest(device=device, input_sizes=(),
                                                            usage=usage(cfg)))
    p, run = built.weights, built.run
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
    return NetSegmenter(run, name=built.card.name, fingerprint=built.fingerprint,
                        class_ids=class_ids, seg_size=cfg.seg_size, scales=cfg.seg_scales,
                        device=device, max_batch=batch)


def usage(cfg: ScanConfig) -> Usage:
    """What the segmenter does around its network that changes the class maps, for the
    fingerprint: the input size and scales, the class-map file, keyframes (``--seg-every``),
    and whether the logits were resized once from the network's own output resolution
    (tagged only where that differs from the network's upsampling to an input size that is
    the analysis size, so such tables keep matching)."""
    w, h = cfg.seg_size
    # A class-map file that is not there fails in load_class_map, with its own message.
    outputs = (("map@" + sha256_file(cfg.class_map)[:8],)
               if cfg.class_map and Path(cfg.class_map).is_file() else ())
    return Usage(
        inputs=(f"{w}x{h}", "s" + ",".join(f"{s:g}" for s in cfg.seg_scales)),
        outputs=outputs,
        schedule=(f"every{cfg.seg_every}-dis-medium",) if cfg.seg_every > 1 else (),
        tag_native=tuple(cfg.seg_size) != tuple(cfg.size) or len(cfg.seg_scales) > 1)


def check_sizes(seg_size: tuple[int, int], name: str) -> None:
    """UsageError unless both sides of ``seg_size`` are multiples of the input rounding."""
    w, h = seg_size
    if w % INPUT_ROUNDING or h % INPUT_ROUNDING:
        raise UsageError(f"--seg-size {w}x{h}: {name} needs sides that are multiples of {INPUT_ROUNDING}")


# What this module defines or re-exports; masks, colours and the protocol live in segment.base.
__all__ = ["Segmenter", "NoSegmenter", "NetSegmenter", "build_segmenter", "segmenter_specs",
           "load_class_map", "pick_device", "USER_MODEL_KINDS"]
