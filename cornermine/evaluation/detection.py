"""Detection quality against labels: frame-level ROC AUC / AP, FAR / FRR at theta,
theta at a target FAR, the event view (is each labelled video's best frame inside a
labelled event; recall and precision of the top-k events), and ablations.

The metric functions at the top are pure (arrays in, numbers out). A frame is
*flagged* at theta when ``score > theta`` (strictly), the same rule as
``cornermine export --threshold``, so a theta chosen here on validation data
selects exactly the frames it was measured on:

* FAR(theta) = fraction of negative frames with score > theta;
* FRR(theta) = fraction of positive frames with score <= theta.

ROC AUC and average precision come from scikit-learn (``roc_auc_score``,
``average_precision_score``, ``roc_curve``); both depend only on the ranking,
so for ``normalize="corpus"`` they equal those of the raw eps'. Per-video
normalisation changes the ranking across videos, and so do the numbers.
:func:`evaluate` reads the corpus of OUT (no model runs) and composes them.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.events import Selection, select, video_events
from cornermine.corpus.groups import (
    DEFAULT_GROUP_BY,
    GROUPED_MODES,
    GroupBy,
    check_group_by,
    group_keys,
    parse_group_by,
)
from cornermine.corpus.modes import (
    DEFAULT_CLIP,
    DEFAULT_NORMALIZE,
    DEFAULT_SMOOTH,
    DEFAULT_SOURCE,
    PAPER_SOURCE,
    SOURCE_FALLBACK,
    CorpusSettings,
    check_mode,
    check_source,
    normalize_by_group,
    normalize_name,
    not_the_papers,
    smooth_eps_prime,
)
from cornermine.corpus.read import read_frames
from cornermine.errors import StoreError, UsageError
from cornermine.evaluation.labels import (
    Labels,
    load_labels,
    video_truth,
    videos_from_meta,
)
from cornermine.progress import Progress
from cornermine.store.layout import prepare_dest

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
)
# The spacing of the event view's top-k events without --top (its k is then the number of
# labelled events): the Selection defaults, as export --top uses them.
DEFAULT_SPACING = Selection(top=1)
ABLATE_SMOOTH_S = 0.5  # smoothing of the extra ablation row when none is configured


# --- pure metrics --------------------------------------------------------------

def _xy(scores: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, t = np.asarray(scores, dtype=np.float64), np.asarray(y, dtype=bool)
    if s.shape != t.shape or s.ndim != 1:
        raise ValueError(f"scores and labels must be (N,) arrays, got {s.shape} and {t.shape}")
    return s, t


def roc_auc(scores: np.ndarray, y: np.ndarray) -> float:
    """Frame-level ROC AUC; NaN when only one class is present."""
    from sklearn.metrics import roc_auc_score

    s, t = _xy(scores, y)
    if t.all() or not t.any():
        return math.nan
    return float(roc_auc_score(t, s))


def average_precision(scores: np.ndarray, y: np.ndarray) -> float:
    """Frame-level average precision (area under the precision-recall steps); NaN
    without positives."""
    from sklearn.metrics import average_precision_score

    s, t = _xy(scores, y)
    if not t.any():
        return math.nan
    return float(average_precision_score(t, s))


def far_frr(scores: np.ndarray, y: np.ndarray, theta: float) -> tuple[float, float]:
    """(FAR, FRR) at ``theta``: negatives with score > theta, positives with score <= theta.

    Each is NaN when its class is empty.
    """
    s, t = _xy(scores, y)
    neg, pos = s[~t], s[t]
    far = float(np.mean(neg > theta)) if len(neg) else math.nan
    frr = float(np.mean(pos <= theta)) if len(pos) else math.nan
    return far, frr


@dataclass(frozen=True)
class OperatingPoint:
    """A threshold and the FAR and FRR it gives (fractions of frames)."""

    theta: float
    far: float
    frr: float


def theta_at_far(scores: np.ndarray, y: np.ndarray, target_far: float) -> OperatingPoint:
    """The smallest theta whose FAR does not exceed ``target_far``.

    With m = floor(target_far * n_negative), that is the (m+1)-th largest
    negative score: at most m negatives lie strictly above it, and any smaller
    theta lets m+1 through. Being the smallest such theta, it has the lowest
    FRR. With m >= n_negative every theta works, and the lowest score is used.
    """
    s, t = _xy(scores, y)
    if not (0.0 <= target_far < 1.0):
        raise UsageError(f"--target-far must lie in [0, 1), got {target_far}")
    neg = np.sort(s[~t])[::-1]
    if not len(neg):
        return OperatingPoint(math.nan, math.nan, math.nan)
    m = int(math.floor(target_far * len(neg) + 1e-9))
    theta = float(neg[m]) if m < len(neg) else float(s.min())
    return OperatingPoint(theta, *far_frr(s, t, theta))


def event_hits(labelled: list[tuple[str, int, int]], peaks: list[tuple[str, int]]) -> tuple[int, int]:
    """(labelled events with a detected peak inside, detected peaks inside a labelled event).

    labelled: (video_id, start_frame, end_frame), both frames included.
    peaks: (video_id, peak_frame) of the detected events.
    """
    hit_events = sum(any(v == pv and a <= pf <= b for pv, pf in peaks) for v, a, b in labelled)
    hit_peaks = sum(any(v == pv and a <= pf <= b for v, a, b in labelled) for pv, pf in peaks)
    return hit_events, hit_peaks


def best_frames(video_ids: np.ndarray, frames: np.ndarray, scores: np.ndarray) -> dict:
    """{video_id: its best frame}: the frame of the highest finite score, the earliest
    frame among equal highest scores (the one ``export --top 1 --per-video-max 1`` takes).

    video_ids, frames, scores: (N,) aligned, in any order; NaN scores are never best,
    and a video without a finite score is absent.
    """
    v, f = np.asarray(video_ids), np.asarray(frames)
    s = np.asarray(scores, dtype=np.float64)
    ok = np.isfinite(s)
    if not ok.any():
        return {}
    v, f, s = v[ok], f[ok], s[ok]
    names, code = np.unique(v, return_inverse=True)
    order = np.lexsort((f, -s, code))  # by video, then score descending, then frame
    first = order[np.unique(code[order], return_index=True)[1]]
    ids = names.tolist()  # plain str, not numpy scalars
    return {ids[code[i]]: int(f[i]) for i in first}


def best_frame_hits(video_ids: np.ndarray, frames: np.ndarray, scores: np.ndarray,
                    labelled: list[tuple[str, int, int]]) -> tuple[int, int]:
    """(videos whose best frame lies inside one of their labelled events, videos that hold
    a labelled event and a finite score): what a curator sees opening each video's top frame.

    video_ids, frames, scores: (N,) as in :func:`best_frames`; labelled: (video_id,
    start_frame, end_frame), both frames included. A video counts once, however many
    labelled events it holds.
    """
    best = best_frames(video_ids, frames, scores)
    videos = {v for v, _, _ in labelled if v in best}
    hits = sum(any(v == lv and a <= best[v] <= b for lv, a, b in labelled) for v in videos)
    return hits, len(videos)


def top_events(video_ids: np.ndarray, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
               sel: Selection) -> list[tuple[str, int]]:
    """(video_id, peak_frame) of the events ``sel`` picks over all videos, best first,
    as ``cornermine export`` picks them. Arrays (N,) aligned; times in seconds; NaN
    scores are never selected."""
    v = np.asarray(video_ids)
    f, t, s = np.asarray(frames), np.asarray(times, dtype=np.float64), np.asarray(scores, dtype=np.float64)
    names, code = np.unique(v, return_inverse=True)
    rows = np.split(np.argsort(code, kind="stable"), np.cumsum(np.bincount(code))[:-1])
    per_video = (video_events(vid, f[i], t[i], s[i], sel) for vid, i in zip(names.tolist(), rows))
    return [(e.video_id, e.peak_frame) for e in select(per_video, sel)]


@dataclass(frozen=True)
class EventView:
    """The event-level figures of one score. ``top``: the k of the top-k events (None: none
    were selected, as without labelled events); counts are numbers of events or videos."""

    n_events: int  # labelled events
    best_frame_hits: int  # videos whose best frame lies in one of their labelled events
    best_frame_videos: int  # videos holding a labelled event
    top: int | None
    events_recalled: int | None  # labelled events holding the peak of a top-k event
    peaks_in_event: int | None  # top-k events whose peak lies in a labelled event
    n_peaks: int | None  # top-k events selected (fewer than k when the videos run out)
    peaks: tuple[tuple[str, int], ...] = field(default=(), compare=False)  # (video_id, peak_frame)

    @property
    def best_frame_share(self) -> float:
        return self.best_frame_hits / self.best_frame_videos if self.best_frame_videos else math.nan

    @property
    def recall(self) -> float | None:
        if self.top is None:
            return None
        return self.events_recalled / self.n_events if self.n_events else math.nan

    @property
    def precision(self) -> float | None:
        if self.top is None:
            return None
        return self.peaks_in_event / self.n_peaks if self.n_peaks else math.nan


def event_view(video_ids: np.ndarray, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
               labelled: list[tuple[str, int, int]], sel: Selection | None) -> EventView:
    """Best frame per video and top-k recall / precision of one score (arrays (N,) aligned,
    times in seconds). ``sel``: the top-k selection; None takes k = the number of labelled
    events with the :class:`Selection` defaults (no events then, without labelled events)."""
    hits, videos = best_frame_hits(video_ids, frames, scores, labelled)
    if sel is None and labelled:
        sel = Selection(top=len(labelled))
    if sel is None:
        return EventView(len(labelled), hits, videos, None, None, None, None)
    peaks = top_events(video_ids, frames, times, scores, sel)
    recalled, inside = event_hits(labelled, peaks)
    return EventView(len(labelled), hits, videos, sel.top, recalled, inside, len(peaks), tuple(peaks))


# The pure per-group arithmetic lives in :mod:`cornermine.corpus.groups`; the benches call it by this name.
minmax_by_video = normalize_by_group


# --- the evaluate API ----------------------------------------------------------

@dataclass(frozen=True)
class EvalConfig:
    """How to evaluate. ``smooth`` and ``min_gap`` in seconds; ``theta`` and
    ``target_far`` on the normalised score in [0, 1]. ``eps_source``: the stored column
    the main score normalises (None: the corpus' ``eps_source``, else the default).
    ``group_by``: what "per video" means in the per-video modes (:mod:`cornermine.corpus.groups`;
    None: the corpus' ``group_by`` where the mode groups, else ``video``).
    ``selection``: the top-k events of the event view; None takes k = the number of
    labelled events, spaced by ``spacing`` (its ``min_gap``, ``per_video_max`` and
    ``extent``; its ``top`` is replaced)."""

    unit: str | None = None
    normalize: str = DEFAULT_NORMALIZE
    clip: float = DEFAULT_CLIP
    smooth: float = DEFAULT_SMOOTH
    theta: float | None = None
    target_far: float = 0.05
    selection: Selection | None = None
    ablate: bool = False
    only_labelled: bool = False
    eps_source: str | None = None
    group_by: str | None = None
    spacing: Selection = DEFAULT_SPACING

    def __post_init__(self) -> None:
        check_mode(self.normalize)
        if self.group_by is not None:
            object.__setattr__(self, "group_by", str(check_group_by(self.group_by, self.normalize)))
        if self.eps_source is not None:
            check_source(self.eps_source)
        if not (0.0 < self.clip <= 100.0):
            raise UsageError(f"--clip must be a percentile in (0, 100], got {self.clip:g}")
        if not (math.isfinite(self.smooth) and self.smooth >= 0):
            raise UsageError(f"--smooth must be >= 0 seconds, got {self.smooth}")
        if self.theta is not None and not (0.0 <= self.theta <= 1.0):
            raise UsageError(f"--theta must lie in [0, 1], got {self.theta}")
        if not (0.0 <= self.target_far < 1.0):
            raise UsageError(f"--target-far must lie in [0, 1), got {self.target_far}")
        if self.selection is not None and self.selection.top is None:
            raise UsageError("evaluate measures event recall at a --top K budget, not at a threshold")
        if self.spacing.top is None:
            raise UsageError("evaluate spaces its top-k events as --top does, not as a threshold")

    def event_selection(self, n_events: int) -> Selection | None:
        """The top-k selection of the event view: ``selection``, else k = ``n_events``
        (None without labelled events)."""
        if self.selection is not None:
            return self.selection
        return dataclasses.replace(self.spacing, top=n_events) if n_events else None


@dataclass
class ScoreRow:
    """Metrics of one way of scoring the frames: frame-level AUC / AP / FRR, and the event
    view (:class:`EventView`; None without labelled events)."""

    name: str
    column: str
    smooth_s: float
    auc: float
    ap: float
    frr_at_target_far: float
    event_recall: float | None = None
    events_recalled: int | None = None
    event_precision: float | None = None
    best_frame_hits: int | None = None
    best_frame_videos: int | None = None
    best_frame_share: float | None = None


@dataclass
class EvalReport:
    """Everything ``cornermine evaluate`` reports; :meth:`to_dict` is its JSON."""

    out: str
    labels: dict
    normalize: str
    score: str
    smooth_s: float
    n_videos: int
    n_frames: int
    n_positive: int
    n_negative: int
    n_excluded_null: int
    auc: float
    ap: float
    theta: float | None
    far: float | None
    frr: float | None
    target_far: float
    at_target_far: dict
    top: int | None  # --top as given (None: k is the number of labelled events, see event_top)
    min_gap_s: float | None
    n_events: int
    events_recalled: int | None
    event_recall: float | None
    event_precision: float | None
    ablation: list[ScoreRow] = field(default_factory=list)
    plots: list[str] = field(default_factory=list)
    eps_source: str = DEFAULT_SOURCE
    not_the_papers: list[str] = field(default_factory=list)  # main-score settings unlike the paper's
    group_by: str = DEFAULT_GROUP_BY  # what "per video" meant (``--group-by``)
    event_top: int | None = None  # the k of the top-k events measured (--top, else n_events)
    best_frame_hits: int | None = None  # videos whose best frame lies in a labelled event
    best_frame_videos: int | None = None  # videos holding a labelled event
    best_frame_share: float | None = None

    def to_dict(self) -> dict:
        return _json_safe(asdict(self))


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def load_frames(out: Path, only: set[str] | None = None) -> tuple[pd.DataFrame, dict]:
    """The corpus' per-frame score columns, sorted by video then frame, and its metadata.
    A corpus built by an older version lacks later ablation columns: they are NaN."""
    return read_frames(out, ["time_s", *dict.fromkeys(c for _, c in ABLATIONS)], only)


def smooth_by_video(df: pd.DataFrame, column: str, seconds: float) -> np.ndarray:
    """Causal moving average of ``df[column]`` within each video (df sorted by video, frame)."""
    out = np.empty(len(df))
    for _, idx in df.groupby("video_id", sort=False).indices.items():
        out[idx] = smooth_eps_prime(df[column].to_numpy()[idx], df["time_s"].to_numpy()[idx], seconds)
    return out


def truth(df: pd.DataFrame, labels: Labels) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """(N,) bool frame truth aligned with df, and the labelled events (video_id, start, end)."""
    y = np.zeros(len(df), dtype=bool)
    events = []
    for vid, idx in df.groupby("video_id", sort=False).indices.items():
        vt = video_truth(labels, vid, df["frame"].to_numpy()[idx], df["time_s"].to_numpy()[idx])
        y[idx] = vt.y
        events += [(vid, a, b) for a, b in vt.events]
    return y, events


def score_events(df: pd.DataFrame, score: np.ndarray, keep: np.ndarray, events: list,
                 sel: Selection | None) -> EventView:
    """The event view of one score of a :func:`load_frames` table, on the frames ``keep``."""
    return event_view(df["video_id"].to_numpy(), df["frame"].to_numpy(), df["time_s"].to_numpy(),
                      np.where(keep, score, np.nan), events, sel)


@dataclass(frozen=True)
class Scored:
    """One way of scoring the frames of a :func:`load_frames` table."""

    name: str
    column: str
    smooth_s: float
    values: np.ndarray  # (N,) normalised, NaN where unscored


def score_rows(df: pd.DataFrame, cfg: EvalConfig, meta: dict) -> list[Scored]:
    """The main score first, then (with ``ablate``) every ablation row, each min-max
    normalised per ``cfg.normalize`` within the groups of :func:`eval_group_by`.
    df: from :func:`load_frames`."""
    groups = frame_groups(df, meta, eval_group_by(cfg, meta))

    def make(name: str, column: str, smooth: float) -> Scored:
        raw = smooth_by_video(df, column, smooth) if smooth > 0 else df[column].to_numpy(np.float64)
        return Scored(name, column, smooth, normalize_by_group(raw, groups, cfg.normalize, cfg.clip))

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
    s = cfg.smooth or CorpusSettings.of(meta).smooth or ABLATE_SMOOTH_S
    rows.append(main if (s == cfg.smooth and source == "eps_prime")
                else make(f"full eps, smoothed {s:g} s", "eps_prime", s))
    return [main] + rows


def eval_group_by(cfg: EvalConfig, meta: dict) -> GroupBy:
    """``cfg.group_by``, else the corpus' (where ``cfg.normalize`` groups), else per video."""
    if cfg.group_by is not None:
        return parse_group_by(cfg.group_by)
    stored = CorpusSettings.of(meta).group_by
    return parse_group_by(stored) if cfg.normalize in GROUPED_MODES else GroupBy()


def frame_groups(df: pd.DataFrame, meta: dict, spec: GroupBy) -> np.ndarray:
    """(N,) group key of each frame of ``df``, from the corpus' video records."""
    video = df["video_id"].to_numpy()
    if spec.per_video:
        return video
    videos = meta.get("videos", [])
    keys = dict(zip((v["video_id"] for v in videos), group_keys(spec, videos)))
    return df["video_id"].map(keys).to_numpy(dtype=object)


def main_source(df: pd.DataFrame, cfg: EvalConfig, meta: dict) -> str:
    """The stored column the main score normalises: ``cfg.eps_source``, else the corpus' (the
    paper's eps' for a corpus written before it was recorded); along SOURCE_FALLBACK where
    older tables lack it (with a warning)."""
    source = cfg.eps_source or CorpusSettings.of(meta).eps_source
    scored = np.isfinite(df["eps_prime"].to_numpy(np.float64))
    while source != PAPER_SOURCE and (source not in df or not np.isfinite(
            df[source].to_numpy(np.float64)[scored]).all()):
        fallback = SOURCE_FALLBACK.get(source, PAPER_SOURCE)
        log.warning("column %s is missing for some videos (scanned by an older cornermine, or "
                    "by a predictor that does not compute it); the main score is %s", source,
                    fallback)
        source = fallback
    return source


def _row_metrics(r: Scored, y: np.ndarray, keep: np.ndarray, cfg: EvalConfig, df: pd.DataFrame,
                 events: list) -> ScoreRow:
    s, t = r.values[keep], y[keep]
    row = ScoreRow(r.name, r.column, r.smooth_s, roc_auc(s, t), average_precision(s, t),
                   theta_at_far(s, t, cfg.target_far).frr)
    if events:
        ev = score_events(df, r.values, keep, events, cfg.event_selection(len(events)))
        row.event_recall, row.events_recalled, row.event_precision = ev.recall, ev.events_recalled, ev.precision
        row.best_frame_hits, row.best_frame_videos = ev.best_frame_hits, ev.best_frame_videos
        row.best_frame_share = ev.best_frame_share
    return row


def _scored_events(events: list, df: pd.DataFrame, keep: np.ndarray) -> list:
    """The labelled events that contain at least one scored frame."""
    scored = set(zip(df["video_id"].to_numpy()[keep], df["frame"].to_numpy()[keep]))
    out = [e for e in events if any((e[0], f) in scored for f in range(e[1], e[2] + 1))]
    if len(out) < len(events):
        log.warning("%d labelled event(s) lie wholly in frames without a score (the first "
                    "--history frames of a video) and are left out", len(events) - len(out))
    return out


def evaluate(out: str | Path, labels_path: str | Path, cfg: EvalConfig | None = None, *,
             plot_dir: str | Path | None = None, progress: bool = False) -> EvalReport:
    """Score the frames of OUT's corpus against the labels in ``labels_path``.

    Frames without a score (the first ``history`` of each video) are left out
    and counted. Videos of the scan that no label names count as all negative,
    unless ``cfg.only_labelled``. ``plot_dir`` gets ROC and timeline PNGs.
    ``progress`` draws a bar over the ablation scores; without it each is logged (INFO).
    """
    cfg = cfg or EvalConfig()
    df, meta = load_frames(Path(out))
    labels = load_labels(labels_path, videos_from_meta(meta), cfg.unit)
    if plot_dir is not None:  # marked, so that a scan never takes the PNGs for a video
        prepare_dest(plot_dir, "plots", "--plot")
    group_by = str(eval_group_by(cfg, meta))
    rows = score_rows(df, cfg, meta)
    y, events = truth(df, labels)
    in_scope = df["video_id"].isin(labels.video_ids).to_numpy() if cfg.only_labelled else np.ones(len(df), bool)
    keep = in_scope & np.all([np.isfinite(r.values) for r in rows], axis=0)
    if not keep.any():
        raise StoreError(f"{out}: no scored frame to evaluate")
    scope_ids = set(df["video_id"][in_scope])
    events = _scored_events([e for e in events if e[0] in scope_ids], df, keep)
    main = rows[0]
    s, t = main.values[keep], y[keep]
    at = theta_at_far(s, t, cfg.target_far)
    far, frr = far_frr(s, t, cfg.theta) if cfg.theta is not None else (None, None)
    score_name = "eps_smooth" if cfg.smooth > 0 else "eps"
    with Progress(len(rows) - 1, "ablation", "score", bar=progress,
                  event="score_evaluated") as tracker:
        ablation = []
        for r in rows[1:]:
            ablation.append(_row_metrics(r, y, keep, cfg, df, events))
            tracker.done(r.name)
    top = cfg.selection.top if cfg.selection is not None else None
    sel = cfg.event_selection(len(events))
    ev = score_events(df, main.values, keep, events, sel)
    peaks = list(ev.peaks)
    report = EvalReport(
        out=str(out), labels={"path": str(labels_path), "form": labels.form, "rows": len(labels.table)},
        normalize=normalize_name(cfg.normalize, cfg.clip, group_by), group_by=group_by, score=score_name,
        smooth_s=cfg.smooth, eps_source=main.column,
        not_the_papers=not_the_papers(main.column, cfg.normalize, cfg.smooth, cfg.clip, group_by),
        n_videos=int(df["video_id"][in_scope].nunique()), n_frames=int(keep.sum()),
        n_positive=int(t.sum()), n_negative=int((~t).sum()), n_excluded_null=int((in_scope & ~keep).sum()),
        auc=roc_auc(s, t), ap=average_precision(s, t), theta=cfg.theta, far=far, frr=frr,
        target_far=cfg.target_far, at_target_far=asdict(at), top=top,
        min_gap_s=sel.min_gap if sel is not None else None, event_top=sel.top if sel is not None else None,
        n_events=len(events), events_recalled=ev.events_recalled, event_recall=ev.recall,
        event_precision=ev.precision, best_frame_hits=ev.best_frame_hits if events else None,
        best_frame_videos=ev.best_frame_videos if events else None,
        best_frame_share=ev.best_frame_share if events else None,
        ablation=ablation,
    )
    if plot_dir is not None:
        from cornermine.evaluation.plots import write_plots

        plots = write_plots(Path(plot_dir), df, y, keep, rows, events, peaks, report, meta)
        report.plots = [str(p) for p in plots]
    return report
