"""Detection quality against labels: :func:`evaluate` reads the corpus of OUT (no model
runs), scores its frames (:mod:`~cornermine.evaluation.ablations`), and composes the
frame-level metrics (:mod:`~cornermine.evaluation.metrics`: ROC AUC / AP, FAR / FRR at
theta, theta at a target FAR) with the event view (:mod:`~cornermine.evaluation.event_view`)
into one :class:`EvalReport`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.events import Selection, threshold_problem
from cornermine.corpus.groups import DEFAULT_GROUP_BY
from cornermine.corpus.modes import DEFAULT_SOURCE, normalize_name, not_the_papers
from cornermine.errors import StoreError
from cornermine.evaluation.ablations import Scored, eval_group_by, load_frames, score_rows
from cornermine.evaluation.config import EvalConfig
from cornermine.evaluation.event_view import EventView, event_view
from cornermine.evaluation.labels import Labels, load_labels
from cornermine.evaluation.matching import videos_from_meta
from cornermine.evaluation.metrics import average_precision, far_frr, roc_auc, theta_at_far
from cornermine.evaluation.truth import video_truth
from cornermine.progress import Progress
from cornermine.store.layout import prepare_dest

log = logging.getLogger(__name__)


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
    event_top: int | None = None  # the k of the top-k events measured and export would cut
    # (--top, else n_events; fewer where fewer events exist)
    best_frame_hits: int | None = None  # videos whose best frame lies in a labelled event
    best_frame_videos: int | None = None  # videos holding a labelled event
    best_frame_share: float | None = None
    notes: list[str] = field(default_factory=list)  # what the figures alone do not say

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
    notes = []
    if math.isfinite(at.theta) and threshold_problem(at.theta):
        # export --threshold cannot take it: report none rather than one export refuses
        notes.append(f"no theta that export --threshold takes (0 < theta < 1) gives FAR <= {cfg.target_far:g}; "
                     f"only theta {at.theta:g} does, which flags {'no' if at.theta >= 1 else 'every'} frame")
        at = dataclasses.replace(at, theta=math.nan)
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
    event_top = None if sel is None or sel.top is None else min(sel.top, len(peaks))  # the K export would cut
    if top is not None and event_top is not None and event_top < top:
        notes.append(f"only {event_top} event(s) exist, fewer than --top {top}")
    report = EvalReport(
        out=str(out), labels={"path": str(labels_path), "form": labels.form, "rows": len(labels.table)},
        normalize=normalize_name(cfg.normalize, cfg.clip, group_by), group_by=group_by, score=score_name,
        smooth_s=cfg.smooth, eps_source=main.column,
        not_the_papers=not_the_papers(main.column, cfg.normalize, cfg.smooth, cfg.clip, group_by),
        n_videos=int(df["video_id"][in_scope].nunique()), n_frames=int(keep.sum()),
        n_positive=int(t.sum()), n_negative=int((~t).sum()), n_excluded_null=int((in_scope & ~keep).sum()),
        auc=roc_auc(s, t), ap=average_precision(s, t), theta=cfg.theta, far=far, frr=frr,
        target_far=cfg.target_far, at_target_far=asdict(at), top=top,
        min_gap_s=sel.min_gap if sel is not None else None, event_top=event_top,
        n_events=len(events), events_recalled=ev.events_recalled, event_recall=ev.recall,
        event_precision=ev.precision, best_frame_hits=ev.best_frame_hits if events else None,
        best_frame_videos=ev.best_frame_videos if events else None,
        best_frame_share=ev.best_frame_share if events else None,
        ablation=ablation, notes=notes,
    )
    if plot_dir is not None:
        from cornermine.evaluation.plots import write_plots

        plots = write_plots(Path(plot_dir), df, y, keep, rows, events, peaks, report, meta)
        report.plots = [str(p) for p in plots]
    return report
