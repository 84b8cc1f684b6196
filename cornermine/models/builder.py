"""One trip from a model to a ready network: card -> weights -> runner -> fingerprint.

A caller (``segment/``, and any later network of a scan) names what it wants in a
:class:`ModelRequest` and gets a :class:`BuiltModel` back from :func:`build_model`, once per
scan or worker; nothing here climbs back up to the caller.

1. **card**: a pretrained :class:`~cornermine.models.registry.ModelCard` (by name or alias:
   :func:`~cornermine.models.registry.get_card`), or a user's own file
   (:func:`file_card`, ``KIND:PATH``);
2. **weights**: a card's verified file (:func:`~cornermine.models.registry.resolve_weights`:
   ``--seg-weights``, ``CORNERMINE_MODELS``, the package, the cache, a download), or the
   user's file itself;
3. **runner**: :data:`LOADERS` ``[card.weights_format]`` turns the file into a callable on
   (N, 3, h, w) float32 tensors (see :mod:`cornermine.models.loading`); a card of another
   kind (an ONNX detector run under OpenVINO) is one more entry there, not a branch
   elsewhere;
4. **fingerprint**: everything that changes the network's outputs, in one string
   (:func:`fingerprint`), which the scan stores with its scores.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from cornermine.errors import ModelError
from cornermine.models import loading, postprocess, runtimes
from cornermine.models.registry import (
    ModelCard,
    ModelLocations,
    default_locations,
    resolve_weights,
    sha256_file,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FileCard:
    """A user's own network file (``--segmenter KIND:PATH``): ``weights_format`` is KIND
    (``torchscript``, ``export``, ``onnx``: a key of :data:`LOADERS`), and the file is both
    its weights and its architecture."""

    kind: str
    path: Path
    weights_format: str

    @property
    def name(self) -> str:
        return f"{self.kind}:{self.path.name}"


def file_card(kind: str, path: str | Path) -> FileCard:
    """The card of a user's file; ModelError when there is no such file. A ``.pt2`` is a
    torch.export archive whatever kind it was given as (ONNX excepted)."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise ModelError(f"--segmenter {kind}:{path}: no such file")
    return FileCard(kind, p, "export" if p.suffix == ".pt2" and kind != "onnx" else kind)


@dataclass(frozen=True)
class Usage:
    """What the caller does around the network that changes its results, as the tags of
    :func:`fingerprint`, in its order: ``inputs`` (e.g. the input size and scales),
    ``outputs`` (e.g. a class-map file's hash), ``schedule`` (e.g. keyframes only).
    ``tag_native``: whether logits taken at the network's own output resolution are tagged
    ``native`` (the caller's rule, so that tables scanned before that path existed match)."""

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    schedule: tuple[str, ...] = ()
    tag_native: bool = False


@dataclass(frozen=True)
class ModelRequest:
    """What a caller asks of one network.

    device: where it runs (its CPU threads are the process's: torch.set_num_threads).
    runtime ``auto|torch|openvino|onnxruntime`` and precision ``fp32|bf16|fp16`` (None: the
    runtime's default), for a card's eager network; a user's file always runs as loaded.
    input_sizes: every (w, h) in pixels it will be fed (exported runtimes compile them now).
    output_wh: the (w, h) the caller brings its outputs to; with it, a card that can may hand
    over its logits at its own output resolution when that saves a resize (``native``).
    weights: an explicit weights file for a card (``--seg-weights``).
    features: a card that can also hands over one level of its features.
    locations: where weights are looked for (None: the environment's).
    relevant_outputs: one bool per output, whether it is a relevant class; with it, a card run
    by an exported runtime is also compiled with the argmax and the relevant-class probability
    in its graph (:class:`~cornermine.models.postprocess.LabelsAndRelevance`,
    :attr:`BuiltModel.post`), for outputs at the network's input size (not ``native``).
    """

    device: torch.device
    input_sizes: tuple[tuple[int, int], ...]
    runtime: str = "auto"
    precision: str | None = None
    output_wh: tuple[int, int] | None = None
    weights: str | None = None
    features: bool = False
    locations: ModelLocations | None = None
    usage: Usage = field(default_factory=Usage)
    relevant_outputs: tuple[bool, ...] | None = None


