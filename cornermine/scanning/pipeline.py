"""The per-chunk pipeline of one video: decode -> segment -> predict -> score -> rows.

:func:`score_chunks` streams a video in chunks of ``--batch`` frames, scores every frame
that has n predecessors, and commits its rows in parts of about ``flush_frames`` frames
(:mod:`cornermine.scanning.worker` keeps the video's bookkeeping: where it resumes, its
metadata, its last part and its final table). Part boundaries fall on chunk boundaries,
so a resumed video sees exactly the batches of an uninterrupted one.

Every step runs inside :func:`stage`, which tags any error with the stage it happened in,
so that a failed video says where it failed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa

from cornermine.config import ScanConfig
from cornermine.cues.video import CueScores, VideoCues, replay_tail
from cornermine.errors import (
    CornermineError,
    DiskFullError,
    VideoFailure,
    disk_full_error,
    is_disk_full,
)
from cornermine.predict.base import Predictor
from cornermine.relevance.ignore import load_ignore_mask
from cornermine.relevance.keyframes import Segmented
from cornermine.relevance.video import VideoRelevance
from cornermine.scanning.jobs import Job
from cornermine.scanning.lookahead import SegmentAhead
from cornermine.scanning.prefetch import prefetch
from cornermine.score import patch_grid, score_frames
from cornermine.segment.base import Segmenter
from cornermine.store.names import display_name
from cornermine.store.tables import (
    FLOAT_SCORE_COLUMNS,
    OBJECT_FIELDS,
    OBJECT_TYPE,
    VIDEO_SCHEMA,
    WHOLE_VIDEO_COLUMNS,
    write_part,
)
from cornermine.video.decode import VideoInfo, iter_chunks, to_analysis_grey
from cornermine.video.discover import VideoRef

log = logging.getLogger(__name__)

PREFETCH = 2  # decoded chunks the decode thread may hold ready
# The footer key of a part that holds the detector tracker's state after its last frame.
TRACKER_KEY = "detector_tracker"


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Re-raise any error inside as a VideoFailure of stage ``name``.

    A full disk is not a property of the video: DiskFullError passes through.
    """
    try:
        yield
    except (VideoFailure, DiskFullError):
        raise
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full_error(Path(getattr(exc, "filename", None) or "OUT")) from None
        raise VideoFailure(name, f"{type(exc).__name__}: {exc}") from exc
    except CornermineError as exc:
        raise VideoFailure(name, str(exc)) from exc
    except Exception as exc:  # noqa: BLE001 - one bad video must not stop the archive
        log.debug("%s failed", name, exc_info=True)
        raise VideoFailure(name, f"{type(exc).__name__}: {exc}") from exc


@dataclass(frozen=True)
class VideoStart:
    """One video as its chunks start: ``meta`` is the footer of its parts; ``parts`` parts
    are committed already, up to source frame ``last_done`` (-1: none, a fresh start)."""

    ref: VideoRef
    info: VideoInfo
    meta: dict
    parts: int = 0
    last_done: int = -1
    # the detector tracker's state after the last committed part (its footer's TRACKER_KEY)
    tracker_state: dict | None = None


@dataclass
class ChunkTally:
    """What the chunks of one video left: ``frames_seen`` decoded frames (after ``--fps``),
    ``scored`` of them scored in this run, ``last_src`` the source index of the last one,
    ``vfr_offset`` seconds at most between frame / fps and the times stored (a variable frame
    rate), ``parts`` parts committed in all, ``pending`` the rows not yet committed."""

    frames_seen: int = 0
    scored: int = 0
    last_src: int = -1
    vfr_offset: float = 0.0
    parts: int = 0
    pending: list[pa.Table] = field(default_factory=list)


