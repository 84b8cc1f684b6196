"""``--detector`` names, as data only (nothing heavy is imported: ``--help`` reads it).

A name maps to the detector model card of :data:`cornermine.models.registry.DETECTOR_MODELS`
it runs, or to None for no detector.
"""

from __future__ import annotations

DEFAULT_DETECTOR = "yolox-nano"
# The road users kept from the detector's COCO classes, by COCO class index.
ROAD_USERS: dict[int, str] = {0: "person", 1: "bicycle", 2: "car", 3: "motorcycle", 5: "bus",
                              6: "train", 7: "truck"}
# The letterbox sizes offered (square, pixels): 416 is the network's own, 320 ~40 % cheaper.
DETECT_SIZES = (320, 416)
DETECTORS: dict[str, str | None] = {
    "yolox-nano": "yolox_nano.coco",
    "none": None,
}
DETECTOR_HELP = {
    "yolox-nano": "YOLOX-nano (COCO; Apache-2.0) under OpenVINO, road users only",
    "none": "no detector: no tracked detector boxes",
}


def detector_specs() -> str:
    """The ``--detector`` choices as help and errors spell them."""
    return " | ".join(DETECTORS)
