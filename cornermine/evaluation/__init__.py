"""Measuring the method: detection against labels, and predictors against real frames.

Rooms: ``detection`` (ROC/AP/FAR against labelled incidents, ablations), ``labels``
(reading label files), ``predictors`` (``eval-predictor``), ``image_metrics`` (MSE,
PSNR, SSIM as pure functions), ``plots`` (the figures ``evaluate --plots`` writes).
"""

from cornermine.evaluation.detection import EvalConfig, EvalReport, evaluate

__all__ = ["EvalConfig", "EvalReport", "evaluate"]
