"""Measuring the method: detection against labels, and predictors against real frames.

Rooms: ``detection`` (the evaluate API: the report against labelled incidents),
``config`` (``EvalConfig``), ``metrics`` (ROC/AP/FAR as pure functions), ``event_view``
(best frame per video, top-k recall and precision), ``ablations`` (the scores measured),
``labels`` (reading label files), ``matching`` (labels to scanned videos), ``truth``
(labels to per-frame truth), ``predictors`` (``eval-predictor``), ``image_metrics`` (MSE,
PSNR, SSIM as pure functions), ``plots`` (the figures ``evaluate --plots`` writes).
"""

from typing import TYPE_CHECKING

from cornermine.lazy import lazy_exports

if TYPE_CHECKING:
    from cornermine.evaluation.config import EvalConfig
    from cornermine.evaluation.detection import EvalReport, evaluate

_EXPORTS = {"EvalConfig": "cornermine.evaluation.config", "EvalReport": "cornermine.evaluation.detection",
            "evaluate": "cornermine.evaluation.detection"}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)  # --help reads the config alone

__all__ = ["EvalConfig", "EvalReport", "evaluate"]
