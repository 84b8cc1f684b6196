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

from cornermine.config import ScanOptions
from cornermine.corpus.build import build_corpus
from cornermine.corpus.events import SCORE_COLUMNS, Selection
from cornermine.corpus.groups import GROUP_BY_HELP, groups_phrase, parse_group_by
from cornermine.corpus.meta import CorpusMeta, CorpusSettings, range_text
from cornermine.corpus.migrate import MigrationSummary, migrate
from cornermine.corpus.modes import (
    DEFAULT_CLIP,
    DEFAULT_SMOOTH,
    DEFAULT_SOURCE,
    check_mode,
    not_the_papers,
)
from cornermine.corpus.read import read_corpus, top_frames
from cornermine.corpus.registry import DEFAULT_NORMALIZE, NORMALIZE_MODES, modes_help
from cornermine.evaluation.config import EvalConfig
from cornermine.evaluation.detection import EvalReport, evaluate
from cornermine.evaluation.predictors import (
    BASELINES,
    evaluate_predictors,
    format_table,
)
from cornermine.export.config import ExportConfig, ExportSummary
from cornermine.export.formats.registry import FORMAT_NAMES, LABELLING_VIEWS
from cornermine.export.run import export
from cornermine.models import registry
from cornermine.predict.registry import PREDICTORS, learned_kinds, predictor_specs
from cornermine.relevance.preview import segment_media
from cornermine.report.build import ReportConfig, build_report
from cornermine.scanning.run import (
    ScanSummary,
    check_out,
    resolve_models,
    scan,
)
from cornermine.scanning.status import status
from cornermine.segment.registry import SEGMENTERS, pretrained_names, segmenter_specs
from cornermine.settings import wait_seconds
from cornermine.store.layout import check_out_folder, check_writable, sweep_temporaries
from cornermine.store.lock import OutLock
from cornermine.training.run import TrainConfig, TrainResult, recipe_class, train

__all__ = [
    "BASELINES", "CorpusMeta", "CorpusSettings", "DEFAULT_CLIP", "DEFAULT_NORMALIZE", "DEFAULT_SMOOTH",
    "DEFAULT_SOURCE", "EvalConfig", "EvalReport",
    "ExportConfig", "ExportSummary", "FORMAT_NAMES", "LABELLING_VIEWS", "GROUP_BY_HELP", "MigrationSummary",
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

def model_locations(environ: dict | None = None) -> registry.ModelLocations:
    """Where weights are looked for and cached, from ``environ`` (default: this process's
    environment: ``CORNERMINE_MODELS``, ``XDG_CACHE_HOME``, ``CORNERMINE_OFFLINE``)."""
    return registry.default_locations(os.environ if environ is None else environ)


def list_models(locations: registry.ModelLocations | None = None) -> list[dict[str, str]]:
    """One row per known model: name, where its weights were found, sha256, licence, url."""
    return registry.list_models(locations or model_locations())


def import_model(file: str | Path, name: str | None = None,
                 locations: registry.ModelLocations | None = None) -> tuple[str, str, Path]:
    """Verify ``file``'s sha256 against the known models and copy it into the user cache.
    Returns (model name, sha256, destination)."""
    card, dest = registry.import_weights(file, (locations or model_locations()).cache_dir, name=name)
    return card.name, card.sha256, dest


def download_model(name: str = "espnetv2",
                   locations: registry.ModelLocations | None = None) -> tuple[str, Path]:
    """(model name, path of its verified weights): found locally, else fetched into the cache
    (unless downloads are off)."""
    card = registry.get_card(name)
    loc = locations or model_locations()
    path = registry.resolve_weights(card, models_dir=loc.models_dir, cache_dir=loc.cache_dir,
                                    allow_download=loc.allow_download, packaged_dir=loc.packaged_dir)
    return card.name, path
