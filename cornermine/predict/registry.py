"""``--predictor`` specs -> predictors.

Every kind names its builder as a ``"module:function"`` string, loaded only when that kind
is asked for, so the learned predictors (and torch's model code) load on demand and this
registry imports nothing from :mod:`cornermine.models`.
"""

from __future__ import annotations

from dataclasses import dataclass

from cornermine.config import ScanConfig
from cornermine.errors import UsageError
from cornermine.lazy import import_object
from cornermine.predict.base import Predictor


@dataclass(frozen=True)
class PredictorKind:
    """One ``--predictor`` kind: how to build it from (model path, config), a help line,
    whether the spec names a model file (``kind:PATH``), the analysis-size rule (both
    sides of ``--size`` multiples of ``size_multiple`` pixels) and, for a learned
    predictor, its training recipe (imported only when training)."""

    build: str  # "module:function" taking (model path, config) -> Predictor, imported when used
    help: str
    takes_model: bool = False
    size_multiple: int = 1
    recipe: str | None = None  # "module:Class" that `cornermine train --arch KIND` runs

    def spec(self, kind: str) -> str:
        return f"{kind}:PATH" if self.takes_model else kind


# The registry: a new predictor is one class and its builder (in their own module) and one
# line here.
PREDICTORS: dict[str, PredictorKind] = {
    "last": PredictorKind("cornermine.predict.base:build_last", "the previous frame"),
    "flow": PredictorKind("cornermine.predict.flow:build_flow",
                          "the previous frame moved on by DIS optical flow (constant velocity)"),
    "flow-splat": PredictorKind("cornermine.predict.flow:build_flow_splat",
                                "the same flow, each pixel moved forward by its own motion "
                                "(occlusion-aware: the nearer, faster pixel wins)"),
    "ae": PredictorKind("cornermine.predict.predae:load_predictor",
                        "the paper's predictive autoencoder (cornermine train)", True, 8,
                        "cornermine.training.run:AERecipe"),
    # PredNet's size rule (sides divisible by 2^(layers-1)) depends on the checkpoint: checked on load.
    "prednet": PredictorKind("cornermine.predict.prednet:load_predictor",
                             "PredNet (cornermine train --arch prednet)", True,
                             recipe="cornermine.training.prednet:PredNetRecipe"),
    "flowres": PredictorKind("cornermine.predict.flowres:load_predictor", "a learned residual over the flow prediction "
                             "(cornermine train --arch flowres)", True, 8,
                             "cornermine.training.flowres:FlowResRecipe"),
}


def predictor_specs() -> str:
    """The ``--predictor`` choices as help and errors spell them: ``last | flow | ae:PATH ...``."""
    return " | ".join(k.spec(name) for name, k in PREDICTORS.items())


def learned_kinds() -> tuple[str, ...]:
    """The predictor kinds that ``cornermine train --arch`` can train."""
    return tuple(name for name, k in PREDICTORS.items() if k.recipe)


def build_predictor(cfg: ScanConfig) -> Predictor:
    """Turn ``cfg.predictor`` into a predictor; a model file is checked against cfg."""
    name, colon, path = cfg.predictor.partition(":")
    kind = PREDICTORS.get(name)
    if kind is None or kind.takes_model != bool(colon and path):
        raise UsageError(f"unknown --predictor {cfg.predictor!r}; choose {predictor_specs()}")
    w, h = cfg.size
    if w % kind.size_multiple or h % kind.size_multiple:
        raise UsageError(f"--predictor {name} needs --size with sides divisible by "
                         f"{kind.size_multiple}, got {w}x{h}")
    return import_object(kind.build)(path, cfg)

