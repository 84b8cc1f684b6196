"""AUC tables of the synthetic corner-case bench (``synthetic_corner_cases.py``).

Every stored score column that ``evaluate --ablate`` knows (its ABLATIONS list,
so columns added there appear here without a change), unsmoothed and causally
smoothed over a few windows, under each normalisation mode, against each kind
of negative frame alone. Records are long-form dicts
``{seed, normalize, column, name, smooth_s, negative, auc}``; the tables
aggregate them over seeds as mean, standard deviation, min and max.

``robust per source`` is ``robust`` with one median/MAD per *source* instead of per
clip: each real video (its stretches ``<stem>_c<k>.mp4`` together, with or without
the hood) and each synthetic camera, as ``normalize --group-by`` groups an archive
by camera.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from cornermine.evaluation import detection as _ev

ABLATIONS = _ev.ABLATIONS
SOURCE_MODE = "robust per source"  # robust, one median/MAD per source (clip_source)
NORMALIZE_MODES = ("corpus", "video", "robust", SOURCE_MODE)
SMOOTH_WINDOWS = (0.0, 0.08, 0.12, 0.25, 0.5, 1.0)  # seconds of causal moving average (2, 3, 6, 13, 25 frames at 25 fps)
PAPER_COLUMN = "eps_prime"
BASELINE_COLUMN = "mse"


def clip_source(clip: str) -> str:
    """The source of a clip: the real video it was cut from (``<stem>_c<k>.mp4``) or its camera."""
    return re.sub(r"(_c\d+)?\.mp4$", "", clip)


def stored_columns(df) -> list[tuple[str, str]]:
    """(name, column) of every ablation score the frames hold (finite where eps' is)."""
    scored = np.isfinite(df[PAPER_COLUMN].to_numpy(np.float64))
    return [(n, c) for n, c in ABLATIONS if c in df and np.isfinite(df[c].to_numpy(np.float64)[scored]).all()]


def score_label(name: str, smooth_s: float) -> str:
    return name if smooth_s == 0 else f"{name}, smoothed {smooth_s:g} s"


def auc_records(out: Path, kinds_of, seed: int, modes=NORMALIZE_MODES, windows=SMOOTH_WINDOWS,
                groups_of=None) -> list[dict]:
    """AUC of positive frames against each negative kind alone, for every stored score.

    kinds_of(clip names (N,), frames (N,)) -> (N,) kind per frame ("relevant" is
    positive, "background" or a negative kind otherwise). groups_of(clip names) ->
    (N,) source group (``real`` / ``synthetic``): AUCs are also computed within each
    group (negative name ``all@group``). The negative ``all`` pools every negative frame.
    """
    import pyarrow.parquet as pq

    df, meta = _ev.load_frames(out)
    paths = pq.read_table(Path(out) / "corpus.parquet", columns=["video_id", "path"]).to_pandas()
    clip_of = dict(zip(paths["video_id"], (Path(p).name for p in paths["path"])))
    clips = df["video_id"].map(clip_of).to_numpy()
    kinds = kinds_of(clips, df["frame"].to_numpy())
    groups = groups_of(clips) if groups_of else None
    video = df["video_id"].to_numpy()
    source = np.array([clip_source(c) for c in clips], dtype=object)
    pos = kinds == "relevant"
    negatives = [k for k in dict.fromkeys(kinds) if k != "relevant"]
    recs = []
    for name, col in stored_columns(df):
        for s in windows:
            raw = _ev.smooth_by_video(df, col, s) if s > 0 else df[col].to_numpy(np.float64)
            for mode in modes:
                v = (_ev.minmax_by_video(raw, source, "robust") if mode == SOURCE_MODE
                     else _ev.minmax_by_video(raw, video, mode))
                ok = np.isfinite(v)
                sets = [(k, ok & (pos | (kinds == k))) for k in negatives] + [("all", ok)]
                if groups is not None:
                    sets += [(f"all@{g}", ok & (groups == g)) for g in dict.fromkeys(groups)]
                for neg, sel in sets:
                    recs.append({"seed": seed, "normalize": mode, "column": col, "name": name,
                                 "smooth_s": s, "negative": neg, "auc": _ev.roc_auc(v[sel], pos[sel])})
    return recs


def aggregate(records: list[dict]) -> dict:
    """{(normalize, column, smooth_s, negative): (mean, sd, min, max, n seeds)} over seeds."""
    acc: dict = {}
    for r in records:
        if r["auc"] is None or not math.isfinite(r["auc"]):
            continue
        acc.setdefault((r["normalize"], r["column"], r["smooth_s"], r["negative"]), []).append(r["auc"])
    return {k: (float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                float(np.min(v)), float(np.max(v)), len(v)) for k, v in acc.items()}


def names_of(records: list[dict]) -> dict[str, str]:
    return {r["column"]: r["name"] for r in records}


def negative_kinds(records: list[dict]) -> list[str]:
    """The negative kinds present, as ordered in the records, without the pooled ones."""
    return [k for k in dict.fromkeys(r["negative"] for r in records)
            if k != "all" and not k.startswith("all@")]


def worst_kind(agg: dict, mode: str, column: str, smooth_s: float, kinds: list[str]) -> tuple[float, str]:
    """(lowest mean AUC over the negative kinds, that kind)."""
    vals = [(agg[(mode, column, smooth_s, k)][0], k) for k in kinds if (mode, column, smooth_s, k) in agg]
    return min(vals) if vals else (math.nan, "")


def kinds_mean(agg: dict, mode: str, column: str, smooth_s: float, kinds: list[str]) -> float:
    """Mean over the negative kinds of the mean AUC over seeds: every failure mode weighs
    the same, however many frames it has."""
    vals = [agg[(mode, column, smooth_s, k)][0] for k in kinds if (mode, column, smooth_s, k) in agg]
    return float(np.mean(vals)) if vals else math.nan


def best_setting(agg: dict, kinds: list[str], modes=NORMALIZE_MODES, columns=None) -> tuple[str, str, float]:
    """(normalize, column, smooth_s) with the highest mean over negative kinds (ties: the
    higher worst kind). ``columns`` restricts the scores considered."""
    keys = {(m, c, s) for (m, c, s, _) in agg if m in modes and (columns is None or c in columns)}
    return max(keys, key=lambda k: (round(kinds_mean(agg, *k, kinds), 3), worst_kind(agg, *k, kinds)[0]))


def _cell(a) -> str:
    return "n/a" if a is None else f"{a[0]:.3f}±{a[1]:.3f}"


def kind_table(agg: dict, records: list[dict], mode: str, windows=(0.0,), markdown: bool = False) -> str:
    """One row per stored score (and smoothing window): mean±sd AUC over seeds
    against each negative kind, all negatives pooled, and the worst kind."""
    kinds = negative_kinds(records)
    names = names_of(records)
    head = ["score"] + [f"vs {k}" for k in kinds] + ["vs all", "kinds mean", "worst"]
    rows = []
    for col, name in names.items():
        for s in windows:
            if (mode, col, s, "all") not in agg:
                continue
            w, wk = worst_kind(agg, mode, col, s, kinds)
            rows.append([score_label(name, s)] + [_cell(agg.get((mode, col, s, k))) for k in kinds]
                        + [_cell(agg.get((mode, col, s, "all"))), f"{kinds_mean(agg, mode, col, s, kinds):.3f}",
                           f"{w:.3f} ({wk})"])
    return _render(head, rows, markdown)


def mode_table(agg: dict, records: list[dict], windows=SMOOTH_WINDOWS, markdown: bool = False) -> str:
    """Per score and window: pooled AUC, mean over kinds and worst kind (means over seeds)
    under each normalisation mode, and the pooled AUC within the real and the synthetic clips."""
    kinds = negative_kinds(records)
    modes = [m for m in NORMALIZE_MODES if any(k[0] == m for k in agg)]
    groups = sorted({r["negative"] for r in records if r["negative"].startswith("all@")})
    head = ["score"] + [f"{m}: all / kinds / worst" for m in modes] + [f"{modes[0]} {g[4:]}" for g in groups]
    rows = []
    for col, name in names_of(records).items():
        for s in windows:
            if (modes[0], col, s, "all") not in agg:
                continue
            cells = [f"{agg[(m, col, s, 'all')][0]:.3f} / {kinds_mean(agg, m, col, s, kinds):.3f} / "
                     f"{worst_kind(agg, m, col, s, kinds)[0]:.3f}" for m in modes]
            cells += [f"{agg[(modes[0], col, s, g)][0]:.3f}" if (modes[0], col, s, g) in agg else "n/a"
                      for g in groups]
            rows.append([score_label(name, s)] + cells)
    return _render(head, rows, markdown)


def margin_lines(agg: dict, records: list[dict], mode: str, column: str, smooth_s: float) -> list[str]:
    """How far a score is above plain D_MSE (unsmoothed, same mode) against each kind."""
    kinds = negative_kinds(records)
    out = []
    for k in kinds + ["all"]:
        a, b = agg.get((mode, column, smooth_s, k)), agg.get((mode, BASELINE_COLUMN, 0.0, k))
        if a and b:
            out.append(f"{k} {a[0] - b[0]:+.3f}")
    return out


def _render(head: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join(fmt.format(*r) for r in [head] + rows)
