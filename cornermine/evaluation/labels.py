"""Ground-truth labels for ``cornermine evaluate``: read, match to scanned videos, check.

A labels file is CSV or Parquet, in one of two forms:

* **intervals**: ``path`` or ``video_id``, ``start``, ``end``, and the unit as a
  ``unit`` column (``frames`` or ``seconds``) or the ``unit`` argument. In frames,
  ``start``..``end`` are 0-based source frame indices, both included; in seconds,
  a frame is inside when ``start <= time_s <= end``. Every interval is one
  labelled event; frames of a scanned video outside every interval are negative.
* **frames**: ``video_id`` (or ``path``), ``frame``, ``label`` (0/1 or
  true/false). Frames not listed are negative; each run of consecutive positive
  frames is one labelled event.
* **review**: the ``review.csv`` that ``cornermine report``'s accept/reject
  buttons save: ``video_id`` (or ``path``), ``start_frame``, ``end_frame``,
  ``verdict`` (``accept`` or ``reject``) [, ``peak_frame``, ``note``, ...]. Each
  accepted event is a labelled interval in frames; rejected events, like every
  frame outside an accepted one, are negative.

Videos are matched to the scan by ``video_id``, by their absolute path, by a
path relative to the labels file's folder or the working directory, or by a
path suffix such as ``2019/drive.mp4`` or an image-sequence folder's name. A
label naming no video, or several, is an error; so are an end before a start,
and two intervals of one video that overlap.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.errors import LabelError, UsageError
from cornermine.evaluation.matching import Video, VideoMatcher, match_rows

log = logging.getLogger(__name__)

UNITS = {"frames": "frames", "frame": "frames", "f": "frames",
         "seconds": "seconds", "second": "seconds", "s": "seconds", "sec": "seconds"}


@dataclass(frozen=True)
class Labels:
    """Parsed, matched and checked labels.

    ``table`` has, for the intervals form, columns ``video_id, start, end, unit,
    row``; for the frames form ``video_id, frame, label, row``. ``row`` is the
    1-based data row of the source file, for messages.
    """

    form: str
    source: str
    table: pd.DataFrame
    reviewed: frozenset[str] = frozenset()  # review.csv: every video it lists

    @property
    def video_ids(self) -> set[str]:
        """The videos the labels name (for a review: also those with no accepted event)."""
        return set(self.table["video_id"]) | self.reviewed



def read_table(path: str | Path) -> pd.DataFrame:
    """A labels file (``.csv``, ``.parquet`` or ``.pq``) as a DataFrame, all columns as read."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"no such labels file: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            df = pd.read_parquet(path)
        elif suffix in (".csv", ".txt", ".tsv"):
            # utf-8-sig: a spreadsheet's "CSV UTF-8" starts with a byte-order mark
            df = pd.read_csv(path, sep=None, engine="python", skipinitialspace=True, encoding="utf-8-sig")
        else:
            raise LabelError(f"{path.name}: labels must be a .csv or .parquet file")
    except LabelError:
        raise
    except Exception as exc:  # noqa: BLE001 - pandas raises many kinds; one line for the user
        raise LabelError(f"{path}: cannot read labels: {exc}") from None
    df.columns = [str(c).strip().lower() for c in df.columns]
    return df


REVIEW_COLUMNS = ("start_frame", "end_frame", "verdict")
VERDICTS = ("accept", "reject")


def detect_form(columns: list[str], name: str) -> str:
    """``"review"``, ``"intervals"`` or ``"frames"`` from the column names; LabelError if none fits."""
    has_video = "video_id" in columns or "path" in columns
    if has_video and set(REVIEW_COLUMNS) <= set(columns):
        return "review"
    if has_video and {"start", "end"} <= set(columns):
        return "intervals"
    if has_video and {"frame", "label"} <= set(columns):
        return "frames"
    raise LabelError(
        f"{name}: columns {', '.join(columns) or '(none)'} fit neither label form; give "
        "path (or video_id), start, end [, unit] for intervals, or video_id (or path), "
        "frame, label for per-frame labels, or a report's review.csv")



# --- the two forms -----------------------------------------------------------

def _numbers(df: pd.DataFrame, col: str, name: str) -> np.ndarray:
    vals = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(vals))
    if len(bad):
        raise LabelError(f"{name}: row {bad[0] + 1} has no number in column {col!r} "
                         f"({df[col].iloc[bad[0]]!r})")
    return vals


def _units(df: pd.DataFrame, unit: str | None, name: str) -> list[str]:
    default = None
    if unit is not None:
        default = UNITS.get(str(unit).strip().lower())
        if default is None:
            raise UsageError(f"--unit must be frames or seconds, got {unit!r}")
    if "unit" not in df.columns:
        if default is None:
            raise LabelError(f"{name}: say whether start/end are frames or seconds: "
                             "add a unit column or pass --unit frames|seconds")
        return [default] * len(df)
    out = []
    for i, u in enumerate(df["unit"], start=1):
        text = "" if u is None or (isinstance(u, float) and math.isnan(u)) else str(u).strip().lower()
        got = UNITS.get(text) if text else default
        if got is None:
            raise LabelError(f"{name}: row {i} has unit {u!r}; use frames or seconds")
        out.append(got)
    return out


