"""``--segmenter`` specs, as names and ``"module:function"`` strings only.

Nothing heavy is imported here (no torch, cv2 or numpy), because ``--help`` reads it; a
builder is imported only when its kind is asked for (:func:`cornermine.segment.build.build_segmenter`).
"""

from __future__ import annotations

from dataclasses import dataclass

PRETRAINED = "cornermine.segment.build:build_pretrained"


@dataclass(frozen=True)
class SegmenterKind:
    """One ``--segmenter`` name: a help line, its builder (``"module:function"`` taking
    (config, card name or None, ...) -> Segmenter) and, for a pretrained network, the card
    of :data:`cornermine.models.registry.MODELS` it runs."""

    help: str
    build: str = PRETRAINED
    card: str | None = None


@dataclass(frozen=True)
class UserModelKind:
    """A ``--segmenter KIND:PATH`` for a user's own network: its file placeholder and a help
    line (the builder's loader for KIND: :data:`cornermine.models.builder.LOADERS`)."""

    placeholder: str
    help: str


# The registry: a new pretrained segmenter is its model card and one line here.
SEGMENTERS: dict[str, SegmenterKind] = {
    "espnetv2": SegmenterKind("ESPNetv2 (s = 2.0) trained on Cityscapes at 1024x512 (today's default)",
                              card="espnetv2_s2.city"),
    "espnetv2-s2-1024": SegmenterKind("the same weights as espnetv2, named by width and training size",
                                      card="espnetv2_s2.city"),
    "espnetv2-s2-512": SegmenterKind("ESPNetv2 (s = 2.0) trained at 512x256", card="espnetv2_s2.city_512x256"),
    "espnetv2-s1.5-512": SegmenterKind("ESPNetv2 (s = 1.5) trained at 512x256",
                                       card="espnetv2_s1_5.city_512x256"),
    "espnetv2-s1-512": SegmenterKind("ESPNetv2 (s = 1.0) trained at 512x256", card="espnetv2_s1.city_512x256"),
    "none": SegmenterKind("no network: every pixel is relevant", build="cornermine.segment.build:build_none"),
}

USER_MODEL_KINDS: dict[str, UserModelKind] = {
    "torchscript": UserModelKind("PATH", "torch.jit.save (a .pt2 file is read as torch.export)"),
    "export": UserModelKind("PATH.pt2", "torch.export.save"),
    "onnx": UserModelKind("PATH", "ONNX, run by ONNX Runtime (cornermine[onnx])"),
}
USER_MODEL_BUILD = "cornermine.segment.build:build_user_model"


def segmenter_specs(with_none: bool = True) -> str:
    """The ``--segmenter`` choices as help and errors spell them."""
    names = [n for n, k in SEGMENTERS.items() if with_none or k.card is not None]
    return " | ".join(names + [f"{k}:{u.placeholder}" for k, u in USER_MODEL_KINDS.items()])


def pretrained_names() -> tuple[str, ...]:
    """The ``--segmenter`` names that run a pretrained network."""
    return tuple(n for n, k in SEGMENTERS.items() if k.card is not None)

