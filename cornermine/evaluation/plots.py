"""PNG plots for ``cornermine evaluate --plot DIR`` (matplotlib, headless Agg).

``roc.png``: the ROC curve of the main score and of every ablation row.
``timeline_NN_<video_id>.png``: per video, the score over time with the
labelled spans shaded, the threshold, and the peaks of the top-k events.
Every file is written to a temporary name and renamed into place.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.meta import CorpusMeta
from cornermine.store.files import atomic_file
from cornermine.store.layout import ROC_PLOT, timeline_plot_name

MAX_TIMELINES = 12  # videos with labels first, then the others


def _figure(**kw):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt, plt.subplots(**kw)


def _save(plt, fig, path: Path) -> Path:
    try:
        with atomic_file(path) as tmp:
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def roc_plot(path: Path, rows, y: np.ndarray, keep: np.ndarray, normalize: str) -> Path:
    """ROC curves of ``rows`` (objects with ``name`` and ``values``) on the kept frames."""
    from sklearn.metrics import roc_auc_score, roc_curve

    plt, (fig, ax) = _figure(figsize=(6, 5))
    t = y[keep]
    seen = set()
    for i, r in enumerate(rows):
        if r.name in seen or t.all() or not t.any():
            continue
        seen.add(r.name)
        fpr, tpr, _ = roc_curve(t, r.values[keep])
        ax.plot(fpr, tpr, lw=2.2 if i == 0 else 1.0,
                label=f"{r.name} (AUC {roc_auc_score(t, r.values[keep]):.3f})")
    ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
    ax.set(xlabel="false acceptance rate (FAR)", ylabel="1 - false rejection rate (1 - FRR)",
           title=f"frame-level ROC, normalised per {normalize}", xlim=(0, 1), ylim=(0, 1.01))
    ax.legend(loc="lower right", fontsize=7)
    return _save(plt, fig, path)


def timeline_plot(path: Path, title: str, time_s: np.ndarray, score: np.ndarray, score_name: str,
                  spans: list[tuple[float, float]], theta: float | None, peaks: list[float]) -> Path:
    """Score over time (s) with labelled spans (start_s, end_s) shaded."""
    plt, (fig, ax) = _figure(figsize=(9, 3))
    for i, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="tab:red", alpha=0.2, lw=0, label="labelled" if i == 0 else None)
    ax.plot(time_s, score, color="tab:blue", lw=1.2, label=score_name)
    if theta is not None and np.isfinite(theta):
        ax.axhline(theta, color="black", ls="--", lw=0.8, label=f"theta {theta:.3g}")
    if peaks:
        ax.plot(peaks, np.interp(peaks, time_s, np.nan_to_num(score)), "v", color="tab:orange",
                label="top-k event peaks")
    ax.set(xlabel="time (s)", ylabel=score_name, title=title, ylim=(-0.02, 1.05))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    return _save(plt, fig, path)


def write_plots(dest: Path, df: pd.DataFrame, y: np.ndarray, keep: np.ndarray, rows, events,
                peaks: list[tuple[str, int]], report, meta: CorpusMeta) -> list[Path]:
    """roc.png and up to MAX_TIMELINES timeline PNGs in ``dest``; returns their paths.

    events: labelled (video_id, start_frame, end_frame); peaks: (video_id, peak_frame).
    """
    dest.mkdir(parents=True, exist_ok=True)
    written = [roc_plot(dest / ROC_PLOT, rows, y, keep, report.normalize)]
    rel = {v.video_id: v.rel_path for v in meta.videos}
    fps = {v.video_id: float(v.source.fps) for v in meta.videos}
    main = np.where(keep, rows[0].values, np.nan)
    groups = {v: idx for v, idx in df.groupby("video_id", sort=False).indices.items() if keep[idx].any()}
    labelled = [v for v in groups if any(e[0] == v for e in events)]
    order = labelled + [v for v in groups if v not in labelled]
    theta = report.theta if report.theta is not None else report.at_target_far["theta"]
    for n, vid in enumerate(order[:MAX_TIMELINES]):
        idx = groups[vid]
        frames, times = df["frame"].to_numpy()[idx], df["time_s"].to_numpy()[idx]
        f2t = dict(zip(frames.tolist(), times.tolist()))
        spans = [(f2t[a], f2t[b] + 1.0 / fps[vid]) for v, a, b in events if v == vid]
        pk = [f2t[f] for v, f in peaks if v == vid]
        written.append(timeline_plot(dest / timeline_plot_name(n, vid), rel.get(vid, vid), times,
                                     main[idx], f"{report.score} ({report.normalize})", spans, theta, pk))
    return written
