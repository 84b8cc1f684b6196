"""Segmenters: RGB frames -> per-pixel Cityscapes trainIds (0..18, 255 = void).

A segmenter is anything with ``name``, ``fingerprint`` and ``segment``; see
:class:`Segmenter`. :func:`build_segmenter` turns a ``--segmenter`` spec into one:

* ``none``: every pixel is relevant;
* ``espnetv2`` (the default; also any card name of ``models.registry.MODELS``);
* ``torchscript:PATH`` (``torch.jit.save``), ``export:PATH`` or ``torchscript:PATH.pt2``
  (``torch.export.save``), ``onnx:PATH`` (needs ``cornermine[onnx]``).

How a chunk is segmented (:class:`NetSegmenter`): each frame is resized to the network
size with ``cv2.INTER_LINEAR`` on uint8 RGB, scaled to [0, 1] and normalised with the
model's mean/std. For each scale of ``--seg-scales`` the network input is
``seg_size * scale`` (rounded to multiples of 16). The logits are brought to the analysis
size by an antialiased bilinear resize (for a shrink this averages logits over each
analysis pixel's footprint, i.e. "score averaging", not nearest-neighbour on labels); with
several scales the per-scale softmax probabilities at the analysis size are summed. Then
the argmax over the model's outputs is taken and the class map turns output indices into
trainIds (ESPNetv2's index 19, background, becomes 255).

Class-map file (``--class-map FILE``): a JSON list with one entry per model output
channel, in channel order. Each entry is a Cityscapes trainId 0..18, a Cityscapes class
name such as ``"car"``, or ``255``/``null``/``"void"`` for outputs that are not
Cityscapes classes. Example for a 4-output model: ``["road", "car", null, 11]``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol, Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from .config import CITYSCAPES_CLASSES, VOID_ID, ScanConfig
from .errors import ModelError, UsageError, first_line
from .models import loading, runtimes
from .models.loading import pick_device
from .relevance import labels_and_relevant_probability

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# Scaled network inputs (--seg-scales) are rounded to multiples of this many pixels, and a
# pretrained model's --seg-size must be one (ESPNetv2's output stride; see models/espnetv2.py).
INPUT_ROUNDING = 16

# Cityscapes display colours (RGB) by trainId; void is black.
PALETTE = np.zeros((256, 3), dtype=np.uint8)
PALETTE[:19] = [
    (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153),
    (153, 153, 153), (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152),
    (70, 130, 180), (220, 20, 60), (255, 0, 0), (0, 0, 142), (0, 0, 70), (0, 60, 100),
    (0, 80, 100), (0, 0, 230), (119, 11, 32),
]


class Segmenter(Protocol):
    """``name`` and ``fingerprint`` are recorded in every score table."""

    name: str
    fingerprint: str

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray | None:
        """Class maps for a chunk of frames.

        frames_rgb: (N, H, W, 3) uint8 RGB at source resolution.
        out_hw: (height, width) of the analysis grid.
        Returns (N, out_h, out_w) uint8 trainIds (255 = void), or None when
        every pixel counts as relevant.
        """
        ...


class NoSegmenter:
    """``--segmenter none``: every pixel counts as relevant."""

    name = "none"
    fingerprint = "none"

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> None:
        return None


def relevant_mask(class_map: np.ndarray | None, relevant_ids: tuple[int, ...],
                  shape: tuple[int, ...]) -> np.ndarray:
    """(N, H, W) bool: True where the class is relevant (all True without a map)."""
    if class_map is None:
        return np.ones(shape, dtype=bool)
    lut = np.zeros(256, dtype=bool)
    lut[list(relevant_ids)] = True
    return lut[class_map]


def segment_with_probability(segmenter: Segmenter, frames_rgb: np.ndarray,
                             out_hw: tuple[int, int], relevant_ids: tuple[int, ...]
                             ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(class maps, (N, h, w) float32 probability of a relevant class) for any segmenter.

    Network segmenters give the softmax mass (:meth:`NetSegmenter.segment_soft`); a segmenter
    that gives labels only (a user object with just ``segment``) falls back to the hard mask
    as 0/1; ``none`` gives (None, None): every pixel is relevant with probability 1.
    """
    soft = getattr(segmenter, "segment_soft", None)
    if soft is not None:
        return soft(frames_rgb, out_hw, relevant_ids)
    labels = segmenter.segment(frames_rgb, out_hw)
    if labels is None:
        return None, None
    return labels, relevant_mask(labels, relevant_ids, labels.shape).astype(np.float32)