def _parse_intervals(df: pd.DataFrame, ids: list[str], unit: str | None, name: str,
                     videos: dict[str, Video]) -> pd.DataFrame:
    start, end = _numbers(df, "start", name), _numbers(df, "end", name)
    units = _units(df, unit, name)
    t = pd.DataFrame({"video_id": ids, "start": start, "end": end, "unit": units,
                      "row": np.arange(1, len(df) + 1)})
    for r in t.itertuples():
        if r.start < 0:
            raise LabelError(f"{name}: row {r.row} starts before the video ({r.start:g} {r.unit})")
        if r.end < r.start:
            raise LabelError(f"{name}: row {r.row} ends before it starts "
                             f"(start {r.start:g}, end {r.end:g} {r.unit})")
        if r.unit == "frames" and (r.start != int(r.start) or r.end != int(r.end)):
            raise LabelError(f"{name}: row {r.row} gives fractional frames "
                             f"({r.start:g}..{r.end:g}); use whole frames or unit seconds")
        v = videos[r.video_id]
        if v.frame_count and interval_span_s(r.start, r.end, r.unit, v.fps)[1] > v.frame_count / v.fps + 1e-9:
            raise LabelError(f"{name}: row {r.row} ends at {r.end:g} {r.unit}, after the video's "
                             f"last frame ({v.rel_path} has {v.frame_count} frames, "
                             f"{v.frame_count / v.fps:.3f} s)")
    check_overlaps(t, {vid: v.fps for vid, v in videos.items()}, name)
    return t


def interval_span_s(start: float, end: float, unit: str, fps: float) -> tuple[float, float]:
    """The half-open time span [a, b) in seconds that an interval claims.

    Frames ``s..e`` (both included) claim [s/fps, (e+1)/fps); seconds claim
    [start, end), so that back-to-back intervals such as 1-2 s and 2-3 s touch
    without overlapping.
    """
    if unit == "frames":
        return start / fps, (end + 1) / fps
    return start, end


def check_overlaps(t: pd.DataFrame, fps: dict[str, float], name: str) -> None:
    """LabelError when two intervals of one video claim a common instant."""
    spans = [(r.video_id, *interval_span_s(r.start, r.end, r.unit, fps[r.video_id]), r.row)
             for r in t.itertuples()]
    spans.sort()
    for (v1, _a1, b1, row1), (v2, a2, _b2, row2) in zip(spans, spans[1:]):
        if v1 == v2 and a2 < b1:
            raise LabelError(f"{name}: rows {row1} and {row2} overlap in the same video; "
                             "merge them into one interval")


def _parse_labels(values: pd.Series, name: str) -> np.ndarray:
    out = np.zeros(len(values), dtype=bool)
    for i, v in enumerate(values):
        text = str(v).strip().lower()
        if text in ("1", "1.0", "true", "t", "yes", "y"):
            out[i] = True
        elif text not in ("0", "0.0", "false", "f", "no", "n"):
            raise LabelError(f"{name}: row {i + 1} has label {v!r}; use 0/1 or true/false")
    return out


def _parse_frames(df: pd.DataFrame, ids: list[str], name: str) -> pd.DataFrame:
    frame = _numbers(df, "frame", name)
    bad = np.flatnonzero((frame < 0) | (frame != np.floor(frame)))
    if len(bad):
        raise LabelError(f"{name}: row {bad[0] + 1} has frame {frame[bad[0]]:g}; "
                         "frames are 0-based whole numbers")
    t = pd.DataFrame({"video_id": ids, "frame": frame.astype(np.int64),
                      "label": _parse_labels(df["label"], name), "row": np.arange(1, len(df) + 1)})
    n_labels = t.groupby(["video_id", "frame"])["label"].nunique()
    if (n_labels > 1).any():
        vid, fr = n_labels[n_labels > 1].index[0]
        rows = t.loc[(t.video_id == vid) & (t.frame == fr), "row"].tolist()
        raise LabelError(f"{name}: frame {fr} is labelled both 0 and 1 (rows {rows[0]} and {rows[1]})")
    return t.drop_duplicates(["video_id", "frame"]).reset_index(drop=True)


def review_intervals(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """A review table as the intervals form: accepted events, in frames, with their row.

    LabelError for a verdict other than accept/reject; reviewed rows without a
    verdict (an event the reviewer skipped) are dropped.
    """
    verdict = df["verdict"].fillna("").astype(str).str.strip().str.lower()
    bad = np.flatnonzero(~verdict.isin(("", *VERDICTS)).to_numpy())
    if len(bad):
        raise LabelError(f"{name}: row {bad[0] + 1} has verdict {df['verdict'].iloc[bad[0]]!r}; "
                         "use accept or reject")
    rows = df.assign(start=df["start_frame"], end=df["end_frame"], unit="frames",
                     _row=np.arange(1, len(df) + 1))
    log.info("%s: %d accepted, %d rejected, %d unreviewed event(s)", name,
             int((verdict == "accept").sum()), int((verdict == "reject").sum()),
             int((verdict == "").sum()))
    return rows[(verdict == "accept").to_numpy()]


def load_labels(path: str | Path, videos: list[Video], unit: str | None = None) -> Labels:
    """Read, match and check a labels file against the scanned ``videos``."""
    path = Path(path)
    df = read_table(path)
    name = path.name
    form = detect_form(list(df.columns), name)
    if len(df) == 0:
        raise LabelError(f"{name}: the labels file has no rows")
    matcher = VideoMatcher(videos, [path.resolve().parent, Path.cwd()])
    ids = match_rows(df, matcher, name)
    by_id = {v.video_id: v for v in videos}
    if form == "review":
        accepted = review_intervals(df, name)
        table = _parse_intervals(accepted.reset_index(drop=True),
                                 [ids[i - 1] for i in accepted["_row"]], "frames", name, by_id)
        table["row"] = accepted["_row"].to_numpy()
        return Labels("intervals", str(path), table, frozenset(v for v in ids if v))
    if form == "intervals":
        table = _parse_intervals(df, ids, unit, name, by_id)
    else:
        if unit is not None:
            log.warning("--unit is ignored for per-frame labels")
        table = _parse_frames(df, ids, name)
    return Labels(form, str(path), table)
