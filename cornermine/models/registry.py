"""Known pretrained models as data, and finding, downloading and importing their weights.

Weights are looked up in this order (:func:`resolve_weights`):

1. an explicit path (``--seg-weights PATH``);
2. ``models_dir`` (the CLI passes ``$CORNERMINE_MODELS``), file ``card.filename``;
3. the copy shipped inside the package (:data:`PACKAGED_DIR`);
4. ``cache_dir`` (``$XDG_CACHE_HOME/cornermine`` or ``~/.cache/cornermine``);
5. a download from ``card.url`` into ``cache_dir``, verified against ``card.sha256`` and
   moved into place atomically.

An explicit path or a ``models_dir`` that does not exist is an error, never skipped.
Files found in 2, 3 or 4 must match the card's full sha256. An explicit path may hold other
weights of the same architecture (fine-tuned); its sha256 is reported, not enforced.
Only :func:`default_locations` looks at the environment, and only when asked.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import urllib.error
import urllib.request
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from torch import nn

from cornermine.config import CITYSCAPES_CLASSES, VOID_ID
from cornermine.errors import ModelError
from cornermine.models import espnetv2
from cornermine.store.files import atomic_file

log = logging.getLogger(__name__)

IMPORT_HINT = "cornermine models import FILE"
# Weights shipped as package data (see weights/NOTICE for their licence).
PACKAGED_DIR = Path(__file__).resolve().parent / "weights"
_CHUNK = 1 << 20


@dataclass(frozen=True)
class ModelCard:
    """Everything known about one set of pretrained weights.

    ``input_size`` is (width, height) in pixels; ``mean``/``std`` apply to RGB / 255.
    ``class_map[i]`` is the Cityscapes trainId of output channel i (255 = void).
    ``build`` makes the untrained network its weights load into, its architecture's
    parameters (such as ESPNetv2's width) bound; ``weights_format`` says how
    :mod:`cornermine.models.builder` turns the file into a runner (``state_dict``: into
    ``build()``, strictly).
    """

    name: str
    architecture: str
    build: Callable[[], nn.Module] | None
    url: str
    sha256: str
    filename: str
    licence: str
    origin: str
    paper: str
    input_size: tuple[int, int]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    classes: tuple[str, ...]
    class_map: tuple[int, ...]
    # Wraps the loaded network so that it returns its logits at its own output resolution
    # (before a final upsampling to the input size), and how to upsample them as it would.
    native_output: Callable[[nn.Module], nn.Module] | None = None
    native_align_corners: bool = False
    # Wraps the loaded network (level, native) so that it returns (logits, features of that
    # level) from one call, for the feature-space prediction error; None: no features.
    feature_output: Callable[[nn.Module, str, bool], nn.Module] | None = None
    feature_level: str | None = None
    weights_format: str = "state_dict"


_EDGENETS_ZOO = ("https://raw.githubusercontent.com/sacmehta/EdgeNets/master/model/segmentation/"
                 "model_zoo/espnetv2/")


def _espnetv2_card(name: str, width: float, trained_wh: tuple[int, int], sha256: str) -> ModelCard:
    """A card for one EdgeNets Cityscapes checkpoint of ESPNetv2 at ``width`` (s), trained at
    ``trained_wh`` = (w, h); only the width and the file differ between them."""
    filename = f"espnetv2_s_{width:.1f}_city_{trained_wh[0]}x{trained_wh[1]}.pth"
    return ModelCard(
        name=name,
        architecture="espnetv2",
        build=partial(espnetv2.espnetv2_city, width=width),
        native_output=espnetv2.NativeResolution,
        native_align_corners=espnetv2.UPSAMPLE_ALIGN_CORNERS,
        feature_output=espnetv2.WithFeatures,
        feature_level=espnetv2.FEATURE_LEVEL,
        url=_EDGENETS_ZOO + filename,
        sha256=sha256,
        filename=filename,
        licence="MIT (sacmehta/EdgeNets); trained on Cityscapes, whose terms are non-commercial",
        origin="github.com/sacmehta/EdgeNets",
        paper="Mehta et al., ESPNetv2, CVPR 2019, arXiv:1811.11431",
        input_size=trained_wh,
        mean=(0.485, 0.456, 0.406),
        std=(0.229, 0.224, 0.225),
        classes=CITYSCAPES_CLASSES + ("background",),
        class_map=tuple(range(19)) + (VOID_ID,),
    )


# The four EdgeNets Cityscapes checkpoints (published: 66.4 mIoU at 1024x512 for s = 2.0;
# 52.2 / 54.6 / 50.4 mIoU and 272 / 429 / 675 MFLOPs at 512x256 for s = 1.0 / 1.5 / 2.0).
MODELS: dict[str, ModelCard] = {
    card.name: card for card in (
        _espnetv2_card("espnetv2_s2.city", 2.0, (1024, 512),
                       "a72d59699801c7ce8e8b89a53af9097eaaa60dc12180ecde86fd700ba1222fe8"),
        _espnetv2_card("espnetv2_s2.city_512x256", 2.0, (512, 256),
                       "6b6f26b567c82bb4d6624387f24ed505613edafad19222e1707993fbe0d1d8f6"),
        _espnetv2_card("espnetv2_s1_5.city_512x256", 1.5, (512, 256),
                       "711c76f0f814642953a68f485d64c5584772ca98db3d2d5f68d154749d75be2f"),
        _espnetv2_card("espnetv2_s1.city_512x256", 1.0, (512, 256),
                       "002121eee40c31c8b74186153878452e02ef834d35f3e4a8801b3a84fdc3ec7d"),
    )
}



@dataclass(frozen=True)
class DetectorCard:
    """One set of pretrained object-detector weights (the facts :func:`find_weights` and
    :func:`resolve_weights` read are those of :class:`ModelCard`).

    ``input_size``: the square letterbox side it was exported at, pixels; ``classes``: its
    output classes in order; ``weights_format``: ``onnx`` (run under OpenVINO, which reshapes
    it to the scan's ``--detect-size`` and batch: :func:`cornermine.models.runtimes.compile_detector`).
    """

    name: str
    architecture: str
    url: str
    sha256: str
    filename: str
    licence: str
    origin: str
    paper: str
    input_size: int
    classes: tuple[str, ...]
    weights_format: str = "onnx"


# COCO's 80 detection classes in the order of the detectors' outputs.
COCO_CLASSES: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
    "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant",
    "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors",
    "teddy bear", "hair drier", "toothbrush",
)

DETECTOR_MODELS: dict[str, DetectorCard] = {
    "yolox_nano.coco": DetectorCard(
        name="yolox_nano.coco",
        architecture="yolox-nano",
        url="https://raw.githubusercontent.com/hamacom2004jp/iinfer/"
        "c7f9a3c5216c6f8b3e8b35886f863dffa2dc0bf9/models/yolox_nano.onnx",
        sha256="d39bee73564e338080378b0ad567fbb40e818b55bbfaf971de82a0267ed16b8a",
        filename="yolox_nano.onnx",
        licence="Apache-2.0 (Megvii Inc., YOLOX); trained on COCO 2017",
        origin="github.com/Megvii-BaseDetection/YOLOX, ONNX from github.com/hamacom2004jp/iinfer",
        paper="Ge et al., YOLOX: Exceeding YOLO Series in 2021, arXiv:2107.08430",
        input_size=416,
        classes=COCO_CLASSES,
    ),
}

# ``--segmenter`` names -> card names (cornermine.segment.registry.SEGMENTERS lists the same).
ALIASES: dict[str, str] = {
    "espnetv2": "espnetv2_s2.city",
    "espnetv2-s2-1024": "espnetv2_s2.city",
    "espnetv2-s2-512": "espnetv2_s2.city_512x256",
    "espnetv2-s1.5-512": "espnetv2_s1_5.city_512x256",
    "espnetv2-s1-512": "espnetv2_s1.city_512x256",
}


@dataclass(frozen=True)
class ModelLocations:
    """Where to look for weights, and whether a download is allowed.

    ``packaged_dir`` is the package's own weights folder (:func:`default_locations` sets
    :data:`PACKAGED_DIR`); None leaves it out.
    """

    models_dir: Path | None
    cache_dir: Path
    allow_download: bool = True
    packaged_dir: Path | None = None


def default_locations(environ: Mapping[str, str] | None = None) -> ModelLocations:
    """Locations from an environment mapping (``os.environ`` when None).

    ``CORNERMINE_MODELS``: a folder of weight files; ``XDG_CACHE_HOME``: the cache root
    (default ``~/.cache``); ``CORNERMINE_OFFLINE=1``: never download.
    """
    env = os.environ if environ is None else environ
    models = env.get("CORNERMINE_MODELS") or None
    xdg = env.get("XDG_CACHE_HOME") or None
    cache_root = Path(xdg) if xdg else Path(env.get("HOME") or Path.home()) / ".cache"
    offline = env.get("CORNERMINE_OFFLINE", "").strip().lower() in ("1", "true", "yes")
    return ModelLocations(
        models_dir=Path(models).expanduser() if models else None,
        cache_dir=cache_root.expanduser() / "cornermine",
        allow_download=not offline,
        packaged_dir=PACKAGED_DIR,
    )


def get_card(name: str) -> ModelCard | DetectorCard:
    """The card for a card name or alias (a detector's too); ModelError naming the known ones
    otherwise."""
    card = MODELS.get(ALIASES.get(name, name)) or DETECTOR_MODELS.get(name)
    if card is None:
        known = sorted([*MODELS, *DETECTOR_MODELS])
        raise ModelError(f"unknown model {name!r}; known: {', '.join(known)}")
    return card


def sha256_file(path: str | Path) -> str:
    """Full lowercase hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def check_models_dir(locations: ModelLocations) -> None:
    """ModelError naming ``models_dir`` when it is set but is not a folder."""
    folder = locations.models_dir
    if folder is not None and not Path(folder).is_dir():
        what = "is not a folder" if Path(folder).exists() else "does not exist"
        raise ModelError(f"CORNERMINE_MODELS={folder} {what}; point it at a folder holding "
                         "weight files, or unset it")


def find_weights(card: ModelCard, locations: ModelLocations) -> tuple[Path, str] | None:
    """(path, where) of a verified local copy, where = "CORNERMINE_MODELS", "package" or
    "cache"; else None.

    A local copy with the wrong sha256, or a ``models_dir`` that does not exist, raises
    ModelError rather than being skipped.
    """
    check_models_dir(locations)
    for folder, where in ((locations.models_dir, "CORNERMINE_MODELS"),
                          (locations.packaged_dir, "package"), (locations.cache_dir, "cache")):
        if folder is None:
            continue
        path = Path(folder) / card.filename
        if path.is_file():
            _check_sha(path, card)
            return path, where
    return None


def resolve_weights(
    card: ModelCard,
    explicit: str | Path | None = None,
    models_dir: str | Path | None = None,
    cache_dir: str | Path | None = None,
    allow_download: bool = True,
    packaged_dir: str | Path | None = None,
) -> Path:
    """Path of the weights for ``card``, downloading into ``cache_dir`` if needed.

    ``cache_dir`` None means :func:`default_locations` ``().cache_dir``; ``packaged_dir``
    None skips the packaged copy (pass :data:`PACKAGED_DIR` to use it). Raises ModelError
    with one line naming ``cornermine models import`` when no copy can be had.
    """
    if explicit is not None:
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise ModelError(f"--seg-weights {path}: no such file")
        return path
    cache = Path(cache_dir) if cache_dir is not None else default_locations().cache_dir
    locations = ModelLocations(Path(models_dir) if models_dir else None, cache, allow_download,
                               Path(packaged_dir) if packaged_dir else None)
    found = find_weights(card, locations)
    if found is not None:
        log.debug("weights for %s: %s (%s)", card.name, found[0], found[1])
        return found[0]
    if not allow_download:
        raise ModelError(_missing_message(card, cache, "downloads are off (CORNERMINE_OFFLINE)"))
    try:
        return download(card, cache)
    except (urllib.error.URLError, OSError, TimeoutError) as e:
        reason = " ".join(str(getattr(e, "reason", None) or e).split())
        raise ModelError(_missing_message(card, cache, f"download failed: {reason}")) from e


def download(card: ModelCard, cache_dir: str | Path, url: str | None = None,
             timeout_s: float = 60.0) -> Path:
    """Fetch ``url`` (default ``card.url``) into ``cache_dir/card.filename``.

    The bytes go to a temporary file in the same folder, are checked against the card's
    sha256, then renamed into place (:func:`~cornermine.store.atomic_file`); on a
    mismatch nothing is left behind.
    """
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / card.filename
    url = url or card.url
    log.info("downloading %s from %s", card.name, url)
    with atomic_file(target) as tmp:
        h = hashlib.sha256()
        with open(tmp, "wb") as out, urllib.request.urlopen(url, timeout=timeout_s) as resp:
            for block in iter(lambda: resp.read(_CHUNK), b""):
                h.update(block)
                out.write(block)
        if h.hexdigest() != card.sha256:
            raise ModelError(
                f"download of {card.name} from {url} has sha256 {h.hexdigest()}, "
                f"expected {card.sha256}; nothing was saved"
            )
    log.info("saved %s to %s", card.name, target)
    return target


def import_weights(src: str | Path, cache_dir: str | Path, name: str | None = None) -> tuple[ModelCard, Path]:
    """Verify ``src`` against a known card (``name``, or whichever matches its sha256) and
    copy it atomically into ``cache_dir``. Returns (card, destination)."""
    src = Path(src).expanduser()
    if not src.is_file():
        raise ModelError(f"{src}: no such file")
    digest = sha256_file(src)
    if name is not None:
        card = get_card(name)
        if digest != card.sha256:
            raise ModelError(f"{src} has sha256 {digest}, but {card.name} needs {card.sha256}")
    else:
        matches = [c for c in (*MODELS.values(), *DETECTOR_MODELS.values()) if c.sha256 == digest]
        if not matches:
            raise ModelError(f"{src} (sha256 {digest}) matches no known model; see cornermine models list")
        card = matches[0]
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / card.filename
    with atomic_file(target) as tmp:
        shutil.copyfile(src, tmp)
    return card, target


def list_models(locations: ModelLocations) -> list[dict[str, str]]:
    """One row per known model: name, segmenter (its ``--segmenter`` names, comma-separated),
    location (path or "missing"), where, sha256, licence, url."""
    check_models_dir(locations)
    rows = []
    for card in (*MODELS.values(), *DETECTOR_MODELS.values()):
        try:
            found = find_weights(card, locations)
            location, where = (str(found[0]), found[1]) if found else ("missing", "")
        except ModelError as e:
            location, where = "corrupt", str(e)
        names = ", ".join(alias for alias, target in ALIASES.items() if target == card.name)
        rows.append({"name": card.name, "segmenter": names, "location": location, "where": where,
                     "sha256": card.sha256, "licence": card.licence, "url": card.url})
    return rows


def _check_sha(path: Path, card: ModelCard) -> None:
    digest = sha256_file(path)
    if digest != card.sha256:
        raise ModelError(
            f"{path} has sha256 {digest}, expected {card.sha256} for {card.name}; "
            f"delete it or replace it with {IMPORT_HINT}"
        )


def _missing_message(card: ModelCard, cache: Path, why: str) -> str:
    return (
        f"weights for {card.name} not found and {why}; on a machine with internet, get "
        f"{card.url} and run '{IMPORT_HINT}' (copies it to {cache}), or set CORNERMINE_MODELS "
        f"to a folder holding {card.filename}, or "
        + ("scan with --detector none" if card.name in DETECTOR_MODELS else "pass --seg-weights PATH")
    )