def colorize(labels: np.ndarray) -> np.ndarray:
    """(..., H, W) uint8 trainIds -> (..., H, W, 3) uint8 RGB Cityscapes colours."""
    return PALETTE[labels]


def overlay(frame_rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """(H, W, 3) uint8 RGB blended with the colours of (h, w) trainIds (nearest-resized to H, W)."""
    h, w = frame_rgb.shape[:2]
    if labels.shape != (h, w):
        labels = cv2.resize(labels, (w, h), interpolation=cv2.INTER_NEAREST)
    mixed = (1 - alpha) * frame_rgb.astype(np.float32) + alpha * colorize(labels).astype(np.float32)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def preprocess(frames_rgb: np.ndarray, size_wh: tuple[int, int], mean: Sequence[float],
               std: Sequence[float], device: torch.device | str = "cpu") -> torch.Tensor:
    """(N, H, W, 3) uint8 RGB -> (N, 3, h, w) float32 network input at ``size_wh`` = (w, h).

    cv2.INTER_LINEAR resize, then /255, minus mean, over std, all in float32.
    """
    w, h = size_wh
    resized = [f if f.shape[:2] == (h, w) else cv2.resize(f, (w, h), interpolation=cv2.INTER_LINEAR)
               for f in frames_rgb]
    x = torch.from_numpy(np.stack(resized)).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    m = torch.tensor(mean, dtype=torch.float32, device=x.device).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=torch.float32, device=x.device).view(1, 3, 1, 1)
    return x.sub_(m).div_(s).contiguous()


def load_class_map(path: str | Path, num_outputs: int | None = None) -> tuple[int, ...]:
    """Read a ``--class-map`` JSON file (see the module docstring) -> trainId per output."""
    try:
        entries = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"--class-map {path}: cannot read a JSON list ({e})") from None
    if not isinstance(entries, list) or not entries:
        raise UsageError(f"--class-map {path}: expected a non-empty JSON list, one entry per output")
    ids = []
    for i, v in enumerate(entries):
        if v is None or v == "void" or v == VOID_ID:
            ids.append(VOID_ID)
        elif isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(CITYSCAPES_CLASSES):
            ids.append(v)
        elif isinstance(v, str) and v.strip().lower().replace("_", " ") in CITYSCAPES_CLASSES:
            ids.append(CITYSCAPES_CLASSES.index(v.strip().lower().replace("_", " ")))
        else:
            raise UsageError(f"--class-map {path}: entry {i} = {v!r} is not a trainId 0..18, "
                             "a Cityscapes class name, 255 or null")
    if num_outputs is not None and len(ids) != num_outputs:
        raise UsageError(f"--class-map {path} has {len(ids)} entries but the model has {num_outputs} outputs")
    return tuple(ids)


