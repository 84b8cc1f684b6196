"""The Python API: one function per ``cornermine`` command, and the types they take and
return. The CLI is a thin layer over this module and reaches the library only through it.

>>> from cornermine import ScanConfig, scan, read_corpus
>>> summary = scan(["/data/drives"], "/data/cm_out", ScanConfig(segmenter="none"))
>>> df = read_corpus("/data/cm_out")          # one row per frame, with eps

==================  ===========================================  ==========================
command             function                                     takes / returns
==================  ===========================================  ==========================
scan                :func:`scan`                                 ScanConfig, ScanOptions /
                                                                 ScanSummary
normalize           :func:`normalize`                            / corpus metadata (dict)
status              :func:`status`                               / dict
export              :func:`export`                               ExportConfig / ExportSummary
report              :func:`build_report`                         ReportConfig / index.html path
evaluate            :func:`evaluate`                             EvalConfig / EvalReport
migrate             :func:`migrate`                              / MigrationSummary
segment             :func:`segment_media`                        ScanConfig / written paths
train               :func:`train`                                TrainConfig / TrainResult
eval-predictor      :func:`evaluate_predictors`                  ScanConfig / dict
models list/...     :func:`list_models`, :func:`import_model`,   / rows, paths
                    :func:`download_model`
==================  ===========================================  ==========================
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from cornermine.lazy import lazy_exports

if TYPE_CHECKING:  # the names below, for type checkers and the layer checks
    from cornermine.config import ScanOptions
    from cornermine.corpus.events import SCORE_COLUMNS, Selection
    from cornermine.corpus.groups import DEFAULT_GROUP_BY, GROUP_BY_HELP, groups_phrase
    from cornermine.corpus.meta import CorpusMeta, CorpusSettings, range_text
    from cornermine.corpus.migrate import MigrationSummary, migrate
    from cornermine.corpus.modes import DEFAULT_CLIP, DEFAULT_SMOOTH, DEFAULT_SOURCE, not_the_papers
    from cornermine.corpus.read import read_corpus, top_frames
    from cornermine.corpus.registry import DEFAULT_NORMALIZE, NORMALIZE_MODES, modes_help
    from cornermine.evaluation.config import EvalConfig
    from cornermine.evaluation.detection import EvalReport, evaluate
    from cornermine.evaluation.predictors import BASELINES, evaluate_predictors, format_table
    from cornermine.export.config import ExportConfig, ExportSummary
    from cornermine.export.formats.registry import FORMAT_NAMES, LABELLING_VIEWS
    from cornermine.export.run import export
    from cornermine.models.registry import ModelLocations
    from cornermine.predict.registry import PREDICTORS, learned_kinds, predictor_specs
    from cornermine.relevance.preview import segment_media
    from cornermine.report.build import build_report
    from cornermine.report.config import ReportConfig
    from cornermine.scanning.run import ScanSummary, check_out, resolve_models, scan
    from cornermine.scanning.status import status
    from cornermine.segment.registry import SEGMENTERS, pretrained_names, segmenter_specs
    from cornermine.settings import wait_seconds
    from cornermine.training.config import TrainConfig, recipe_class
    from cornermine.training.run import TrainResult, train

# name -> the module that defines it (tests/test_cli_imports.py checks it against the block
# above): each is imported on first use, so the CLI's --help loads no torch, OpenCV or pandas.
_EXPORTS = {
    "ScanOptions": "cornermine.config",
    "SCORE_COLUMNS": "cornermine.corpus.events",
    "Selection": "cornermine.corpus.events",
    "DEFAULT_GROUP_BY": "cornermine.corpus.groups",
    "GROUP_BY_HELP": "cornermine.corpus.groups",
    "groups_phrase": "cornermine.corpus.groups",
    "CorpusMeta": "cornermine.corpus.meta",
    "CorpusSettings": "cornermine.corpus.meta",
    "range_text": "cornermine.corpus.meta",
    "MigrationSummary": "cornermine.corpus.migrate",
    "migrate": "cornermine.corpus.migrate",
    "DEFAULT_CLIP": "cornermine.corpus.modes",
    "DEFAULT_SMOOTH": "cornermine.corpus.modes",
    "DEFAULT_SOURCE": "cornermine.corpus.modes",
    "not_the_papers": "cornermine.corpus.modes",
    "read_corpus": "cornermine.corpus.read",
    "top_frames": "cornermine.corpus.read",
    "DEFAULT_NORMALIZE": "cornermine.corpus.registry",
    "NORMALIZE_MODES": "cornermine.corpus.registry",
    "modes_help": "cornermine.corpus.registry",
    "EvalConfig": "cornermine.evaluation.config",
    "EvalReport": "cornermine.evaluation.detection",
    "evaluate": "cornermine.evaluation.detection",
    "BASELINES": "cornermine.evaluation.predictors",
    "evaluate_predictors": "cornermine.evaluation.predictors",
    "format_table": "cornermine.evaluation.predictors",
    "ExportConfig": "cornermine.export.config",
    "ExportSummary": "cornermine.export.config",
    "FORMAT_NAMES": "cornermine.export.formats.registry",
    "LABELLING_VIEWS": "cornermine.export.formats.registry",
    "export": "cornermine.export.run",
    "ModelLocations": "cornermine.models.registry",
    "PREDICTORS": "cornermine.predict.registry",
    "learned_kinds": "cornermine.predict.registry",
    "predictor_specs": "cornermine.predict.registry",
    "segment_media": "cornermine.relevance.preview",
    "ReportConfig": "cornermine.report.config",
    "build_report": "cornermine.report.build",
    "ScanSummary": "cornermine.scanning.run",
    "check_out": "cornermine.scanning.run",
    "resolve_models": "cornermine.scanning.run",
    "scan": "cornermine.scanning.run",
    "status": "cornermine.scanning.status",
    "SEGMENTERS": "cornermine.segment.registry",
    "pretrained_names": "cornermine.segment.registry",
    "segmenter_specs": "cornermine.segment.registry",
    "wait_seconds": "cornermine.settings",
    "TrainConfig": "cornermine.training.config",
    "TrainResult": "cornermine.training.run",
    "recipe_class": "cornermine.training.config",
    "train": "cornermine.training.run",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "BASELINES", "CorpusMeta", "CorpusSettings", "DEFAULT_CLIP", "DEFAULT_NORMALIZE", "DEFAULT_SMOOTH",
    "DEFAULT_GROUP_BY", "DEFAULT_SOURCE", "EvalConfig", "EvalReport",
    "ExportConfig", "ExportSummary", "FORMAT_NAMES", "LABELLING_VIEWS", "GROUP_BY_HELP", "MigrationSummary",
    "ModelLocations",
    "NORMALIZE_MODES", "modes_help",
    "PREDICTORS", "ReportConfig", "SCORE_COLUMNS", "SEGMENTERS", "ScanOptions", "ScanSummary", "Selection",
    "build_report", "check_out", "download_model", "evaluate", "evaluate_predictors", "export",
    "format_table", "groups_phrase", "import_model", "learned_kinds", "list_models",
    "model_locations", "migrate", "normalize", "not_the_papers", "predictor_specs", "pretrained_names", "range_text",
    "read_corpus", "recipe_class", "resolve_models", "scan", "segment_media", "segmenter_specs",
    "status", "top_frames", "train", "TrainConfig", "TrainResult", "wait_seconds",
]


def normalize(out: str | Path, *, wait: float = 0.0, force: bool = False,
              smooth: float | None = None, mode: str | None = None, clip: float | None = None,
              source: str | None = None, group_by: str | None = None) -> CorpusMeta:
    """Rebuild ``out/corpus.parquet`` from stored eps' without running any model.

    Holds the lock on ``out`` (``wait`` seconds at most); ``force`` rebuilds even
    when no table changed. ``smooth`` (seconds), ``mode`` (one of :data:`NORMALIZE_MODES`,
    from :mod:`cornermine.corpus.registry`) and ``clip`` (the percentile the quantile
    modes map to 1), ``source`` (the stored
    column eps normalises) and ``group_by`` (what "per video" means: ``video``,
    ``folder``, ``depth:N``, ``regex:PATTERN``) override the corpus' settings; None
    keeps them. A bad setting raises before the corpus is touched.
    """
    from cornermine.config import parse_group_by
    from cornermine.corpus.build import build_corpus
    from cornermine.corpus.modes import check_mode
    from cornermine.store.layout import check_out_folder, check_writable, sweep_temporaries
    from cornermine.store.lock import OutLock

    out = check_out_folder(out)
    if mode is not None:
        check_mode(mode)
    if group_by is not None:
        parse_group_by(group_by)
    check_writable(out, "normalize")
    with OutLock(out, wait, command="cornermine normalize"):
        sweep_temporaries(out)  # what a killed normalize (or scan) left
        return build_corpus(out, force=force, smooth=smooth, normalize=mode, clip=clip,
                            source=source, group_by=group_by)


# --- models -------------------------------------------------------------------------------

def model_locations(environ: dict | None = None) -> ModelLocations:
    """Where weights are looked for and cached, from ``environ`` (default: this process's
    environment: ``CORNERMINE_MODELS``, ``XDG_CACHE_HOME``, ``CORNERMINE_OFFLINE``)."""
    from cornermine.models import registry

    return registry.default_locations(os.environ if environ is None else environ)


def list_models(locations: ModelLocations | None = None) -> list[dict[str, str]]:
    """One row per known model: name, where its weights were found, sha256, licence, url."""
    from cornermine.models import registry

    return registry.list_models(locations or model_locations())


def import_model(file: str | Path, name: str | None = None,
                 locations: ModelLocations | None = None) -> tuple[str, str, Path]:
    """Verify ``file``'s sha256 against the known models and copy it into the user cache.
    Returns (model name, sha256, destination)."""
    from cornermine.models import registry

    card, dest = registry.import_weights(file, (locations or model_locations()).cache_dir, name=name)
    return card.name, card.sha256, dest


def download_model(name: str = "espnetv2",
                   locations: ModelLocations | None = None) -> tuple[str, Path]:
    """(model name, path of its verified weights): found locally, else fetched into the cache
    (unless downloads are off)."""
    from cornermine.models import registry

    card = registry.get_card(name)
    loc = locations or model_locations()
    path = registry.resolve_weights(card, models_dir=loc.models_dir, cache_dir=loc.cache_dir,
                                    allow_download=loc.allow_download, packaged_dir=loc.packaged_dir)
    return card.name, path