@dataclass(frozen=True)
class BuiltModel:
    """A ready network and what it is.

    run: (n, 3, h, w) float32 normalised RGB -> (n, C, h', w') float32 logits, or with
    ``feature_level`` the pair (logits, (n, C_f, h_f, w_f) float32 features of that level).
    weights: the file loaded and its sha256; runtime and precision as they run (a CPU
    without native bf16 runs fp32 under an exported runtime); native: logits at the
    network's own output resolution, upsampled with ``align_corners`` as the network would;
    fingerprint: :func:`fingerprint` of all of it and the request's usage.
    post: None, or (n, 3, h, w) float32 -> ((n, h, w) uint8 output index of the argmax,
    (n, h, w) float32 relevant-class probability[, features]) computed in the compiled graph
    (the request's ``relevant_outputs``); ``run`` then compiles each size on first use only.
    The fingerprint does not tell the two apart: they agree up to float rounding.
    """

    card: ModelCard | FileCard
    run: Callable
    weights: Path
    sha256: str
    runtime: str
    precision: str
    fingerprint: str
    native: bool = False
    align_corners: bool = False
    feature_level: str | None = None
    post: Callable | None = None


@dataclass(frozen=True)
class Loaded:
    """What a loader gives back: the runner and how it runs (see :class:`BuiltModel`)."""

    run: Callable
    runtime: str
    precision: str
    native: bool = False
    align_corners: bool = False
    feature_level: str | None = None
    post: Callable | None = None


def build_model(card: ModelCard | FileCard, request: ModelRequest) -> BuiltModel:
    """card -> weights -> runner -> fingerprint; a missing, corrupt or unloadable model
    fails here, before any video is decoded."""
    weights = locate_weights(card, request)
    sha = sha256_file(weights)
    if isinstance(card, ModelCard) and request.weights and sha != card.sha256:
        log.warning("--seg-weights %s is not the published %s (sha256 %s)", weights, card.name, sha[:12])
    loader = LOADERS.get(card.weights_format)
    if loader is None:
        raise ModelError(f"{card.name}: no loader for weights format {card.weights_format!r}")
    got = loader(card, weights, sha, request)
    tag = card.kind if isinstance(card, FileCard) else card.name
    fp = fingerprint(f"{tag}@{sha[:16]}", request.usage, got.runtime, got.precision,
                     native=got.native)
    return BuiltModel(card, got.run, Path(weights), sha, got.runtime, got.precision, fp,
                      got.native, got.align_corners, got.feature_level, got.post)


def locate_weights(card: ModelCard | FileCard, request: ModelRequest) -> Path:
    """The file to load: a user's file itself, or a card's verified weights."""
    if isinstance(card, FileCard):
        return card.path
    loc = request.locations or default_locations()
    return resolve_weights(card, explicit=request.weights, models_dir=loc.models_dir,
                           cache_dir=loc.cache_dir, allow_download=loc.allow_download,
                           packaged_dir=loc.packaged_dir)


def fingerprint(model: str, usage: Usage, runtime: str, precision: str, native: bool = False) -> str:
    """``model`` (name and weights hash), the usage's inputs, ``native`` (where the usage
    tags it), its outputs, runtime and precision (eager torch keeps its bare
    ``fp32``/``fp16`` tag, so tables scanned before runtimes existed still match) and its
    schedule, joined by ``:``."""
    parts = [model, *usage.inputs]
    if native and usage.tag_native:
        parts.append("native")
    parts += [*usage.outputs, precision if runtime == "torch" else f"{runtime}-{precision}",
              *usage.schedule]
    return ":".join(parts)


# --- loaders: weights_format -> (card, weights file, sha256, request) -> Loaded ----------