class NetSegmenter:
    """Any network that maps normalised RGB to per-class logits, run in micro-batches.

    run: (n, 3, h, w) float32 on ``device`` -> (n, C, h', w') float32 logits.
    class_ids: trainId (or 255) for each of the C outputs.
    seg_size: (w, h) network input at scale 1; scales: multi-scale factors.
    """

    def __init__(self, run: Callable[[torch.Tensor], torch.Tensor], *, name: str, fingerprint: str,
                 class_ids: Sequence[int], seg_size: tuple[int, int], scales: Sequence[float] = (1.0,),
                 mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD,
                 device: torch.device | str = "cpu", max_batch: int = 4) -> None:
        self.run = run
        self.name = name
        self.fingerprint = fingerprint
        self.seg_size = tuple(seg_size)
        self.scales = tuple(scales)
        self.mean, self.std = tuple(mean), tuple(std)
        self.device = torch.device(device)
        self.max_batch = max(1, int(max_batch))
        self.lut = np.asarray(class_ids, dtype=np.uint8)  # output index -> trainId / 255
        self.num_outputs = len(class_ids)

    def input_sizes(self) -> list[tuple[int, int]]:
        """Network input (w, h) per scale; scaled sizes are rounded to multiples of 16."""
        w, h = self.seg_size
        out = []
        for s in self.scales:
            if s == 1.0:
                out.append((w, h))
            else:
                out.append((max(INPUT_ROUNDING, round(w * s / INPUT_ROUNDING) * INPUT_ROUNDING),
                            max(INPUT_ROUNDING, round(h * s / INPUT_ROUNDING) * INPUT_ROUNDING)))
        return out

    @torch.inference_mode()
    def scores(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> torch.Tensor:
        """(n, C, out_h, out_w) float32 scores: logits for one scale, summed softmax for several."""
        total = None
        for size in self.input_sizes():
            x = preprocess(frames_rgb, size, self.mean, self.std, self.device)
            y = self.run(x)
            if y.ndim != 4 or y.shape[1] != self.num_outputs:
                raise ModelError(f"{self.name} returned shape {tuple(y.shape)}, expected "
                                 f"(N, {self.num_outputs}, H, W)")
            if tuple(y.shape[-2:]) != tuple(out_hw):
                y = F.interpolate(y, size=out_hw, mode="bilinear", align_corners=False,
                                  antialias=y.shape[-2] > out_hw[0] or y.shape[-1] > out_hw[1])
            if len(self.scales) > 1:
                y = torch.softmax(y, dim=1)
            total = y if total is None else total + y
        return total

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
        """(N, H, W, 3) uint8 RGB -> (N, out_h, out_w) uint8 trainIds, 255 = void."""
        return self.segment_soft(frames_rgb, out_hw, None)[0]

    def segment_soft(self, frames_rgb: np.ndarray, out_hw: tuple[int, int],
                     relevant_ids: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(trainIds as :meth:`segment`, (N, out_h, out_w) float32 probability that the pixel
        is of one of ``relevant_ids``, from the same scores; None when relevant_ids is None).

        The probability is the softmax over all outputs of the logits at the analysis size
        (for several scales: the mean of their softmax maps), summed over the relevant outputs.
        """
        n = len(frames_rgb)
        out = np.empty((n, *out_hw), dtype=np.uint8)
        prob = None if relevant_ids is None else np.empty((n, *out_hw), dtype=np.float32)
        rel = np.isin(self.lut, list(relevant_ids or ()))
        for i in range(0, n, self.max_batch):
            scores = self.scores(frames_rgb[i:i + self.max_batch], out_hw)
            if scores.device.type != "cpu" and prob is None:  # the device's argmax is fast
                idx, soft = scores.argmax(dim=1).cpu().numpy(), None
            else:
                idx, soft = labels_and_relevant_probability(
                    scores.float().cpu().numpy(), None if prob is None else rel,
                    logits=len(self.scales) == 1, n_summed=len(self.scales))
            out[i:i + len(idx)] = self.lut[idx]
            if prob is not None:
                prob[i:i + len(idx)] = soft
        return out, prob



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
    from .models import registry

    names = [*registry.ALIASES, *(["none"] if with_none else [])]
    return " | ".join(names + [f"{k}:{u.placeholder}" for k, u in USER_MODEL_KINDS.items()])


def build_segmenter(cfg: ScanConfig, *, locations=None, threads: int | None = None,
                    max_batch: int | None = None) -> Segmenter:
    """Turn ``cfg.segmenter`` into a ready segmenter; weights are resolved and loaded here,
    so a missing model fails before any video is decoded.

    locations: a :class:`cornermine.models.registry.ModelLocations` (models dir, cache dir,
    downloads on/off); None means ``registry.default_locations()`` (the environment).
    threads: torch CPU threads (None keeps torch's default, one per physical core).
    max_batch: frames per forward pass (default 1 on CPU, where larger batches only
        thrash the cache: 16 frames at 1024x512 ran 2.4 fps at 4 vs 3.0-3.5 fps at 1;
        ``cfg.batch`` on CUDA).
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
    from .models import registry

    if spec not in registry.ALIASES and spec not in registry.MODELS:
        raise UsageError(f"unknown --segmenter {spec!r}; choose {segmenter_specs()}")
    return _build_pretrained(cfg, registry.get_card(spec), device, batch,
                             locations or registry.default_locations())


def _build_pretrained(cfg: ScanConfig, card, device: torch.device, batch: int,
                      locations) -> NetSegmenter:
    from .models import registry

    _check_sizes(cfg.seg_size, card.name)
    weights = registry.resolve_weights(
        card, explicit=cfg.seg_weights, models_dir=locations.models_dir,
        cache_dir=locations.cache_dir, allow_download=locations.allow_download,
        packaged_dir=locations.packaged_dir,
    )
    sha = registry.sha256_file(weights)
    if cfg.seg_weights and sha != card.sha256:
        log.warning("--seg-weights %s is not the published %s (sha256 %s)", weights, card.name, sha[:12])
    # BN folding and NHWC layout are exact up to float rounding (<= 2e-5 on the logits).
    model = loading.fuse_conv_bn(loading.load_strict(card.build(), weights))
    class_ids = card.class_map
    if cfg.class_map:
        class_ids = load_class_map(cfg.class_map, len(card.class_map))
    runtime, precision = runtimes.resolve(cfg.runtime, cfg.precision, device)
    if runtime == "torch":
        run = loading.module_runner(model, device, precision == "fp16", channels_last=True,
                                    dtype=torch.bfloat16 if precision == "bf16" else None)
    else:
        run = runtimes.ExportedRunner(model, f"{card.name}-{sha[:16]}", runtime, precision,
                                      locations.cache_dir, device, torch.get_num_threads())
    seg = NetSegmenter(run, name=card.name, fingerprint="", class_ids=class_ids,
                       seg_size=cfg.seg_size, scales=cfg.seg_scales, mean=card.mean,
                       std=card.std, device=device, max_batch=batch)
    if runtime != "torch":  # export/compile now: a broken runtime fails before any video
        for size in seg.input_sizes():
            run.runner(size)
        if run.effective_precision != precision:
            log.warning("--precision %s: this CPU has no native %s, so %s runs %s", precision,
                        precision, runtime, run.effective_precision)
            precision = run.effective_precision
    seg.fingerprint = _fingerprint(f"{card.name}@{sha[:16]}", cfg, runtime, precision)
    log.info("segmenter %s from %s on %s (%s, %s)", card.name, weights, device, runtime, precision)
    return seg


def _build_user_model(cfg: ScanConfig, kind: str, path: str, device: torch.device,
                      batch: int) -> NetSegmenter:
    from .models import registry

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


def _fingerprint(model: str, cfg: ScanConfig, runtime: str, precision: str) -> str:
    """Everything that changes the class maps: weights, input size, scales, class map,
    runtime and precision (eager torch keeps its earlier bare ``fp32``/``fp16`` tag, so
    tables scanned before runtimes existed still match), and keyframes (``--seg-every``)."""
    w, h = cfg.seg_size
    parts = [model, f"{w}x{h}", "s" + ",".join(f"{s:g}" for s in cfg.seg_scales)]
    if cfg.class_map:
        from .models.registry import sha256_file

        parts.append("map@" + sha256_file(cfg.class_map)[:8])
    parts.append(precision if runtime == "torch" else f"{runtime}-{precision}")
    if cfg.seg_every > 1:
        parts.append(f"every{cfg.seg_every}-dis-medium")
    return ":".join(parts)


__all__ = ["Segmenter", "NoSegmenter", "NetSegmenter", "build_segmenter", "relevant_mask",
           "segment_with_probability",
           "colorize", "overlay", "preprocess", "load_class_map", "pick_device", "PALETTE"]
