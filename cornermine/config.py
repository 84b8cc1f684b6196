"""Scan configuration: what a scan computes (:class:`ScanConfig`) and how it runs
(:class:`ScanOptions`), frozen dataclasses validated on construction.

A flag, its field, its settings key and its Parquet metadata key share one name
(:mod:`cornermine.settings` builds its keys from these fields). ``config_hash``
covers only the fields that change the scores, so that e.g. ``--batch`` or
``--device`` can differ between runs whose tables are still combined; a config
carries its own hash (:attr:`ScanConfig.config_hash`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import posixpath
import re
from dataclasses import dataclass, field
from typing import Any

from cornermine.errors import UsageError

# Cityscapes trainIds (0-based). The paper's Table I numbers them from 1.
CITYSCAPES_CLASSES: tuple[str, ...] = (
    "road", "sidewalk", "building", "wall", "fence", "pole", "traffic light",
    "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car",
    "truck", "bus", "train", "motorcycle", "bicycle",
)
RELEVANT_DEFAULT: tuple[str, ...] = CITYSCAPES_CLASSES[11:19]
VOID_ID = 255

# Fields that do not change any stored score; everything else goes into the hash.
# ``smooth`` only changes the corpus column eps_smooth, which is recomputed from
# stored eps' without a model, so changing it must not force a rescan.
# ``runtime`` and ``precision`` are resolved per machine (``auto``); the segmenter
# fingerprint in ``model_fingerprints`` records the runtime and precision that really ran.
# ``ignore_mask`` is a path: the file's content hash goes into ``model_fingerprints`` instead,
# so a moved mask file changes nothing and an edited one changes the hash.
NON_SCORING_FIELDS = frozenset({"batch", "device", "seg_weights", "smooth", "runtime", "precision",
                                "ignore_mask"})
RUNTIME_NAMES = ("auto", "torch", "openvino", "onnxruntime")
PRECISION_NAMES = ("fp32", "bf16", "fp16")
# Where a scan's tasks run: the keys of cornermine.scanning.executors.EXECUTORS (a test keeps
# the two equal; the executors import Ray and tqdm, which settings must not).
EXECUTOR_NAMES = ("local", "ray")
# How a scan knows a file unchanged (``scan --verify``, cornermine.video.identity): quick trusts
# unchanged stats and otherwise hashes head and tail; full hashes every byte of every file on every run.
VERIFY_MODES = ("quick", "full")
FLUSH_FRAMES = 512  # frames per committed part of a video: the resume granularity
# ``--detector``: the names of cornermine.detect.registry.DETECTORS (a test keeps the two equal;
# the config must not import the detector room); DEFAULT_DETECTOR for a new OUT.
DETECTOR_NAMES = ("yolox-nano", "none")
DEFAULT_DETECTOR = "yolox-nano"
DETECT_SIZES = (320, 416)


def parse_size(text: str) -> tuple[int, int]:
    """``"512x256"`` -> ``(512, 256)`` as (width, height) in pixels."""
    parts = text.lower().replace(" ", "").split("x")
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise UsageError(f"size must look like WIDTHxHEIGHT, e.g. 512x256, got {text!r}")
    w, h = int(parts[0]), int(parts[1])
    if w < 8 or h < 8 or w > 8192 or h > 8192:
        raise UsageError(f"size {text!r} is out of range: each side must be 8..8192 pixels")
    return w, h


def parse_relevant(text: str) -> tuple[str, ...]:
    """Comma-separated Cityscapes class names -> a tuple in trainId order."""
    names = [n.strip().lower().replace("_", " ") for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CITYSCAPES_CLASSES]
    if unknown:
        raise UsageError(
            f"unknown class name(s) {', '.join(unknown)} in --relevant; "
            f"known: {', '.join(CITYSCAPES_CLASSES)}"
        )
    if not names:
        raise UsageError("--relevant needs at least one class name")
    return tuple(c for c in CITYSCAPES_CLASSES if c in names)


def parse_scales(text: str) -> tuple[float, ...]:
    """``"0.75,1,1.25"`` -> ``(0.75, 1.0, 1.25)``."""
    try:
        scales = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise UsageError(f"--seg-scales must be comma-separated numbers, got {text!r}") from None
    if not scales or any(not (0.1 <= s <= 4.0) for s in scales):
        raise UsageError(f"--seg-scales values must lie in [0.1, 4], got {text!r}")
    return scales


@dataclass(frozen=True)
class ScanConfig:
    """Everything that decides how videos are decoded and scored.

    Sizes are (width, height) in pixels; ``fps`` and ``image_fps`` in frames/s;
    ``smooth`` in seconds of eps_smooth (0: off; None: the corpus' setting, for a new OUT
    :data:`cornermine.corpus.modes.DEFAULT_SMOOTH`), as ``normalize --smooth`` takes it.
    """

    size: tuple[int, int] = (512, 256)
    fps: float | None = None
    image_fps: float = 10.0
    batch: int = 16
    history: int = 8
    predictor: str = "flow"
    segmenter: str = "espnetv2"
    relevant: tuple[str, ...] = RELEVANT_DEFAULT
    blur: int = 10
    patch: int = 32
    smooth: float | None = None
    # Half the network's training size: 4x cheaper than 1024x512 at a mean AUC within 0.01
    # (docs/benchmarks.md, Speed); --seg-size 1024x512 gives the full-size maps.
    seg_size: tuple[int, int] = (512, 256)
    seg_scales: tuple[float, ...] = (1.0,)
    seg_weights: str | None = None
    class_map: str | None = None
    device: str = "auto"
    runtime: str = "auto"
    precision: str | None = None
    seg_every: int = 1
    ignore_mask: str | None = None
    # Off: on the harder synthetic bench it changed no AUC by more than its spread (docs/benchmarks.md).
    auto_mask: bool = False
    # None: the detector the OUT's tables record (none for tables made before the detector),
    # DEFAULT_DETECTOR for a new OUT; scanning/run.py resolves it before any model is built.
    detector: str | None = None
    detect_size: int = 416  # square letterbox side, pixels: 320 or 416
    detect_every: int = 1  # detect on every K-th frame of the video, the tracker carries the rest
    # Fingerprints of the models actually used, filled in by the pipeline.
    model_fingerprints: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        w, h = self.size
        if w < 8 or h < 8:
            raise UsageError(f"--size must be at least 8x8, got {w}x{h}")
        if not (1 <= self.batch <= 4096):
            raise UsageError(f"--batch must lie in 1..4096, got {self.batch}")
        if not (1 <= self.history <= 256):
            raise UsageError(f"--history must lie in 1..256, got {self.history}")
        if self.fps is not None and not (0 < self.fps <= 1000):
            raise UsageError(f"--fps must lie in (0, 1000], got {self.fps}")
        if not (0 < self.image_fps <= 1000):
            raise UsageError(f"--image-fps must lie in (0, 1000], got {self.image_fps}")
        if not (0 <= self.blur <= 255):
            raise UsageError(f"--blur must lie in 0..255 pixels (0 turns it off), got {self.blur}")
        if not (1 <= self.patch <= min(w, h)):
            raise UsageError(f"--patch must lie in 1..{min(w, h)} for size {w}x{h}, got {self.patch}")
        if self.smooth is not None and self.smooth < 0:
            raise UsageError(f"--smooth must be >= 0 seconds, got {self.smooth}")
        if not self.relevant:
            raise UsageError("--relevant needs at least one class")
        if self.runtime not in RUNTIME_NAMES:
            raise UsageError(f"--runtime must be one of {', '.join(RUNTIME_NAMES)}, got {self.runtime!r}")
        if self.precision is not None and self.precision not in PRECISION_NAMES:
            raise UsageError(f"--precision must be one of {', '.join(PRECISION_NAMES)}, "
                             f"got {self.precision!r}")
        if not (1 <= self.seg_every <= 64):
            raise UsageError(f"--seg-every must lie in 1..64 frames, got {self.seg_every}")
        if self.detector is not None and self.detector not in DETECTOR_NAMES:
            raise UsageError(f"--detector must be one of {' | '.join(DETECTOR_NAMES)}, got {self.detector!r}")
        if self.detect_size not in DETECT_SIZES:
            raise UsageError(f"--detect-size must be one of {', '.join(map(str, DETECT_SIZES))}, "
                             f"got {self.detect_size}")
        if not (1 <= self.detect_every <= 64):
            raise UsageError(f"--detect-every must lie in 1..64 frames, got {self.detect_every}")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise UsageError(f"--device must be auto, cpu or cuda, got {self.device!r}")

    @property
    def relevant_ids(self) -> tuple[int, ...]:
        """trainIds of the relevant classes."""
        return tuple(CITYSCAPES_CLASSES.index(n) for n in self.relevant)

    @property
    def detector_kind(self) -> str:
        """The detector that runs: ``detector``, or DEFAULT_DETECTOR where it is unresolved."""
        return self.detector or DEFAULT_DETECTOR

    @functools.cached_property
    def config_hash(self) -> str:
        """:func:`config_hash` of this config, computed once (the config is frozen)."""
        return config_hash(self)

    def replace(self, **changes: Any) -> ScanConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model_fingerprints"] = dict(self.model_fingerprints)
        return d

    def scoring_dict(self) -> dict:
        """The fields that change scores; the input of :func:`config_hash`."""
        d = {k: v for k, v in self.to_dict().items() if k not in NON_SCORING_FIELDS}
        # Keyframes count from the video's start (relevance/keyframes.py), so ``batch`` stays
        # out; tables of older scans, whose keyframes restarted per chunk, stored a hash with
        # ``batch`` in it, which no config gives now: they read as another configuration.
        if self.seg_every == 1:
            del d["seg_every"]  # tables scanned before --seg-every existed keep their hash
        if not self.auto_mask:  # the default: tables scanned before --auto-mask keep their hash
            del d["auto_mask"]
        # --detect-every counts frames from the start of the video, so --batch stays out
        if self.detector_kind == "none":  # tables scanned before the detector keep their hash
            for key in ("detector", "detect_size", "detect_every"):
                del d[key]
        else:
            d["detector"] = self.detector_kind
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ScanConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        for key in ("size", "seg_size", "relevant", "seg_scales"):
            if key in kw and kw[key] is not None:
                kw[key] = tuple(kw[key])
        if "model_fingerprints" in kw:
            kw["model_fingerprints"] = tuple(sorted(dict(kw["model_fingerprints"]).items()))
        return cls(**kw)


def config_hash(cfg: ScanConfig) -> str:
    """A short stable hash of the score-relevant configuration (16 hex chars)."""
    blob = json.dumps(cfg.scoring_dict(), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --- how a scan runs -----------------------------------------------------------------------

GROUP_BY_SPELLINGS = ("video", "folder", "depth:N", "regex:PATTERN")
NO_FOLDER = "."  # the group of a video without a folder in its rel_path


@dataclass(frozen=True)
class GroupBy:
    """A parsed ``--group-by`` (:mod:`cornermine.corpus.groups` explains the spellings):
    ``kind`` is video, folder, depth (``depth`` folders) or regex (``pattern``).
    ``str()`` gives the spelling back."""

    kind: str = "video"
    depth: int = 0
    pattern: str = ""

    def __str__(self) -> str:
        return {"depth": f"depth:{self.depth}", "regex": f"regex:{self.pattern}"}.get(self.kind, self.kind)

    @property
    def per_video(self) -> bool:
        return self.kind == "video"

    def key(self, rel_path: str, video_id: str) -> str:
        """The group of one video; UsageError when a regex does not match it."""
        if self.kind == "video":
            return video_id
        folders = posixpath.dirname(rel_path.replace("\\", "/")).split("/")
        folders = [f for f in folders if f]
        if self.kind == "folder":
            return "/".join(folders) or NO_FOLDER
        if self.kind == "depth":
            return "/".join(folders[:self.depth]) or NO_FOLDER
        m = re.search(self.pattern, rel_path)
        if m is None:
            raise UsageError(f"--group-by {self} does not match video {rel_path!r} (video_id {video_id}); "
                             "fix the pattern, or anchor it with ^ and end it with |(.*) to give such "
                             "videos their own group")
        return next((g for g in m.groups() if g is not None), m.group(0))


def parse_group_by(text: object) -> GroupBy:
    """``video``, ``folder``, ``depth:N`` (N >= 1) or ``regex:PATTERN`` -> :class:`GroupBy`;
    a one-line UsageError otherwise."""
    if isinstance(text, GroupBy):
        return text
    if not isinstance(text, str) or not text.strip():
        raise UsageError(f"--group-by must be one of {', '.join(GROUP_BY_SPELLINGS)}, got {text!r}")
    word, sep, arg = text.strip().partition(":")
    word = word.lower()
    if word in ("video", "folder") and not sep:
        return GroupBy(word)
    if word == "depth" and sep:
        if not arg.strip().isdigit() or int(arg) < 1:
            raise UsageError(f"--group-by depth:N needs a whole number of folders N >= 1, got {text!r}")
        return GroupBy("depth", depth=int(arg))
    if word == "regex" and sep:
        if not arg:
            raise UsageError("--group-by regex:PATTERN needs a pattern, e.g. regex:^archive/([^/]+)/")
        try:
            re.compile(arg)
        except re.error as exc:
            raise UsageError(f"--group-by {text!r} is not a valid Python regex: {exc}") from None
        return GroupBy("regex", pattern=arg)
    raise UsageError(f"--group-by must be one of {', '.join(GROUP_BY_SPELLINGS)}, got {text!r}")


@dataclass(frozen=True)
class ScanOptions:
    """How a scan runs, not what it computes (that is :class:`ScanConfig`): no field
    changes a score. Every field but ``wait`` and ``progress`` is a setting of the same
    name (:mod:`cornermine.settings`); the CLI's ``--wait``/``--wait-timeout`` give ``wait``.

    ``min_age`` and ``wait`` are in seconds (``wait`` 0: fail at once on a locked OUT,
    ``inf``: wait for ever); ``checkpoint_frames`` in frames per committed part.
    """

    executor: str = "local"
    address: str | None = None  # the Ray cluster to join; None starts a local one
    workers: int = 0  # Ray workers; 0: one per GPU, else one per CPU
    checkpoint_frames: int = FLUSH_FRAMES
    retry_failed: bool = False
    min_age: float = 0.0
    group_by: str | None = None  # for the corpus build after the scan; None keeps the corpus'
    verify: str = "quick"  # how a file is known to be unchanged: quick | full
    prune: bool = False  # drop the tables of videos whose file is gone
    wait: float = 0.0
    progress: bool | None = None  # progress bars; None: when stdout and stderr are terminals

    def __post_init__(self) -> None:
        if self.executor not in EXECUTOR_NAMES:
            raise UsageError(f"--executor must be one of {', '.join(EXECUTOR_NAMES)}, "
                             f"got {self.executor!r}")
        if self.verify not in VERIFY_MODES:
            raise UsageError(f"--verify must be one of {', '.join(VERIFY_MODES)}, got {self.verify!r}")

    def replace(self, **changes: Any) -> ScanOptions:
        return dataclasses.replace(self, **changes)
