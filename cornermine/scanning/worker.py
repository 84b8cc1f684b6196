"""One unit of work: decode -> segment -> predict -> score -> store, for one video.

``process_video`` streams the video in chunks, scores every frame that has
n predecessors, and commits its rows in parts of about ``flush_frames``
frames (``--checkpoint-frames``, default 512: the resume granularity, so a
kill loses at most that many frames of model work per video in progress).
A killed scan resumes a video from its last committed part: the video is
decoded again from the start (cheap), but segmentation and prediction run
only for frames that are not yet committed. Part boundaries fall on chunk
boundaries, so a resumed video sees exactly the batches of an uninterrupted one.

A video fails as a whole: any error is raised as :class:`VideoFailure` with
the stage it happened in, and its parts are removed, so no partial rows of
it ever reach the corpus. A video whose decoding stops short of the frame
count its container declares (a truncated or corrupt file) is such a failure.

:class:`VideoWorker` holds the models once and turns one :class:`Task` into
an :class:`Outcome`; the executors run workers locally or on Ray.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.config import ScanConfig
from cornermine.cues.fuse import FUSED_INPUTS, fused_score
from cornermine.cues.video import CueScores, VideoCues, replay_tail
from cornermine.errors import (
    CornermineError,
    DiskFullError,
    InputError,
    ModelError,
    VideoFailure,
    disk_full_error,
    is_disk_full,
)
from cornermine.predict.base import Predictor
from cornermine.predict.registry import build_predictor
from cornermine.relevance.ignore import ignore_mask_fingerprint, load_ignore_mask
from cornermine.relevance.keyframes import Segmented
from cornermine.relevance.video import VideoRelevance
from cornermine.scanning.allocator import limit_malloc_arenas
from cornermine.scanning.lookahead import SegmentAhead
from cornermine.scanning.prefetch import prefetch
from cornermine.score import patch_grid, score_frames
from cornermine.segment.base import Segmenter
from cornermine.segment.build import build_segmenter
from cornermine.store.tables import (
    FLOAT_SCORE_COLUMNS,
    OBJECT_TYPE,
    VIDEO_SCHEMA,
    WHOLE_VIDEO_COLUMNS,
    drop_parts,
    finalize_video,
    part_files,
    read_meta,
    read_part_columns,
    write_part,
)
from cornermine.version import __version__
from cornermine.video.decode import VideoInfo, iter_chunks, probe, to_analysis_grey
from cornermine.video.discover import VideoRef
from cornermine.video.identity import file_fingerprint, same_content

log = logging.getLogger(__name__)

FLUSH_FRAMES = 512  # frames per committed part: the resume granularity
PREFETCH = 2  # decoded chunks the decode thread may hold ready

# Stages whose failures depend only on the file's bytes and the config: an
# unchanged file that failed there is not retried (unless --retry-failed).
INPUT_STAGES = frozenset({"open", "decode"})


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


def with_whole_hash(ref: VideoRef, fingerprint: dict) -> dict:
    """``fingerprint`` with ``full`` (sha256 of every byte), which the table records so that
    ``scan --verify full`` can later tell an edit anywhere in the file. One sequential read,
    little beside decoding and scoring the whole video; InputError when the file changed
    since it was planned (the next run takes it)."""
    if fingerprint.get("full"):
        return fingerprint
    now = file_fingerprint(ref.path, full=True)
    if not same_content(now, fingerprint):
        raise InputError(f"{ref.path} changed while the scan ran; the next scan takes it")
    return {**fingerprint, "full": now["full"]}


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
          scores, grid: tuple[int, int], computed: np.ndarray | None = None,
          cues: CueScores | None = None) -> pa.Table:
    """Arrow rows for one chunk; frames without a prediction get null scores.

    computed: (len(scored),) bool, whether the segmenter ran on each scored frame (None:
    no segmenter, so ``seg_keyframe`` stays null). cues: the scored frames' cue columns."""
    n = len(frames)
    cols: dict[str, pa.Array] = {
        "video_id": pa.array([ref.video_id] * n, pa.string()),
        "path": pa.array([str(ref.path)] * n, pa.string()),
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
            objects[j] = [dict(zip(("x0", "y0", "x1", "y1", "score", "event"), o)) for o in top]
    cols["objects"] = pa.array(objects, pa.list_(OBJECT_TYPE))
    return pa.Table.from_pydict(cols, schema=VIDEO_SCHEMA)


def process_video(ref: VideoRef, out: Path, cfg: ScanConfig, chash: str, fingerprint: dict,
                  predictor: Predictor, segmenter: Segmenter,
                  on_frames: Callable[[int], None] | None = None,
                  flush_frames: int = FLUSH_FRAMES) -> VideoResult:
    """Score every frame of ``ref`` and commit ``scores/<video_id>.parquet``.

    Raises VideoFailure (with its stage) when the video cannot be opened or
    fully decoded, is no longer than the history, or a model fails on it; its
    partial rows are then removed. DiskFullError passes through and keeps the
    committed parts, so that a later run resumes.
    """
    try:
        return _process(ref, out, cfg, chash, fingerprint, predictor, segmenter, on_frames,
                        flush_frames)
    except VideoFailure:
        drop_parts(out, ref.video_id)
        raise


def _process(ref, out, cfg, chash, fingerprint, predictor, segmenter, on_frames,
             flush_frames) -> VideoResult:
    t0 = time.perf_counter()
    with stage("open"):
        info = probe(ref, cfg.image_fps)
        fingerprint = with_whole_hash(ref, fingerprint)
    meta = video_meta(ref, info, cfg, chash, fingerprint)
    w, h = cfg.size
    grid = patch_grid(h, w, cfg.patch)
    n_parts, last_done = _resume_point(out, ref, chash, fingerprint)
    if n_parts:
        log.info("resuming %s after frame %d (%d part(s) committed)", ref.path, last_done, n_parts)
    stream = predictor.open_stream(cfg.history)  # this video's predictor state
    pending: list[pa.Table] = []
    pending_rows = frames_seen = scored_total = 0
    last_src = -1
    with stage("open"):
        ignore = load_ignore_mask(cfg.ignore_mask, cfg.size) if cfg.ignore_mask else None
    relevance = VideoRelevance(cfg, ignore)
    cues = VideoCues(h, w, cfg.relevant_ids)
    # The last committed chunks while resuming, (rgb, grey, scoreable positions, observed),
    # as few as hold cues.video.REPLAY_FRAMES scoreable frames: replayed to rebuild the maps and cues.
    skipped: list[tuple] = []
    vfr_offset = 0.0  # s: how far frame / fps is from the times stored (a variable frame rate)
    # Decode, grey conversion and the network's input resize run one thread ahead of the
    # models (memory: PREFETCH chunks), the segmenter one chunk ahead of the predictor and
    # scoring (scanning/lookahead.py). Only the segmenter reads the colour frames, so the chunks
    # hold them at its input size (a 1280x720 chunk of 16 frames: 44 -> 6 MB at 512x256).
    to_network = getattr(segmenter, "network_frames", None)
    chunks = prefetch(((replace(c, rgb=to_network(c.rgb)) if to_network else c,
                        to_analysis_grey(c.rgb, cfg.size))
                       for c in iter_chunks(ref, cfg.batch, cfg.fps, cfg.image_fps)), PREFETCH)
    with SegmentAhead(relevance, segmenter, enabled=segmenter.name != "none") as ahead:
        with stage("decode"):
            upcoming = next(chunks, None)
        index = -1  # of the chunk in hand; SegmentAhead keys its work by it
        while upcoming is not None:
            index += 1
            chunk, grey = upcoming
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
            ahead.submit(index, chunk.rgb, scored_positions(cfg.history, frames_seen, new))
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
                             scored_positions(cfg.history, frames_seen, upcoming[0].frame > last_done))
            if not new.any():
                skipped = replay_tail([*skipped, (chunk.rgb, grey, scoreable, observed)])
                continue
            scores, computed, cue_scores = _score_chunk(
                chunk.rgb, grey, pred, pos, cfg, segmenter, relevance, cues, prediction.flows,
                prediction.splat, lambda: ahead.take(index, pos))
            sel = np.flatnonzero(new)
            scored = np.searchsorted(sel, pos)  # positions of scored frames among the new ones
            pending.append(_rows(ref, chunk.frame[sel], chunk.time_s[sel], scored, scores, grid,
                                 computed, cue_scores))
            pending_rows += len(sel)
            scored_total += len(pos)
            if pending_rows >= flush_frames:
                with stage("store"):
                    write_part(out, ref.video_id, n_parts, pa.concat_tables(pending), meta)
                n_parts += 1
                pending, pending_rows = [], 0
    check_complete(ref, info, cfg, frames_seen, last_src)
    if vfr_offset > 0.5 / info.fps:
        log.warning("%s has a variable frame rate: time_s follows its container's timestamps "
                    "(frame / fps would be up to %.2f s off); export cuts --before/--after at its "
                    "average %.3g frames/s", ref.path, vfr_offset, info.fps,
                    extra={"event": "variable_frame_rate", "video_id": ref.video_id})
        meta["variable_frame_rate"] = {"max_offset_s": round(vfr_offset, 6)}
    with stage("store"):
        if pending:
            write_part(out, ref.video_id, n_parts, pa.concat_tables(pending), meta)
        meta["frames"] = frames_seen  # kept frames, after --fps resampling
        columns = read_part_columns(out, ref.video_id, list(FUSED_INPUTS))
    with stage("score"):
        whole = {"eps_fused": fused_score(columns)}
    with stage("store"):
        path = finalize_video(out, ref.video_id, meta, whole)
    return VideoResult(ref, path, frames_seen, scored_total, time.perf_counter() - t0)


