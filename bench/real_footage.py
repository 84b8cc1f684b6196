"""Real crash footage: does a score rank real dashcam crashes above normal driving?

The synthetic bench (``synthetic_corner_cases.py``) knows the answer because it made the
events; this one asks the same question of public footage. Nothing of it is committed: the
script reads local clones that you point it at (``--data DIR``), each pinned to a commit, and
prints the ``git clone`` of anything missing.

* **Crashes**: 11 clips of the Dashcam Accident Dataset (DAD; 100 frames at 20 frames/s, the
  crash in the last 10): ten in ``images/`` of smallcorgi/Anticipating-Accidents, one in
  ``demo/000481`` of monjurulkarim/simple-accident-prediction.
* **Normal driving**: the two clips of ``examples/data`` and the three ``road.mp4`` of
  gordonjun2/CornerNet, OrangeAVA/Hands-on-ML-Projects-with-OpenCV and
  techievish/Road-lane-line-detection, scanned with ``--fps 20`` (cornermine keeps 2 of every 3 frames of a 30 frames/s
  source).

Labels, in cornermine's 0-based frame index: a crash clip's frames 90-99 are positive, 60-89
are left out of the frame metric (the crash often begins there), 0-59 and every normal frame are
negative. Per score it prints

* frame ROC AUC of the column as stored (``raw``) and standardised per video by median/MAD
  (``robust``), pooled over all clips;
* the event view: crash clips whose top frame is in the crash (frame >= 85);
* how many of the top-k events are crashes (k = the number of crash clips, events at least
  ``--min-gap`` apart, as ``cornermine export --top k`` selects them; an event is a crash if
  its peak is frame >= 80 of a crash clip), on the per-video robust score;
* the row ``frame index``, a score that only rises with time: the crash is always at the end
  of its clip, so a score that merely grows along a clip looks good here. Read every row
  against it.

The scan runs once per set of scan flags and is kept in ``--work`` (a re-run only rescans what
changed), so the table of a new stored column or a new ranking costs seconds::

    python bench/real_footage.py --data ~/footage                   # today's default scan
    python bench/real_footage.py --data ~/footage -- --seg-every 3  # any scan flags after --
    python bench/real_footage.py --data ~/footage --markdown
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cornermine.corpus.events import Selection, resolve_score  # noqa: E402
from cornermine.corpus.read import read_corpus  # noqa: E402
from cornermine.evaluation.event_view import best_frames, top_events  # noqa: E402
from cornermine.evaluation.metrics import roc_auc  # noqa: E402

FPS = 20.0
CRASH_FROM = 90  # first positive frame of a crash clip
LEFT_OUT = (60, 89)  # frames of a crash clip outside the frame metric, both included
TOP_FRAME_FROM = 85  # a crash clip's top frame at or after this is "in the crash"
EVENT_FROM = 80  # a top-k event whose peak is at or after this, in a crash clip, is a crash
FRAME_INDEX = "frame index"
DEFAULT = "default (export's score)"


@dataclass(frozen=True)
class Source:
    """One public repository and what the benchmark takes from it."""

    name: str  # the folder `git clone` makes
    url: str
    commit: str
    crashes: tuple[str, ...] = ()  # image folders of crash clips, relative to the clone
    normal: tuple[str, ...] = ()  # video files of normal driving, relative to the clone


DAD_CLIPS = ("000478", "000487", "000493", "000512", "000528", "000540", "000550", "000556",
             "000597", "000617")
SOURCES = (
    Source("Anticipating-Accidents", "https://github.com/smallcorgi/Anticipating-Accidents",
           "abb23432b4af5d8b88ea877f621c3d3cb5699389",
           crashes=tuple(f"images/{c}" for c in DAD_CLIPS)),
    Source("simple-accident-prediction", "https://github.com/monjurulkarim/simple-accident-prediction",
           "081499b1f518fe77b2007a7b37f677d1ae497e5d", crashes=("demo/000481",)),
    Source("CornerNet", "https://github.com/gordonjun2/CornerNet",
           "d1a8d87903433ddbe0fa8b96c7388b955021e53c", normal=("road.mp4",)),
    Source("Hands-on-ML-Projects-with-OpenCV", "https://github.com/OrangeAVA/Hands-on-ML-Projects-with-OpenCV",
           "9e6024dc1aa2ab57eeaddcdd7e548b697df4f41e", normal=("data/road.mp4",)),
    Source("Road-lane-line-detection", "https://github.com/techievish/Road-lane-line-detection",
           "00044eef2c885e88cd2361d881ea6c5626489686", normal=("road.mp4",)),
)
SHIPPED = ("examples/data/vd_test_video.mp4", "examples/data/solidWhiteRight.mp4")


# --- the labels and the figures: pure functions on the corpus columns -------------------------

def frame_truth(is_crash: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Per frame: 1 positive, 0 negative, -1 left out. is_crash, frame: (N,) aligned."""
    frame = np.asarray(frame)
    y = np.zeros(len(frame), dtype=np.int8)
    crash = np.asarray(is_crash, dtype=bool)
    y[crash & (frame >= LEFT_OUT[0]) & (frame <= LEFT_OUT[1])] = -1
    y[crash & (frame >= CRASH_FROM)] = 1
    return y