def score_chunks(job: Job, start: VideoStart, predictor: Predictor, segmenter: Segmenter,
                 on_frames: Callable[[int], None] | None = None, detector=None) -> ChunkTally:
    """Score the chunks of ``start.ref`` and commit their rows part by part (``job.flush_frames``
    rows each); the rows of the last part are left in the tally. Frames up to
    ``start.last_done`` are committed: they are decoded and fed to the models' state again
    (the maps and cues are rebuilt from the last of them), but not scored or written.
    ``on_frames`` is told the number of frames of each decoded chunk. ``detector``
    (:class:`cornermine.detect.runner.YoloxDetector`, None for none) detects on every
    ``cfg.detect_every``-th frame of the video; its tracker's state goes into each part's footer
    and continues from ``start.tracker_state`` on a resume."""
    ref, info, meta, cfg = start.ref, start.info, start.meta, job.cfg
    out, flush_frames = Path(job.out), job.flush_frames
    n_parts, last_done = start.parts, start.last_done
    w, h = cfg.size
    grid = patch_grid(h, w, cfg.patch)
    stream = predictor.open_stream(cfg.history)  # this video's predictor state
    pending: list[pa.Table] = []
    pending_rows = frames_seen = scored_total = 0
    last_src = -1
    with stage("open"):
        ignore = load_ignore_mask(cfg.ignore_mask, cfg.size) if cfg.ignore_mask else None
    relevance = VideoRelevance(cfg, ignore)
    cues = VideoCues(h, w, cfg.relevant_ids, detector=detector is not None,
                     tracker_state=start.tracker_state)
    # The last committed chunks while resuming, (rgb, grey, scoreable positions, observed),
    # as few as hold cues.video.REPLAY_FRAMES scoreable frames: replayed to rebuild the maps and cues.
    skipped: list[tuple] = []
    vfr_offset = 0.0  # s: how far frame / fps is from the times stored (a variable frame rate)
    # Decode, grey conversion and the network's input resize run one thread ahead of the
    # models (memory: PREFETCH chunks), the segmenter one chunk ahead of the predictor and
    # scoring (scanning/lookahead.py). Only the segmenter reads the colour frames, so the chunks
    # hold them at its input size (a 1280x720 chunk of 16 frames: 44 -> 6 MB at 512x256).
    to_network = getattr(segmenter, "network_frames", None)

    def decoded() -> Iterator[tuple]:
        seen = 0  # frames of the video before this chunk: --detect-every counts from its start
        for c in iter_chunks(ref, cfg.batch, cfg.fps, cfg.image_fps):
            boxed = None
            if detector is not None:  # the detector reads the source frames, letterboxed here
                at = np.flatnonzero((seen + np.arange(len(c.frame))) % cfg.detect_every == 0)
                boxed = (at, detector.prepare(c.rgb[at]), c.rgb.shape[1:3])
            seen += len(c.frame)
            yield (replace(c, rgb=to_network(c.rgb)) if to_network else c,
                   to_analysis_grey(c.rgb, cfg.size), boxed)

    chunks = prefetch(decoded(), PREFETCH)
    detect = None if detector is None else partial(detect_chunk, detector)
    with SegmentAhead(relevance, segmenter, enabled=segmenter.name != "none",
                      detect=detect) as ahead:
        with stage("decode"):
            upcoming = next(chunks, None)
        index = -1  # of the chunk in hand; SegmentAhead keys its work by it
        while upcoming is not None:
            index += 1
            chunk, grey, boxed = upcoming
            vfr_offset = max(vfr_offset,
                             float(np.abs(chunk.time_s - chunk.frame / info.fps).max()))
            new = chunk.frame > last_done  # frames not yet committed
            if new.any() and skipped:  # resumed: the maps and cues of the frames before
                with stage("segment"):
                    replayed = relevance.replay(segmenter, skipped)
                with stage("score"):
                    for rel in replayed:
                        cues.chunk(rel)  # rebuilds the cues' state; its rows are committed
                skipped = []
            # after any replay, so that one thread at a time runs the segmenter
            ahead.submit(index, chunk.rgb, scored_positions(cfg.history, frames_seen, new),
                         frames_seen, boxed)
            with stage("score"):
                observed = relevance.observe(grey)  # every frame: the static-pixel estimate is streamed
            scoreable = scored_positions(cfg.history, frames_seen, np.ones(len(grey), bool))
            frames_seen += len(chunk.frame)
            last_src = int(chunk.frame[-1])
            if on_frames:
                on_frames(len(chunk.frame))
            with stage("predict"):  # always: a recurrent predictor replays committed frames
                prediction = stream.push(grey, new)
            pos, pred = prediction
            with stage("decode"):
                upcoming = next(chunks, None)
            if upcoming is not None and new.any():  # (a chunk after a skipped one replays first)
                ahead.submit(index + 1, upcoming[0].rgb,
                             scored_positions(cfg.history, frames_seen, upcoming[0].frame > last_done),
                             frames_seen, upcoming[2])
            if not new.any():
                skipped = replay_tail([*skipped, (chunk.rgb, grey, scoreable, observed)],
                                      cfg.seg_every)
                continue
            detections = None
            if detector is not None and len(pos):
                with stage("detect"):
                    found = ahead.take_detections(index, pos)
                    if found is None:  # not run ahead: detect here
                        found = detect_chunk(detector, boxed, pos)
                    detections = frame_detections(found, pos, w, h)
            scores, computed, cue_scores = score_chunk(
                chunk.rgb, grey, pred, pos, cfg, segmenter, relevance, cues, prediction.flows,
                prediction.splat, partial(ahead.take, index, pos), detections)
            sel = np.flatnonzero(new)
            scored = np.searchsorted(sel, pos)  # positions of scored frames among the new ones
            pending.append(chunk_rows(ref, chunk.frame[sel], chunk.time_s[sel], scored, scores,
                                      grid, computed, cue_scores))
            pending_rows += len(sel)
            scored_total += len(pos)
            if pending_rows >= flush_frames:
                with stage("store"):
                    write_part(out, ref.video_id, n_parts, pa.concat_tables(pending),
                               part_meta(meta, cues))
                n_parts += 1
                pending, pending_rows = [], 0
    return ChunkTally(frames_seen, scored_total, last_src, vfr_offset, n_parts, pending)


def part_meta(meta: dict, cues: VideoCues) -> dict:
    """The footer of a part: the video's metadata and, with a detector, its tracker's state
    after the part's last frame (what a resume continues from)."""
    state = cues.tracker_state()
    return meta if state is None else {**meta, TRACKER_KEY: state}