def scored_positions(history: int, frames_seen: int, new: np.ndarray) -> np.ndarray:
    """(M,) int64 positions the predictor scores in the next chunk: those with ``history``
    predecessors (``frames_seen`` frames came before the chunk) and ``new`` ((N,) bool)."""
    pos = np.arange(max(0, history - frames_seen), len(new), dtype=np.int64)
    return pos[new[pos]]


def _score_chunk(rgb, grey, pred, pos, cfg: ScanConfig, segmenter, relevance: VideoRelevance,
                 cues: VideoCues, flows: np.ndarray | None, splat: np.ndarray | None = None,
                 segmented: Callable[[], Segmented | None] = lambda: None):
    """(scores of the frames at ``pos`` of one chunk (``pred`` their x_hat) or None if none,
    (M,) bool "segmenter ran" per scored frame or None without a segmenter, their cues).
    flows: the flow predictor's flows for these frames, which --seg-every, temporal
    consistency and the cues reuse; splat: its occlusion-aware predictions (``eps_prime_splat``);
    segmented: waits for these frames' segmentation if it ran ahead (None: segment here)."""
    if not len(pos):
        return None, None, None
    with stage("segment"):
        rel = relevance.chunk(segmenter, rgb, grey, pos, flows, segmented=segmented())
    with stage("score"):
        return (score_frames(pred, grey[pos], rel.mask, cfg.blur, cfg.patch, rel.maps, splat),
                rel.computed, cues.chunk(rel))


