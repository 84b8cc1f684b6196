"""One unit of work: decode -> segment -> predict -> score -> store, for one video.

``process_video`` streams the video in chunks, scores every frame that has
n predecessors, and commits its rows in parts of about ``flush_frames``
frames. A killed scan resumes a video from its last committed part: the
video is decoded again from the start (cheap), but segmentation and
prediction run only for frames that are not yet committed.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .config import ScanConfig
from .errors import InputError
from .predict import HistoryWindows, Predictor
from .score import patch_grid, score_frames
from .segment import Segmenter, relevant_mask
from .store import (
    FLOAT_SCORE_COLUMNS, VIDEO_SCHEMA, drop_parts, finalize_video, part_files, read_meta,
    write_part,
)
from .video import VideoInfo, VideoRef, iter_chunks, probe, to_analysis_grey

log = logging.getLogger(__name__)

FLUSH_FRAMES = 512  # frames per committed part: the resume granularity


@dataclass(frozen=True)
class VideoResult:
    """What one processed video produced; ``seconds`` is wall time."""

    ref: VideoRef
    table: Path
    frames: int
    scored_frames: int
    seconds: float


def video_meta(ref: VideoRef, info: VideoInfo, cfg: ScanConfig, chash: str,
               fingerprint: dict) -> dict:
    """The metadata stored in the footer of a video's table and its parts."""
    w, h = cfg.size
    return {
        "cornermine_version": __version__,
        "video_id": ref.video_id,
        "path": str(ref.path),
        "rel_path": ref.rel_path,
        "kind": ref.kind,
        "source": {"fps": info.fps, "frame_count": info.frame_count,
                   "width": info.width, "height": info.height},
        "fingerprint": fingerprint,
        "config": cfg.to_dict(),
        "config_hash": chash,
        "patch_grid": list(patch_grid(h, w, cfg.patch)),
    }


def _resume_point(out: Path, ref: VideoRef, chash: str, fingerprint: dict) -> tuple[int, int]:
    """(number of committed parts, last committed source frame or -1)."""
    parts = part_files(out, ref.video_id)
    if not parts:
        return 0, -1
    try:
        meta = read_meta(parts[-1])
        same = meta["config_hash"] == chash and meta["fingerprint"] == fingerprint
        last = pq.read_table(parts[-1], columns=["frame"])["frame"]
    except Exception:  # noqa: BLE001 - any unreadable part means start over
        same = False
    if not same or len(last) == 0:
        drop_parts(out, ref.video_id)
        return 0, -1
    return len(parts), int(last[-1].as_py())


def _rows(ref: VideoRef, frames: np.ndarray, times: np.ndarray, scored: np.ndarray,
          scores, grid: tuple[int, int]) -> pa.Table:
    """Arrow rows for one chunk; frames without a prediction get null scores."""
    n = len(frames)
    cols: dict[str, pa.Array] = {
        "video_id": pa.array([ref.video_id] * n, pa.string()),
        "path": pa.array([str(ref.path)] * n, pa.string()),
        "frame": pa.array(frames, pa.int64()),
        "time_s": pa.array(times, pa.float64()),
    }
    for name in FLOAT_SCORE_COLUMNS:
        full = np.full(n, np.nan)
        if scores is not None:
            full[scored] = getattr(scores, name)
        cols[name] = pa.array(full, pa.float64(), mask=~np.isin(np.arange(n), scored))
    cells = grid[0] * grid[1]
    flat = np.zeros((n, cells), dtype=np.float32)
    if scores is not None:
        flat[scored] = scores.patch_eps_prime.reshape(len(scored), cells)
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * cells)
    null = pa.array(~np.isin(np.arange(n), scored))
    cols["patch_eps_prime"] = pa.ListArray.from_arrays(offsets, pa.array(flat.ravel()), mask=null)
    return pa.Table.from_pydict(cols, schema=VIDEO_SCHEMA)


def process_video(ref: VideoRef, out: Path, cfg: ScanConfig, chash: str, fingerprint: dict,
                  predictor: Predictor, segmenter: Segmenter,
                  on_frames: Callable[[int], None] | None = None,
                  flush_frames: int = FLUSH_FRAMES) -> VideoResult:
    """Score every frame of ``ref`` and commit ``scores/<video_id>.parquet``.

    Raises InputError when the video cannot be decoded or is no longer than
    the history; its partial rows are then removed.
    """
    t0 = time.perf_counter()
    info = probe(ref, cfg.image_fps)
    meta = video_meta(ref, info, cfg, chash, fingerprint)
    w, h = cfg.size
    grid = patch_grid(h, w, cfg.patch)
    n_parts, last_done = _resume_point(out, ref, chash, fingerprint)
    history = HistoryWindows(cfg.history)
    pending: list[pa.Table] = []
    pending_rows = frames_seen = scored_total = 0
    try:
        for chunk in iter_chunks(ref, cfg.batch, cfg.fps, cfg.image_fps):
            grey = to_analysis_grey(chunk.rgb, cfg.size)
            windows, pos = history.push(grey)
            frames_seen += len(chunk.frame)
            new = chunk.frame > last_done  # frames not yet committed
            if on_frames:
                on_frames(len(chunk.frame))
            if not new.any():
                continue
            keep = new[pos]
            windows, pos = windows[keep], pos[keep]
            scores = None
            if len(pos):
                maps = segmenter.segment(chunk.rgb[pos], (h, w))
                mask = relevant_mask(maps, cfg.relevant_ids, (len(pos), h, w))
                pred = predictor.predict(windows)
                scores = score_frames(pred, grey[pos], mask, cfg.blur, cfg.patch)
            sel = np.flatnonzero(new)
            # positions of scored frames within the selected (new) frames
            scored = np.searchsorted(sel, pos)
            pending.append(_rows(ref, chunk.frame[sel], chunk.time_s[sel], scored, scores, grid))
            pending_rows += len(sel)
            scored_total += len(pos)
            if pending_rows >= flush_frames:
                write_part(out, ref.video_id, n_parts, pa.concat_tables(pending), meta)
                n_parts += 1
                pending, pending_rows = [], 0
        if frames_seen <= cfg.history:
            raise InputError(f"{ref.path} has {frames_seen} frame(s) after decoding, "
                             f"not more than --history {cfg.history}: nothing to score")
        if pending:
            write_part(out, ref.video_id, n_parts, pa.concat_tables(pending), meta)
        meta["frames"] = frames_seen  # kept frames, after --fps resampling
        path = finalize_video(out, ref.video_id, meta)
    except InputError:
        drop_parts(out, ref.video_id)
        raise
    return VideoResult(ref, path, frames_seen, scored_total, time.perf_counter() - t0)
