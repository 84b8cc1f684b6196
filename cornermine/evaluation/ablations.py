"""The scores ``cornermine evaluate`` measures: the main score, and with ``--ablate`` the
ingredients of the paper's eps one at a time, each read from the corpus of OUT (no model
runs), smoothed and normalised as the evaluation asks."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.groups import GroupBy, group_keys, parse_group_by
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.modes import (
    DEFAULT_CLIP,
    PAPER_SOURCE,
    SOURCE_FALLBACK,
    normalize_by_group,
    smooth_eps_prime,
)
from cornermine.corpus.read import read_frames
from cornermine.corpus.registry import MODES
from cornermine.evaluation.config import EvalConfig

log = logging.getLogger(__name__)

# (name, stored column): the ingredients of the paper's eps, one at a time.
ABLATIONS: tuple[tuple[str, str], ...] = (
    ("D_MSE", "mse"),
    ("D_MSE, blurred", "mse_blur"),
    ("mask only", "sse_rel"),
    ("mask + blur", "sse_rel_blur"),
    ("mask + row weight", "eps_prime_noblur"),
    ("full eps (mask + row weight + blur)", "eps_prime"),
    ("full eps, exposure change removed", "eps_prime_exposure"),
    ("full eps, soft relevance", "eps_prime_soft"),
    ("full eps, temporally consistent relevance", "eps_prime_consistent"),
    ("full eps, --ignore-mask removed", "eps_prime_ignore"),
    ("full eps, ignore mask + automatic static pixels removed", "eps_prime_auto_ignore"),
    ("combined: exposure + soft consistent relevance + ignored", "eps_prime_combined"),
    ("exposure removed, occlusion-aware flow prediction", "eps_prime_splat"),
    ("semantic prediction error (flow-carried class map vs this one)", "sem_js"),
    ("objects: the most unpredictable tracked road user", "obj_max"),
    ("objects: summed over the tracked road users", "obj_sum"),
    ("ego-motion shock (camera jolt)", "ego_shock"),
    ("feature-space prediction error (encoder features)", "feat_err"),
    ("combined: robust z of pixel + objects/2 + semantic/2", "eps_fused"),
    ("ego vehicle's sudden stop", "ego_stop"),
    ("default ranking: robust z of eps + the ego vehicle's sudden stop", "eps_ego"),
)
ABLATE_SMOOTH_S = 0.5  # smoothing of the extra ablation row when none is configured

# The pure per-group arithmetic lives in :mod:`cornermine.corpus.groups`; the benches call it by this name.
minmax_by_video = normalize_by_group


def load_frames(out: Path, only: set[str] | None = None) -> tuple[pd.DataFrame, CorpusMeta]:
    """The corpus' per-frame score columns, sorted by video then frame, and its metadata.
    A corpus built by an older version lacks later ablation columns: they are NaN."""
    return read_frames(out, ["time_s", *dict.fromkeys(c for _, c in ABLATIONS)], only)


def smooth_by_video(df: pd.DataFrame, column: str, seconds: float) -> np.ndarray:
    """Causal moving average of ``df[column]`` within each video (df sorted by video, frame)."""
    out = np.empty(len(df))
    for _, idx in df.groupby("video_id", sort=False).indices.items():
        out[idx] = smooth_eps_prime(df[column].to_numpy()[idx], df["time_s"].to_numpy()[idx], seconds)
    return out


@dataclass(frozen=True)
class Scored:
    """One way of scoring the frames of a :func:`load_frames` table."""

    name: str
    column: str
    smooth_s: float
    values: np.ndarray  # (N,) normalised, NaN where unscored


def score_rows(df: pd.DataFrame, cfg: EvalConfig, meta: CorpusMeta) -> list[Scored]:
    """The main score first, then (with ``ablate``) every ablation row, each min-max
    normalised per ``cfg.normalize`` within the groups of :func:`eval_group_by`.
    df: from :func:`load_frames`."""
    groups = frame_groups(df, meta, eval_group_by(cfg, meta))
    clip = cfg.clip if cfg.clip is not None else DEFAULT_CLIP  # read by the quantile modes only

    def make(name: str, column: str, smooth: float) -> Scored:
        raw = smooth_by_video(df, column, smooth) if smooth > 0 else df[column].to_numpy(np.float64)
        return Scored(name, column, smooth, normalize_by_group(raw, groups, cfg.normalize, clip))

    names = dict((c, n) for n, c in ABLATIONS)
    source = main_source(df, cfg, meta)
    short = "full eps" if source == "eps_prime" else names[source]
    main_name = names[source] if cfg.smooth == 0 else f"{short}, smoothed {cfg.smooth:g} s"
    main = make(main_name, source, cfg.smooth)
    if not cfg.ablate:
        return [main]
    scored = np.isfinite(df["eps_prime"].to_numpy(np.float64))
    ablations = []
    for n, c in ABLATIONS:
        if not np.isfinite(df[c].to_numpy(np.float64)[scored]).all():
            log.warning("ablation %r left out: column %s is missing for videos scanned by an "
                        "older cornermine (rescan them to add it) or by a predictor that does not "
                        "compute it", n, c)
            continue
        ablations.append((n, c))
    rows = [main if (c == source and cfg.smooth == 0) else make(n, c, 0.0) for n, c in ablations]
    s = cfg.smooth or meta.settings.smooth or ABLATE_SMOOTH_S
    rows.append(main if (s == cfg.smooth and source == "eps_prime")
                else make(f"full eps, smoothed {s:g} s", "eps_prime", s))
    return [main] + rows


def eval_group_by(cfg: EvalConfig, meta: CorpusMeta) -> GroupBy:
    """``cfg.group_by``, else the corpus' (where ``cfg.normalize`` groups), else per video."""
    if cfg.group_by is not None:
        return parse_group_by(cfg.group_by)
    stored = meta.settings.group_by
    return parse_group_by(stored) if MODES[cfg.normalize].grouped else GroupBy()


def frame_groups(df: pd.DataFrame, meta: CorpusMeta, spec: GroupBy) -> np.ndarray:
    """(N,) group key of each frame of ``df``, from the corpus' video records."""
    video = df["video_id"].to_numpy()
    if spec.per_video:
        return video
    keys = dict(zip((v.video_id for v in meta.videos), group_keys(spec, meta.videos)))
    return df["video_id"].map(keys).to_numpy(dtype=object)


def main_source(df: pd.DataFrame, cfg: EvalConfig, meta: CorpusMeta) -> str:
    """The stored column the main score normalises: ``cfg.eps_source``, else the corpus' (the
    paper's eps' for a corpus written before it was recorded); along SOURCE_FALLBACK where
    older tables lack it (with a warning)."""
    source = cfg.eps_source or meta.settings.eps_source
    scored = np.isfinite(df["eps_prime"].to_numpy(np.float64))
    while source != PAPER_SOURCE and (source not in df or not np.isfinite(
            df[source].to_numpy(np.float64)[scored]).all()):
        fallback = SOURCE_FALLBACK.get(source, PAPER_SOURCE)
        log.warning("column %s is missing for some videos (scanned by an older cornermine, or "
                    "by a predictor that does not compute it); the main score is %s", source,
                    fallback)
        source = fallback
    return source