def build_models(cfg: ScanConfig, threads: int | None = None
                 ) -> tuple[ScanConfig, Predictor, Segmenter]:
    """The one place a scan builds its models, for the driver (:func:`cornermine.api.scan`)
    and for every executor's worker: (``cfg`` with the models' fingerprints filled in,
    predictor, segmenter). Weights are resolved and loaded here, so a missing or corrupt
    model fails before any video is decoded. threads: torch CPU threads (None: torch's)."""
    segmenter = build_segmenter(cfg, threads=threads)
    predictor = build_predictor(cfg)
    return (cfg.replace(model_fingerprints=scan_fingerprints(cfg, predictor, segmenter)),
            predictor, segmenter)


def scan_fingerprints(cfg: ScanConfig, predictor: Predictor, segmenter: Segmenter
                      ) -> tuple[tuple[str, str], ...]:
    """What the scores depend on beyond the config's values: the models' fingerprints and the
    content hash of the ``--ignore-mask`` file (checked here, so a bad one fails first)."""
    got = [("predictor", predictor.fingerprint), ("segmenter", segmenter.fingerprint)]
    if cfg.ignore_mask:
        load_ignore_mask(cfg.ignore_mask, cfg.size)
        got.append(("ignore_mask", ignore_mask_fingerprint(cfg.ignore_mask)))
    return tuple(sorted(got))  # the order ScanConfig.from_dict gives