def _state_dict(card: ModelCard, weights: Path, sha: str, request: ModelRequest) -> Loaded:
    """A card's eager network with its checkpoint loaded strictly, batch norms folded into
    the convolutions (exact up to float rounding, <= 2e-5 on the logits), wrapped for the
    request's runtime; exported runtimes compile every input size now, so a broken runtime
    fails before any video is decoded."""
    if card.build is None:
        raise ModelError(f"{card.name}: a state_dict card needs a network to load into")
    model = loading.fuse_conv_bn(loading.load_strict(card.build(), weights))
    native = (card.native_output is not None and request.output_wh is not None
              and all(_native_fits(card, w, h, request.output_wh) for w, h in request.input_sizes))
    level = card.feature_level if request.features and card.feature_output is not None else None
    if level is not None:
        model = card.feature_output(model, level, native)
    elif native:
        model = card.native_output(model)
    extra = dict(native=native, align_corners=card.native_align_corners if native else False,
                 feature_level=level)
    device = request.device
    runtime, precision = runtimes.resolve(request.runtime, request.precision, device)
    if runtime == "torch":
        run = loading.module_runner(model, device, precision == "fp16", channels_last=True,
                                    dtype=torch.bfloat16 if precision == "bf16" else None,
                                    all_outputs=level is not None)
        return Loaded(run, runtime, precision, **extra)
    # A two-output model is another file: a logits-only cache is never read as one.
    key = (f"{card.name}-{sha[:16]}" + ("-native" if native else "")
           + (f"-feat-{level}" if level is not None else ""))
    loc = request.locations or default_locations()
    threads = torch.get_num_threads()
    exported = runtimes.ExportedRunner(model, key, runtime, precision, loc.cache_dir, device,
                                       threads)
    post = None
    if request.relevant_outputs is not None and not native:
        rel = request.relevant_outputs
        post = runtimes.ExportedRunner(
            postprocess.LabelsAndRelevance(model, rel, features=level is not None),
            key + "-post-" + "".join("1" if r else "0" for r in rel), runtime, precision,
            loc.cache_dir, device, threads)
    first = post or exported  # the logits runner then compiles a size only if it is asked for
    for size in request.input_sizes:  # export/compile now: a broken runtime fails before any video
        first.runner(size)
    if first.effective_precision != precision:
        log.warning("--precision %s: this CPU has no native %s, so %s runs %s", precision,
                    precision, runtime, first.effective_precision)
        precision = first.effective_precision
    return Loaded(exported, runtime, precision, post=post, **extra)


def _native_fits(card: ModelCard, w: int, h: int, output_wh: tuple[int, int]) -> bool:
    """Whether logits at the network's own output resolution are the better path for input
    (w, h). One resize of the logits, never up and then down. Where the network's full output
    is the output size (512x256 for the 512x256 default) it resizes them itself, in its own
    graph. Where it is larger but its own output resolution (half the sides) is smaller
    (768x384), that output is upsampled once, as the network would, outside: labels 99.74 %
    identical to up-then-down on 34 frames of the shipped clips. Where that half-size output
    equals the output size (1024x512), up-and-antialiased-down smooths the logits and taking
    them unresized kept only 99.34 % of the labels, under the 99.5 % asked of a change of
    maps, so that path stays there."""
    stride = card.native_output.output_stride
    larger = w > output_wh[0] or h > output_wh[1]  # the full output would shrink
    return larger and w // stride < output_wh[0] and h // stride < output_wh[1]


def _user_file(load: Callable[[Path, torch.device], Callable]
               ) -> Callable[[FileCard, Path, str, ModelRequest], Loaded]:
    """A loader for a user's file: ``load(path, device)`` gives a float32 runner with a
    ``static_shape``; it runs as eager torch float32 whatever the request's runtime."""
    def loader(card: FileCard, weights: Path, sha: str, request: ModelRequest) -> Loaded:
        return Loaded(load(weights, request.device), "torch", "fp32")
    return loader


LOADERS: dict[str, Callable[..., Loaded]] = {
    "state_dict": _state_dict,
    "torchscript": _user_file(loading.load_torchscript),
    "export": _user_file(loading.load_exported),
    "onnx": _user_file(loading.OnnxRunner),
}