def robust_per_video(video: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x standardised per video: (x - median) / (1.4826 MAD), the mean absolute deviation
    where the MAD is 0, and 1 where both are; NaN stays NaN. video, x: (N,) aligned."""
    x = np.asarray(x, dtype=np.float64)
    z = np.full_like(x, np.nan)
    for v in np.unique(video):
        m = (video == v) & np.isfinite(x)
        if not m.any():
            continue
        xv = x[m]
        med = np.median(xv)
        scale = 1.4826 * np.median(np.abs(xv - med))
        if not scale > 0:
            scale = np.mean(np.abs(xv - med)) or 1.0
        z[m] = (xv - med) / scale
    return z


@dataclass(frozen=True)
class Row:
    """The figures of one score. AUCs in [0, 1]; counts of clips and events."""

    score: str
    auc_raw: float
    auc_robust: float
    top_frame_hits: int
    crash_clips: int
    top_k_crashes: int | None  # None: the score has no time series to select events from
    k: int


def score_row(name: str, video: np.ndarray, frame: np.ndarray, time_s: np.ndarray,
              is_crash: np.ndarray, x: np.ndarray, min_gap: float, robust: bool = True) -> Row:
    """The benchmark's figures of one score x (N,), aligned with video, frame, time_s (seconds)
    and is_crash. ``robust``: select the top-k events on the per-video robust score (a
    column as stored has a different scale in every video); False: on x as it is (a score
    the corpus already normalised, as export ranks it)."""
    y = frame_truth(is_crash, frame)
    keep = (y >= 0) & np.isfinite(x)
    z = robust_per_video(video, x)
    auc_raw = roc_auc(np.asarray(x, dtype=np.float64)[keep], y[keep])
    auc_z = roc_auc(z[keep], y[keep])
    crash_videos = sorted(set(np.asarray(video)[np.asarray(is_crash, dtype=bool)].tolist()))
    best = best_frames(video, frame, np.where(np.isfinite(x), x, -np.inf))
    hits = sum(best.get(v, -1) >= TOP_FRAME_FROM for v in crash_videos)
    k = len(crash_videos)
    ranked = z if robust else np.asarray(x, dtype=np.float64)
    peaks = top_events(video, frame, time_s, ranked, Selection(top=k, min_gap=min_gap))
    crash_set = set(crash_videos)
    crashes = sum(v in crash_set and f >= EVENT_FROM for v, f in peaks)
    return Row(name, auc_raw, auc_z, hits, k, crashes, k)


def benchmark_rows(df: pd.DataFrame, columns: Sequence[str], default: str | None,
                   min_gap: float = 2.0,
                   extra: dict[str, Callable[[pd.DataFrame], np.ndarray]] | None = None) -> list[Row]:
    """One row per score: the export default (ranked as stored), each numeric column, each
    ``extra`` score computed from the table, and the frame-index row.

    df: the corpus with ``video_id``, ``frame``, ``time_s`` and a boolean ``is_crash``.
    """
    v, f, t, c = (df[k].to_numpy() for k in ("video_id", "frame", "time_s", "is_crash"))
    rows = []
    if default is not None:
        rows.append(score_row(DEFAULT + f": {default}", v, f, t, c, df[default].to_numpy(float), min_gap,
                              robust=False))
    for col in columns:
        rows.append(score_row(col, v, f, t, c, df[col].to_numpy(float), min_gap))
    for name, fn in (extra or {}).items():
        rows.append(score_row(name, v, f, t, c, np.asarray(fn(df), dtype=np.float64), min_gap))
    rows.append(score_row(FRAME_INDEX, v, f, t, c, f.astype(np.float64), min_gap))
    return rows


def table(rows: Sequence[Row], markdown: bool) -> str:
    head = ("score", "frame AUC raw", "frame AUC robust", "top frame in crash", "crashes in top-k")
    lines = []
    for r in rows:
        top = "-" if r.top_k_crashes is None or r.score == FRAME_INDEX else f"{r.top_k_crashes} / {r.k}"
        lines.append((r.score, f"{r.auc_raw:.3f}", f"{r.auc_robust:.3f}",
                      f"{r.top_frame_hits} / {r.crash_clips}", top))
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(cells) + " |" for cells in lines]
        return "\n".join(out)
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(cells, widths)) for cells in (head, *lines))


# --- the footage: local clones, staged into one scan root ------------------------------------

def missing_sources(data: Path) -> list[str]:
    """The `git clone` lines of every source that ``data`` lacks (empty: all there)."""
    lines = []
    for s in SOURCES:
        clone = data / s.name
        if all((clone / p).exists() for p in (*s.crashes, *s.normal)):
            continue
        lines.append(f"git clone {s.url} {clone} && git -C {clone} checkout {s.commit}")
    return lines


def clone_commit(clone: Path) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(clone), "rev-parse", "HEAD"], capture_output=True, text=True,
                           timeout=30)
    except OSError:
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def stage(data: Path, root: Path) -> dict[str, bool]:
    """Symbolic links to every clip under ``root`` (crash/ and normal/); returns
    {relative path of the clip: is a crash}."""
    clips: dict[str, bool] = {}
    for s in SOURCES:
        for rel in s.crashes:
            dest = root / "crash" / f"{s.name}-{Path(rel).name}"
            dest.mkdir(parents=True, exist_ok=True)
            for img in sorted((data / s.name / rel).iterdir()):
                link = dest / img.name
                if not link.exists():
                    link.symlink_to(img.resolve())
            clips[str(dest.relative_to(root))] = True
        for rel in s.normal:
            clips[_link_file(data / s.name / rel, root / "normal" / f"{s.name}-{Path(rel).name}", root)] = False
    for rel in SHIPPED:
        clips[_link_file(REPO / rel, root / "normal" / Path(rel).name, root)] = False
    return clips


def _link_file(src: Path, dest: Path, root: Path) -> str:
    dest.parent.mkdir(parents=True, exist_ok=True)
    if not dest.exists():
        dest.symlink_to(src.resolve())
    return str(dest.relative_to(root))


def scan(root: Path, work: Path, flags: Sequence[str]) -> Path:
    """Scan ``root`` with the benchmark's frame rates and ``flags`` into an OUT of its own
    under ``work``, one per set of flags and scan defaults (kept: a re-run rescans only what
    changed). Returns the OUT."""
    args = ["--fps", str(FPS), "--image-fps", str(FPS), *flags]
    # the flags and every default they leave: a new default gets a scan of its own
    defaults = subprocess.run([sys.executable, "-m", "cornermine", "config", "show", "--json"], cwd=REPO,
                              capture_output=True, text=True, check=True).stdout
    key = hashlib.sha256(json.dumps([args, json.loads(defaults)["settings"]]).encode()).hexdigest()[:12]
    out = work / f"scan-{key}"
    out.mkdir(parents=True, exist_ok=True)
    (out.parent / f"scan-{key}.flags.json").write_text(json.dumps(args) + "\n")
    started = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(root), "--out", str(out),
                        "--quiet", *args], cwd=REPO)
    if r.returncode not in (0,):
        sys.exit(f"the scan exited {r.returncode}; see its messages above")
    print(f"scan: {time.perf_counter() - started:.0f} s, OUT {out}", file=sys.stderr)
    return out


def labelled_corpus(out: Path, clips: dict[str, bool]) -> pd.DataFrame:
    """The corpus of ``out`` with ``clip`` (its path below the root) and ``is_crash``."""
    df = read_corpus(out)
    rel = df["path"].map(lambda p: _clip_of(str(p), clips))
    if rel.isna().any():
        unknown = sorted(set(df.loc[rel.isna(), "path"]))[:3]
        sys.exit(f"the scan holds clips the benchmark does not know: {unknown}")
    df["clip"] = rel
    df["is_crash"] = rel.map(clips).astype(bool)
    return df


def _clip_of(path: str, clips: dict[str, bool]) -> str | None:
    for rel in clips:
        if path == rel or path.endswith("/" + rel) or path.endswith(rel):
            return rel
    return None


def numeric_columns(df: pd.DataFrame) -> list[str]:
    skip = {"frame", "time_s", "is_crash"}
    return [c for c in df.columns if c not in skip and pd.api.types.is_float_dtype(df[c])]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 epilog="Scan flags after `--` are passed to `cornermine scan`.")
    ap.add_argument("--data", type=Path, required=True, help="folder holding the local clones")
    ap.add_argument("--work", type=Path, default=None, help="keeps the staged root and the scans "
                    "(default: DATA/.cornermine-bench)")
    ap.add_argument("--out", type=Path, default=None, help="score this OUT, a scan of the staged root "
                    "made before (e.g. rebuilt by `cornermine normalize`), instead of scanning")
    ap.add_argument("--min-gap", type=float, default=2.0, help="seconds between top-k events")
    ap.add_argument("--markdown", action="store_true")
    args, flags = ap.parse_known_args(argv)
    flags = [f for f in flags if f != "--"]
    data = args.data.expanduser().resolve()
    missing = missing_sources(data)
    if missing:
        print("missing footage; fetch it with:\n" + "\n".join(missing), file=sys.stderr)
        return 2
    for s in SOURCES:
        got = clone_commit(data / s.name)
        if got is not None and got != s.commit:
            print(f"warning: {s.name} is at {got[:12]}, the benchmark is pinned to {s.commit[:12]}",
                  file=sys.stderr)
    work = (args.work or data / ".cornermine-bench").expanduser().resolve()
    clips = stage(data, work / "root")
    out = args.out.resolve() if args.out else scan(work / "root", work, flags)
    df = labelled_corpus(out, clips)
    default = resolve_score("auto", df.columns)
    rows = benchmark_rows(df, numeric_columns(df), default, args.min_gap)
    n_crash = int(df.loc[df.is_crash, "clip"].nunique())
    print(f"{n_crash} crash clips, {df['clip'].nunique() - n_crash} normal clips, {len(df)} frames "
          f"({int((frame_truth(df.is_crash, df.frame) == 1).sum())} positive); scan flags: "
          f"{' '.join(flags) or '(defaults)'}")
    print(table(rows, args.markdown))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore::DeprecationWarning")
    sys.exit(main())