def check_complete(ref: VideoRef, info: VideoInfo, cfg: ScanConfig, frames_seen: int,
                   last_src: int) -> None:
    """Fail a video that is too short to score or decodes fewer frames than declared.

    Decoding counts as complete when it reached the container's declared
    frame count minus a tolerance of 1 % (at least 2 frames, plus the frames
    that ``--fps`` drops at the end); a count of 0 means "unknown" and is
    not checked.
    """
    if frames_seen <= cfg.history:
        raise VideoFailure("decode", f"{ref.path} has {frames_seen} frame(s) after decoding, "
                                     f"not more than --history {cfg.history}: nothing to score")
    declared = info.frame_count
    if ref.kind != "file" or declared <= 0:
        return
    step = math.ceil(info.fps / cfg.fps) if cfg.fps and cfg.fps < info.fps else 1
    tolerance = max(2, declared // 100) + step
    if last_src + 1 < declared - tolerance:
        raise VideoFailure("decode", f"{ref.path} is truncated or corrupt: decoding stopped "
                                     f"after frame {last_src + 1} of the {declared} its "
                                     "container declares")


@dataclass(frozen=True)
class Job:
    """What every worker of one scan shares. ``cfg`` carries the model
    fingerprints the driver resolved; a worker whose models differ refuses."""

    out: str
    cfg: ScanConfig
    chash: str
    flush_frames: int = FLUSH_FRAMES


@dataclass(frozen=True)
class Task:
    """One video to process: only its reference and fingerprint cross processes."""

    ref: VideoRef
    fingerprint: dict


@dataclass(frozen=True)
class Outcome:
    """The result of one task. ``ok`` False: ``stage``/``reason`` say why.
    ``disk_full`` True: the output device is full and the scan must stop."""

    video_id: str
    ok: bool
    frames: int = 0
    scored_frames: int = 0
    seconds: float = 0.0
    stage: str = ""
    reason: str = ""
    disk_full: bool = False
    worker: str = ""


class VideoWorker:
    """Holds the predictor and segmenter once and processes tasks one by one.

    models: an already built ``(predictor, segmenter)`` pair to reuse (the
    local executor passes the driver's); None builds them from ``job.cfg``.
    """

    def __init__(self, job: Job, models: tuple | None = None, threads: int | None = None,
                 name: str = "local") -> None:
        self.job = job
        self.name = name
        if models is None:  # a worker process of its own (Ray): its threads start here too
            limit_malloc_arenas()
            built, predictor, segmenter = build_models(job.cfg, threads=threads)
            got = built.model_fingerprints
            if got != tuple(job.cfg.model_fingerprints):
                raise ModelError(f"worker {name} loaded different models than the driver: "
                                 f"{dict(got)} != {dict(job.cfg.model_fingerprints)}")
            models = (predictor, segmenter)
        self.predictor, self.segmenter = models

    def run(self, task: Task, on_frames: Callable[[int], None] | None = None) -> Outcome:
        """Process one video; never raises for a per-video problem."""
        ref = task.ref
        log.info("video started: %s", ref.path, extra={"event": "video_started",
                                                        "video_id": ref.video_id})
        try:
            r = process_video(ref, Path(self.job.out), self.job.cfg, self.job.chash,
                              task.fingerprint, self.predictor, self.segmenter,
                              on_frames=on_frames, flush_frames=self.job.flush_frames)
        except VideoFailure as exc:
            return Outcome(ref.video_id, False, stage=exc.stage, reason=exc.reason,
                           worker=self.name)
        except DiskFullError as exc:
            return Outcome(ref.video_id, False, stage="store", reason=str(exc), disk_full=True,
                           worker=self.name)
        return Outcome(ref.video_id, True, r.frames, r.scored_frames, r.seconds, worker=self.name)