def detect_chunk(detector, boxed: tuple, pos: np.ndarray) -> dict:
    """position -> :class:`cornermine.detect.tracker.Detections` (boxes as fractions of the
    frame) for the frames at ``pos`` that the decode thread letterboxed: boxed = (positions
    (D,), (D, S, S, 3) uint8 letterboxed frames, (height, width) of the source)."""
    at, frames, (height, width) = boxed
    want = np.isin(at, pos)
    found = detector.detect(frames[want], int(height), int(width))
    return dict(zip((int(p) for p in at[want]), found))


def frame_detections(found: dict, pos: np.ndarray, width: int, height: int) -> list:
    """One entry per scored position: its detections in analysis pixels (``width`` x
    ``height``), or None where the detector skipped the frame (the tracker carries it)."""
    scale = np.array([width, height, width, height], np.float64)
    return [None if int(p) not in found else
            replace(found[int(p)], boxes=found[int(p)].boxes * scale) for p in pos]


def chunk_rows(ref: VideoRef, frames: np.ndarray, times: np.ndarray, scored: np.ndarray,
               scores, grid: tuple[int, int], computed: np.ndarray | None = None,
               cues: CueScores | None = None) -> pa.Table:
    """Arrow rows for one chunk; frames without a prediction get null scores.

    computed: (len(scored),) bool, whether the segmenter ran on each scored frame (None:
    no segmenter, so ``seg_keyframe`` stays null). cues: the scored frames' cue columns."""
    n = len(frames)
    cols: dict[str, pa.Array] = {
        "video_id": pa.array([ref.video_id] * n, pa.string()),
        "path": pa.array([display_name(str(ref.path))] * n, pa.string()),
        "frame": pa.array(frames, pa.int64()),
        "time_s": pa.array(times, pa.float64()),
    }
    unscored = ~np.isin(np.arange(n), scored)
    for name in FLOAT_SCORE_COLUMNS:
        full = np.full(n, np.nan)
        source = cues if name in CueScores.COLUMNS else scores
        if source is not None and name not in WHOLE_VIDEO_COLUMNS:  # those: at finalize
            full[scored] = getattr(source, name)
        # null, never NaN (unscored frames are NaN here too): a column the predictor does not
        # compute (eps_prime_splat without flow) reads as missing, and normalisation falls
        # back as for an older table
        cols[name] = pa.array(full, pa.float64(), mask=np.isnan(full))
    cells = grid[0] * grid[1]
    flat = np.zeros((n, cells), dtype=np.float32)
    if scores is not None:
        flat[scored] = scores.patch_eps_prime.reshape(len(scored), cells)
    offsets = pa.array(np.arange(n + 1, dtype=np.int32) * cells)
    cols["patch_eps_prime"] = pa.ListArray.from_arrays(offsets, pa.array(flat.ravel()),
                                                       mask=pa.array(unscored))
    key = np.zeros(n, dtype=bool)
    if computed is not None:
        key[scored] = computed
    cols["seg_keyframe"] = pa.array(key, pa.bool_(),
                                    mask=unscored if computed is not None else np.ones(n, bool))
    objects: list = [None] * n
    if cues is not None:
        for j, top in zip(scored, cues.objects):
            objects[j] = [dict(zip(OBJECT_FIELDS, o)) for o in top]
    cols["objects"] = pa.array(objects, pa.list_(OBJECT_TYPE))
    return pa.Table.from_pydict(cols, schema=VIDEO_SCHEMA)


def scored_positions(history: int, frames_seen: int, new: np.ndarray) -> np.ndarray:
    """(M,) int64 positions the predictor scores in the next chunk: those with ``history``
    predecessors (``frames_seen`` frames came before the chunk) and ``new`` ((N,) bool)."""
    pos = np.arange(max(0, history - frames_seen), len(new), dtype=np.int64)
    return pos[new[pos]]


def score_chunk(rgb, grey, pred, pos, cfg: ScanConfig, segmenter, relevance: VideoRelevance,
                cues: VideoCues, flows: np.ndarray | None, splat: np.ndarray | None = None,
                segmented: Callable[[], Segmented | None] = lambda: None,
                detections: list | None = None):
    """(scores of the frames at ``pos`` of one chunk (``pred`` their x_hat) or None if none,
    (M,) bool "segmenter ran" per scored frame or None without a segmenter, their cues).
    flows: the flow predictor's flows for these frames, which --seg-every, temporal
    consistency and the cues reuse; splat: its occlusion-aware predictions (``eps_prime_splat``);
    segmented: waits for these frames' segmentation if it ran ahead (None: segment here);
    detections: per scored frame its detections or None (:func:`frame_detections`), None
    without a detector."""
    if not len(pos):
        return None, None, None
    with stage("segment"):
        rel = relevance.chunk(segmenter, rgb, grey, pos, flows, segmented=segmented())
    with stage("score"):
        return (score_frames(pred, grey[pos], rel.mask, cfg.blur, cfg.patch, rel.maps, splat),
                rel.computed, cues.chunk(rel, detections))
