"""AUC tables of the synthetic corner-case bench (``synthetic_corner_cases.py``).

Every stored score column that ``evaluate --ablate`` knows (its ABLATIONS list,
so columns added there appear here without a change), unsmoothed and causally
smoothed over a few windows, under each normalisation mode, against each kind
of negative frame alone. Records are long-form dicts
``{seed, normalize, column, name, smooth_s, positive, negative, auc}``; the tables
aggregate them over seeds as mean, standard deviation, min and max.

``positive`` is ``all`` (every positive kind pooled; records from before it existed
read as such) or one positive kind, whose records hold its AUC against all negative
frames (``negative`` ``all``), written only where a seed has more than one positive kind.
The ``positive all, negative all`` record of each score also carries the *event view*
(``event_table``), each as a count of one seed:

* ``n_events``: positive events (runs of frames of one positive kind within a clip
  that hold a score);
* ``best_frame_hits``: events whose clip's best frame lies inside them, the clip's
  other positive events left out (with one positive per clip: the clip's best frame);
* ``clip_best_hits`` of ``clip_best_clips``: clips holding a positive event whose best
  frame lies in one (``cornermine evaluate``'s "best frame in an event");
* ``top_k`` (= ``n_events``), ``events_recalled``, ``peaks_in_event``, ``n_peaks``:
  the top-k events over the whole seed as ``export --top k`` picks them (min gap
  ``EVENT_MIN_GAP_S``), the positive events holding one of their peaks, and the peaks
  inside a positive event.

A positive kind's record carries ``n_events``, ``best_frame_hits``, ``top_k`` and
``events_recalled`` (at the pooled k) of that kind's events.

``robust per source`` is ``robust`` with one median/MAD per *source* instead of per
clip: each real video (its stretches ``<stem>_c<k>.mp4`` together, with or without
the hood) and each synthetic camera, as ``normalize --group-by`` groups an archive
by camera.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np

from cornermine.corpus.events import Selection
from cornermine.evaluation.ablations import ABLATIONS, load_frames, minmax_by_video, smooth_by_video
from cornermine.evaluation.event_view import best_frames, event_hits, event_view
from cornermine.evaluation.metrics import roc_auc

SOURCE_MODE = "robust per source"  # robust, one median/MAD per source (clip_source)
NORMALIZE_MODES = ("corpus", "video", "robust", SOURCE_MODE)
# Seconds of causal moving average (2, 3, 6, 13, 25 frames at 25 fps).
SMOOTH_WINDOWS = (0.0, 0.08, 0.12, 0.25, 0.5, 1.0)
PAPER_COLUMN = "eps_prime"
POSITIVE_KINDS = ("relevant",)  # the one positive kind of the bench before object behaviour (fall, stop, touch, cutin)
POOLED = "all"  # the ``positive`` of the pooled records
# Min gap of the top-k events: shorter than the 3 event-free frames (0.1-0.12 s) between two
# inserted events, so that neighbouring events can each be found.
EVENT_MIN_GAP_S = 0.1
EVENT_SPACING = Selection(top=1, min_gap=EVENT_MIN_GAP_S)  # its top is replaced by k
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


def positive_events(video: np.ndarray, frames: np.ndarray, kinds: np.ndarray,
                    positive_kinds) -> list[tuple[str, int, int, str]]:
    """(video, first frame, last frame, kind) of every run of consecutive frames of one
    positive kind within one video. Arrays (N,) sorted by video, then frame."""
    video, frames, kinds = np.asarray(video), np.asarray(frames), np.asarray(kinds, dtype=object)
    pos = np.isin(kinds, list(positive_kinds))
    starts = pos.copy()
    starts[1:] &= ~(pos[:-1] & (video[1:] == video[:-1]) & (kinds[1:] == kinds[:-1])
                    & (frames[1:] == frames[:-1] + 1))
    out = []
    for i in np.flatnonzero(starts):
        j = i
        while (j + 1 < len(pos) and pos[j + 1] and video[j + 1] == video[i] and kinds[j + 1] == kinds[i]
               and frames[j + 1] == frames[j] + 1):
            j += 1
        out.append((video[i], int(frames[i]), int(frames[j]), kinds[i]))
    return out


def event_best_frame_hits(video: np.ndarray, frames: np.ndarray, scores: np.ndarray, positive: np.ndarray,
                          events: list[tuple]) -> np.ndarray:
    """(E,) bool: does each event's clip's best frame lie inside it, the clip's other
    positive frames left out? That is, does the event's highest score beat every
    non-positive frame of its clip (ties: the earliest frame is the best, as export takes it).

    video, frames, scores, positive: (N,) aligned (scores NaN where unscored, positive:
    the frame lies in a positive event); events: (video, first, last, ...) frames included.
    """
    video, frames, positive = np.asarray(video), np.asarray(frames), np.asarray(positive, bool)
    hits = np.zeros(len(events), dtype=bool)
    for i, (v, a, b, *_) in enumerate(events):
        inside = (video == v) & (frames >= a) & (frames <= b)
        pick = (video == v) & (~positive | inside)
        best = best_frames(video[pick], frames[pick], scores[pick]).get(v)
        hits[i] = best is not None and a <= best <= b
    return hits


def event_figures(video: np.ndarray, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
                  events: list[tuple[str, int, int, str]], positive_kinds,
                  spacing: Selection = EVENT_SPACING) -> dict[str, dict]:
    """The event view of one score over one seed: {``all`` or a positive kind: counts}
    (keys as in this module's docstring). Arrays (N,) aligned; times in seconds; scores NaN
    where unscored; events: :func:`positive_events`, those with a finite score."""
    positive = np.zeros(len(video), dtype=bool)
    for v, a, b, _ in events:
        positive |= (video == v) & (frames >= a) & (frames <= b)
    best = event_best_frame_hits(video, frames, scores, positive, events)
    labelled = [e[:3] for e in events]
    view = event_view(video, frames, times, scores, labelled,
                          dataclasses.replace(spacing, top=len(events)) if events else None)
    out = {POOLED: {"n_events": len(events), "best_frame_hits": int(best.sum()),
                    "clip_best_hits": view.best_frame_hits, "clip_best_clips": view.best_frame_videos,
                    "top_k": view.top, "events_recalled": view.events_recalled,
                    "peaks_in_event": view.peaks_in_event, "n_peaks": view.n_peaks,
                    "min_gap_s": spacing.min_gap}}
    kinds = [k for k in positive_kinds if any(e[3] == k for e in events)]
    if len(kinds) > 1:
        for k in kinds:
            mine = [i for i, e in enumerate(events) if e[3] == k]
            recalled, _ = event_hits([labelled[i] for i in mine], list(view.peaks))
            out[k] = {"n_events": len(mine), "best_frame_hits": int(best[mine].sum()),
                      "top_k": view.top, "events_recalled": recalled}
    return out


def auc_records(out: Path, kinds_of, seed: int, modes=NORMALIZE_MODES, windows=SMOOTH_WINDOWS,
                groups_of=None, positive_kinds=POSITIVE_KINDS, spacing: Selection = EVENT_SPACING,
                derived=()) -> list[dict]:
    """AUC of positive frames against each negative kind alone, for every stored score,
    and the event view (:func:`event_figures`) beside each pooled AUC.

    kinds_of(clip names (N,), frames (N,)) -> (N,) kind per frame (one of
    ``positive_kinds`` is positive, "background" or a negative kind otherwise).
    groups_of(clip names) -> (N,) source group (``real`` / ``synthetic``): AUCs are also
    computed within each group (negative name ``all@group``). The negative ``all`` pools
    every negative frame. With several positive kinds present, each kind also gets its AUC
    against all negatives (``positive`` the kind). ``spacing``: min gap, per-video max and
    extent of the top-k events (its top is replaced by the number of positive events).
    derived: (name, column, fn) scores computed from the stored ones, ``fn(df) -> (N,)`` on the
    frames of ``evaluate``'s table (``bench/fusion_search.py`` measures combinations so).
    """
    from cornermine.corpus.read import read_corpus

    df, _ = load_frames(out)
    for _, col, fn in derived:
        df[col] = fn(df)
    paths = read_corpus(out, columns=["video_id", "path"])
    clip_of = dict(zip(paths["video_id"], (Path(p).name for p in paths["path"])))
    clips = df["video_id"].map(clip_of).to_numpy()
    kinds = kinds_of(clips, df["frame"].to_numpy())
    groups = groups_of(clips) if groups_of else None
    video = df["video_id"].to_numpy()
    frames, times = df["frame"].to_numpy(), df["time_s"].to_numpy(np.float64)
    source = np.array([clip_source(c) for c in clips], dtype=object)
    positive_kinds = tuple(positive_kinds)
    pos = np.isin(kinds, list(positive_kinds))
    negatives = [k for k in dict.fromkeys(kinds) if k not in positive_kinds]
    present = [k for k in positive_kinds if (kinds == k).any()]
    per_kind = present if len(present) > 1 else []
    events = positive_events(video, frames, kinds, positive_kinds)
    recs = []
    for name, col in [*stored_columns(df), *((n, c) for n, c, _ in derived)]:
        for s in windows:
            raw = smooth_by_video(df, col, s) if s > 0 else df[col].to_numpy(np.float64)
            for mode in modes:
                v = (minmax_by_video(raw, source, "robust") if mode == SOURCE_MODE
                     else minmax_by_video(raw, video, mode))
                ok = np.isfinite(v)
                sets = [(k, ok & (pos | (kinds == k))) for k in negatives] + [("all", ok)]
                if groups is not None:
                    sets += [(f"all@{g}", ok & (groups == g)) for g in dict.fromkeys(groups)]
                base = {"seed": seed, "normalize": mode, "column": col, "name": name, "smooth_s": s}
                scored = [e for e in events if ok[(video == e[0]) & (frames >= e[1]) & (frames <= e[2])].any()]
                view = event_figures(video, frames, times, v, scored, positive_kinds, spacing)
                for neg, sel in sets:
                    rec = {**base, "positive": POOLED, "negative": neg, "auc": roc_auc(v[sel], pos[sel])}
                    recs.append({**rec, **view[POOLED]} if neg == "all" else rec)
                for k in per_kind:
                    sel = ok & ((kinds == k) | ~pos)
                    recs.append({**base, "positive": k, "negative": "all",
                                 "auc": roc_auc(v[sel], kinds[sel] == k), **view.get(k, {})})
    return recs


def is_pooled(record: dict) -> bool:
    """A record of all positive kinds pooled (every record from before ``positive`` existed)."""
    return record.get("positive", POOLED) == POOLED


def aggregate(records: list[dict]) -> dict:
    """{(normalize, column, smooth_s, negative): (mean, sd, min, max, n seeds)} over seeds,
    of the records with every positive kind pooled."""
    acc: dict = {}
    for r in records:
        if not is_pooled(r) or r["auc"] is None or not math.isfinite(r["auc"]):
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


# The counts of the event view that add up over seeds.
EVENT_COUNTS = ("n_events", "best_frame_hits", "clip_best_hits", "clip_best_clips", "events_recalled",
                "peaks_in_event", "n_peaks")


def event_sums(records: list[dict]) -> dict:
    """{(normalize, column, smooth_s, positive): {count: sum over seeds}} of the records that
    carry the event view (``n_events``); a count missing in a record is not summed."""
    acc: dict = {}
    for r in records:
        if "n_events" not in r or r["negative"] != "all":
            continue
        key = (r["normalize"], r["column"], r["smooth_s"], r.get("positive", POOLED))
        sums = acc.setdefault(key, {})
        for c in EVENT_COUNTS:
            if r.get(c) is not None:
                sums[c] = sums.get(c, 0) + r[c]
    return acc


def event_shares(sums: dict) -> dict[str, float]:
    """best (events whose clip's best frame lies in them), clip (clips whose best frame lies
    in a positive event), recall and precision of the top-k events; NaN where undefined."""
    def share(a: str, b: str) -> float:
        return sums[a] / sums[b] if sums.get(b) and a in sums else math.nan
    return {"best": share("best_frame_hits", "n_events"), "clip": share("clip_best_hits", "clip_best_clips"),
            "recall": share("events_recalled", "n_events"), "precision": share("peaks_in_event", "n_peaks")}


def _share(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.2f}"


def event_table(records: list[dict], markdown: bool = False, windows=None, kind_mode: str | None = None) -> str:
    """The event view beside the AUC tables, pooled over seeds (counts summed, then divided):
    per score and window, the share of positive events whose clip's best frame lies inside
    them (``best``) and of clips whose best frame lies in a positive event (``clip``), which
    every normalisation here leaves alone (each is affine within a clip; a ``*`` marks a
    score where one differs, the first mode's shown); and under each normalisation, recall /
    precision of the top-k events (k = positive events of each seed).
    With several positive kinds, a second table gives each kind's mean AUC against all
    negatives, its ``best`` and its recall at the pooled k, under ``kind_mode`` (default:
    cornermine's default normalisation where present, else the first)."""
    sums = event_sums(records)
    if not sums:
        return "event view: none in these records (a run from before it; --rescore adds it)"
    modes = [m for m in NORMALIZE_MODES if any(k[0] == m for k in sums)]
    wins = list(dict.fromkeys(k[2] for k in sums)) if windows is None else list(windows)
    names = names_of(records)
    n = next(v["n_events"] for k, v in sums.items() if k[3] == POOLED)  # the same for every score
    gap = next((r["min_gap_s"] for r in records if "min_gap_s" in r), None)
    head = ["score", "best / clip"] + [f"{m}: recall / precision" for m in modes]
    rows = []
    for col, name in names.items():
        for s in wins:
            if (modes[0], col, s, POOLED) not in sums:
                continue
            e = [event_shares(sums.get((m, col, s, POOLED), {})) for m in modes]
            best = [(_share(x["best"]), _share(x["clip"])) for x in e]
            cells = [" / ".join(best[0]) + ("*" if len(set(best)) > 1 else "")]
            cells += [f"{_share(x['recall'])} / {_share(x['precision'])}" for x in e]
            rows.append([score_label(name, s)] + cells)
    gap_text = f", min gap {gap:g} s" if gap is not None else ""
    title = (f"event view ({n} positive events over the seeds; top-k with k = positive events of each "
             f"seed{gap_text}):")
    text = [title, _render(head, rows, markdown)]
    kinds = [k for k in dict.fromkeys(k[3] for k in sums) if k != POOLED]
    if kinds:
        from cornermine.corpus.registry import DEFAULT_NORMALIZE

        mode = kind_mode or (DEFAULT_NORMALIZE if DEFAULT_NORMALIZE in modes else modes[0])
        aucs: dict = {}
        for r in records:
            if r.get("positive", POOLED) != POOLED and r["normalize"] == mode and r["negative"] == "all" \
                    and r["auc"] is not None and math.isfinite(r["auc"]):
                aucs.setdefault((r["column"], r["smooth_s"], r["positive"]), []).append(r["auc"])
        head = ["score"] + [f"{k}: AUC / best / recall" for k in kinds]
        rows = []
        for col, name in names.items():
            for s in wins:
                if (mode, col, s, POOLED) not in sums:
                    continue
                cells = []
                for k in kinds:
                    a = aucs.get((col, s, k))
                    e = event_shares(sums.get((mode, col, s, k), {}))
                    cells.append(f"{np.mean(a):.3f} / " if a else "n/a / ")
                    cells[-1] += f"{_share(e['best'])} / {_share(e['recall'])}"
                rows.append([score_label(name, s)] + cells)
        title = (f"per positive kind, normalize {mode} (AUC against all negatives, mean over seeds; "
                 "best frame and top-k recall of its events):")
        text += ["", title, _render(head, rows, markdown)]
    return "\n".join(text)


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
