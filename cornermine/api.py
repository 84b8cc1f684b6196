"""The Python API: compose the stages from a config. The CLI is a thin layer over it.

>>> from cornermine import ScanConfig, scan, read_corpus
>>> summary = scan(["/data/drives"], "/data/cm_out", ScanConfig(segmenter="none"))
>>> df = read_corpus("/data/cm_out")          # one row per frame, with eps
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import pandas as pd
import pyarrow.parquet as pq
from tqdm import tqdm

from .config import ScanConfig, config_hash
from .errors import CornermineError, DiskFullError, InputError, StoreError
from .normalize import build_corpus
from .pipeline import VideoResult, process_video
from .predict import build_predictor
from .segment import build_segmenter
from .store import (
    CORPUS_FILE, read_errors, read_meta, video_table_path, video_tables, write_errors,
)
from .video import VideoRef, discover, file_fingerprint

log = logging.getLogger(__name__)


@dataclass
class ScanSummary:
    """What a scan did. ``fps`` is scored-and-decoded frames per wall second."""

    out: Path
    videos_found: int = 0
    videos_scanned: int = 0
    videos_skipped: int = 0
    videos_failed: int = 0
    videos_pruned: int = 0
    frames_scanned: int = 0
    seconds: float = 0.0
    failures: list[dict] = field(default_factory=list)
    corpus: dict = field(default_factory=dict)
    top: list[dict] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return self.frames_scanned / self.seconds if self.seconds > 0 else 0.0


def _show_progress(progress: bool | None) -> bool:
    if progress is None:
        return sys.stdout.isatty() and sys.stderr.isatty()
    return progress


def is_done(out: Path, ref: VideoRef, chash: str, fingerprint: dict) -> bool:
    """Whether ``ref`` already has a complete table for this config and content."""
    path = video_table_path(out, ref.video_id)
    if not path.exists():
        return False
    try:
        meta = read_meta(path)
    except StoreError:
        return False
    return meta.get("config_hash") == chash and meta.get("fingerprint") == fingerprint


def resolve_models(cfg: ScanConfig):
    """Build the predictor and segmenter (fails before any decoding) and return
    the config with their fingerprints filled in."""
    segmenter = build_segmenter(cfg)
    predictor = build_predictor(cfg)
    fps = (("predictor", predictor.fingerprint), ("segmenter", segmenter.fingerprint))
    return cfg.replace(model_fingerprints=fps), predictor, segmenter


def scan(roots: Sequence[str | Path], out: str | Path, cfg: ScanConfig | None = None, *,
         progress: bool | None = None, prune: bool = False) -> ScanSummary:
    """Scan every video below ``roots`` into ``out`` and rebuild the corpus.

    Videos whose table already matches their content and the configuration
    are skipped. A video that fails is recorded in ``out/errors.parquet``
    and the scan goes on. Returns a :class:`ScanSummary`.
    """
    cfg = cfg or ScanConfig()
    out = Path(out)
    t0 = time.perf_counter()
    refs = discover(roots)
    cfg, predictor, segmenter = resolve_models(cfg)
    chash = config_hash(cfg)
    out.mkdir(parents=True, exist_ok=True)
    summary = ScanSummary(out=out, videos_found=len(refs))
    show = _show_progress(progress)
    errors = [r for r in read_errors(out).to_pylist()
              if r["video_id"] not in {ref.video_id for ref in refs}]
    with tqdm(total=len(refs), desc="videos", unit="video", disable=not show, position=0) as vbar:
        for ref in refs:
            vbar.set_postfix_str(ref.rel_path[-40:])
            try:
                fingerprint = file_fingerprint(ref.path)
            except OSError as exc:
                errors.append(_failure(ref, "discover", f"cannot read: {exc.strerror}", {}, chash))
                summary.videos_failed += 1
                vbar.update()
                continue
            if is_done(out, ref, chash, fingerprint):
                summary.videos_skipped += 1
                vbar.update()
                continue
            try:
                result = _run_one(ref, out, cfg, chash, fingerprint, predictor, segmenter, show)
            except DiskFullError:
                raise
            except InputError as exc:
                errors.append(_failure(ref, "decode", str(exc), fingerprint, chash))
                summary.videos_failed += 1
            except CornermineError as exc:
                errors.append(_failure(ref, "score", str(exc), fingerprint, chash))
                summary.videos_failed += 1
            else:
                summary.videos_scanned += 1
                summary.frames_scanned += result.frames
            vbar.update()
    if prune:
        summary.videos_pruned = prune_missing(out, refs)
    write_errors(out, errors)
    summary.failures = [e for e in errors if e["video_id"] in {r.video_id for r in refs}]
    summary.corpus = build_corpus(out)
    summary.top = top_frames(out, 5)
    summary.seconds = time.perf_counter() - t0
    return summary


def _run_one(ref, out, cfg, chash, fingerprint, predictor, segmenter, show) -> VideoResult:
    with tqdm(desc=ref.rel_path[-30:], unit="frame", disable=not show, position=1,
              leave=False) as fbar:
        return process_video(ref, out, cfg, chash, fingerprint, predictor, segmenter,
                             on_frames=fbar.update)


def _failure(ref: VideoRef, stage: str, reason: str, fingerprint: dict, chash: str) -> dict:
    log.warning("%s failed at %s: %s", ref.path, stage, reason)
    return {"video_id": ref.video_id, "path": str(ref.path), "stage": stage, "reason": reason,
            "fingerprint": str(fingerprint), "config_hash": chash}


def prune_missing(out: Path, refs: list[VideoRef]) -> int:
    """Delete tables of videos that were not discovered; returns how many."""
    keep = {r.video_id for r in refs}
    gone = [p for p in video_tables(out) if p.stem not in keep]
    for p in gone:
        p.unlink()
    return len(gone)


def normalize(out: str | Path) -> dict:
    """Rebuild ``out/corpus.parquet`` from stored eps' without running any model."""
    return build_corpus(Path(out))


def read_corpus(out: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """The corpus table as a DataFrame (one row per frame)."""
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        raise StoreError(f"{path} does not exist; run `cornermine scan` first")
    return pq.read_table(path, columns=columns).to_pandas()


def top_frames(out: str | Path, k: int = 5) -> list[dict]:
    """The k frames with the highest eps in the corpus."""
    df = read_corpus(out, columns=["path", "frame", "time_s", "eps", "eps_prime"])
    return df.dropna(subset=["eps"]).nlargest(k, "eps").to_dict("records")
