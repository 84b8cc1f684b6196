"""One video end to end, and its bookkeeping: where it resumes, its metadata, its final table.

``process_video`` hands the chunks to the per-chunk pipeline (:mod:`cornermine.scanning.pipeline`),
which commits the video's rows in parts of about ``flush_frames`` frames (``--checkpoint-frames``,
default 512: the resume granularity, so a kill loses at most that many frames of model work
per video in progress). A killed scan resumes a video from its last committed part: the video
is decoded again from the start (cheap), but segmentation and prediction run only for frames
that are not yet committed.

A video fails as a whole: any error is raised as :class:`VideoFailure` with the stage it
happened in, and its parts are removed, so no partial rows of it ever reach the corpus. A
video whose decoding stops short of the frame count its container declares (a truncated or
corrupt file) is such a failure.

:class:`VideoWorker` holds the models once and turns one :class:`Task` into an
:class:`Outcome`; the executors run workers locally or on Ray.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.config import FLUSH_FRAMES, ScanConfig
from cornermine.corpus.table_meta import TableMeta
from cornermine.cues.fuse import FUSED_INPUTS, fused_score
from cornermine.detect.runner import YoloxDetector, build_detector
from cornermine.errors import DiskFullError, InputError, ModelError, VideoFailure
from cornermine.predict.base import Predictor
from cornermine.predict.registry import build_predictor
from cornermine.relevance.ignore import ignore_mask_fingerprint, load_ignore_mask
from cornermine.scanning.allocator import limit_malloc_arenas
from cornermine.scanning.jobs import TOO_SHORT_STAGE, Job, Outcome, Task
from cornermine.scanning.pipeline import TRACKER_KEY, VideoStart, score_chunks, stage
from cornermine.score import patch_grid
from cornermine.segment.base import Segmenter
from cornermine.segment.build import build_segmenter
from cornermine.store.tables import (
    OBJECTS_VERSION,
    OBJECTS_VERSION_KEY,
    drop_parts,
    finalize_video,
    part_files,
    read_meta,
    read_part_columns,
    write_part,
)
from cornermine.version import __version__
from cornermine.video.decode import VideoInfo, probe
from cornermine.video.discover import VideoRef
from cornermine.video.identity import file_fingerprint, same_content

log = logging.getLogger(__name__)

__all__ = ["FLUSH_FRAMES", "Job", "Outcome", "Task", "VideoResult", "VideoWorker", "build_models",
           "check_complete", "process_video", "resume_point", "scan_fingerprints", "video_meta",
           "with_whole_hash"]


@dataclass(frozen=True)
class VideoResult:
    """What one processed video produced; ``seconds`` is wall time."""

    ref: VideoRef
    table: Path
    frames: int
    scored_frames: int
    seconds: float


def video_meta(ref: VideoRef, info: VideoInfo, cfg: ScanConfig, fingerprint: dict) -> dict:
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
        "config_hash": cfg.config_hash,
        "patch_grid": list(patch_grid(h, w, cfg.patch)),
        OBJECTS_VERSION_KEY: OBJECTS_VERSION,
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


def resume_point(out: Path, ref: VideoRef, cfg: ScanConfig, fingerprint: dict
                 ) -> tuple[int, int, dict | None]:
    """(number of committed parts, last committed source frame or -1, the detector tracker's
    state after it or None)."""
    parts = part_files(out, ref.video_id)
    if not parts:
        return 0, -1, None
    try:
        raw = read_meta(parts[-1])
        facts = TableMeta.from_dict(raw, parts[-1])
        same = facts.config_hash == cfg.config_hash and facts.fingerprint == fingerprint
        # a part of a scan with a detector that lacks its tracker state cannot be continued
        state = raw.get(TRACKER_KEY)
        same = same and (cfg.detector_kind == "none" or isinstance(state, dict))
        last = pq.read_table(parts[-1], columns=["frame"])["frame"]
    except Exception:  # noqa: BLE001 - any unreadable part means start over
        same = False
    if not same or len(last) == 0:
        drop_parts(out, ref.video_id)
        return 0, -1, None
    return len(parts), int(last[-1].as_py()), state


def process_video(job: Job, task: Task, predictor: Predictor, segmenter: Segmenter,
                  on_frames: Callable[[int], None] | None = None, detector=None) -> VideoResult:
    """Score every frame of ``task.ref`` and commit ``scores/<video_id>.parquet`` in
    ``job.out``; ``on_frames`` is told the frames of each decoded chunk.

    Raises VideoFailure (with its stage) when the video cannot be opened or
    fully decoded, is no longer than the history, or a model fails on it; its
    partial rows are then removed. DiskFullError passes through and keeps the
    committed parts, so that a later run resumes. ``detector``: the object detector
    (None for none).
    """
    try:
        return _process(job, task, predictor, segmenter, on_frames, detector)
    except VideoFailure:
        drop_parts(Path(job.out), task.ref.video_id)
        raise


def _process(job: Job, task: Task, predictor: Predictor, segmenter: Segmenter,
             on_frames: Callable[[int], None] | None, detector) -> VideoResult:
    t0 = time.perf_counter()
    ref, out, cfg = task.ref, Path(job.out), job.cfg
    with stage("open"):
        info = probe(ref, cfg.image_fps)
        fingerprint = with_whole_hash(ref, task.fingerprint)
    meta = video_meta(ref, info, cfg, fingerprint)
    n_parts, last_done, tracker_state = resume_point(out, ref, cfg, fingerprint)
    if n_parts:
        log.info("resuming %s after frame %d (%d part(s) committed)", ref.path, last_done, n_parts)
    tally = score_chunks(job, VideoStart(ref, info, meta, n_parts, last_done, tracker_state),
                         predictor, segmenter, on_frames, detector)
    check_complete(ref, info, cfg, tally.frames_seen, tally.last_src)
    if tally.vfr_offset > 0.5 / info.fps:
        log.warning("%s has a variable frame rate: time_s follows its container's timestamps "
                    "(frame / fps would be up to %.2f s off); export cuts --before/--after at its "
                    "average %.3g frames/s", ref.path, tally.vfr_offset, info.fps,
                    extra={"event": "variable_frame_rate", "video_id": ref.video_id})
        meta["variable_frame_rate"] = {"max_offset_s": round(tally.vfr_offset, 6)}
    with stage("store"):
        if tally.pending:
            write_part(out, ref.video_id, tally.parts, pa.concat_tables(tally.pending), meta)
        meta["frames"] = tally.frames_seen  # kept frames, after --fps resampling
        columns = read_part_columns(out, ref.video_id, list(FUSED_INPUTS))
    with stage("score"):
        whole = {"eps_fused": fused_score(columns)}
    with stage("store"):
        path = finalize_video(out, ref.video_id, meta, whole)
    return VideoResult(ref, path, tally.frames_seen, tally.scored, time.perf_counter() - t0)


def build_models(cfg: ScanConfig, threads: int | None = None
                 ) -> tuple[ScanConfig, Predictor, Segmenter, YoloxDetector | None]:
    """The one place a scan builds its models, for the driver (:func:`cornermine.api.scan`)
    and for every executor's worker: (``cfg`` with the models' fingerprints filled in,
    predictor, segmenter, detector or None). Weights are resolved and loaded here, so a
    missing or corrupt model fails before any video is decoded. threads: torch CPU threads
    (None: torch's), also the detector's."""
    segmenter = build_segmenter(cfg, threads=threads)
    predictor = build_predictor(cfg)
    detector = build_detector(cfg, threads=threads or torch_threads())
    return (cfg.replace(model_fingerprints=scan_fingerprints(cfg, predictor, segmenter, detector)),
            predictor, segmenter, detector)


def torch_threads() -> int:
    """torch's CPU threads (the segmenter's), which the detector takes too."""
    import torch

    return torch.get_num_threads()


def scan_fingerprints(cfg: ScanConfig, predictor: Predictor, segmenter: Segmenter,
                      detector: YoloxDetector | None = None) -> tuple[tuple[str, str], ...]:
    """What the scores depend on beyond the config's values: the models' fingerprints and the
    content hash of the ``--ignore-mask`` file (checked here, so a bad one fails first)."""
    got = [("predictor", predictor.fingerprint), ("segmenter", segmenter.fingerprint)]
    if detector is not None:  # none: tables made before the detector keep their hash
        got.append(("detector", detector.fingerprint))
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
        raise VideoFailure(TOO_SHORT_STAGE, f"too short for --history {cfg.history}: {frames_seen} "
                                            "frame(s) after decoding, nothing to score")
    declared = info.frame_count
    if ref.kind != "file" or declared <= 0:
        return
    step = math.ceil(info.fps / cfg.fps) if cfg.fps and cfg.fps < info.fps else 1
    tolerance = max(2, declared // 100) + step
    if last_src + 1 < declared - tolerance:
        raise VideoFailure("decode", f"{ref.path} is truncated or corrupt: decoding stopped "
                                     f"after frame {last_src + 1} of the {declared} its "
                                     "container declares")


class VideoWorker:
    """Holds the predictor and segmenter once and processes tasks one by one.

    models: already built ``(predictor, segmenter, detector)`` to reuse (the
    local executor passes the driver's); None builds them from ``job.cfg``.
    """

    def __init__(self, job: Job, models: tuple | None = None, threads: int | None = None,
                 name: str = "local") -> None:
        self.job = job
        self.name = name
        if models is None:  # a worker process of its own (Ray): its threads start here too
            limit_malloc_arenas()
            built, predictor, segmenter, detector = build_models(job.cfg, threads=threads)
            got = built.model_fingerprints
            if got != tuple(job.cfg.model_fingerprints):
                raise ModelError(f"worker {name} loaded different models than the driver: "
                                 f"{dict(got)} != {dict(job.cfg.model_fingerprints)}")
            models = (predictor, segmenter, detector)
        self.predictor, self.segmenter, self.detector = models

    def run(self, task: Task, on_frames: Callable[[int], None] | None = None) -> Outcome:
        """Process one video; never raises for a per-video problem."""
        ref = task.ref
        log.info("video started: %s", ref.path, extra={"event": "video_started",
                                                        "video_id": ref.video_id})
        try:
            r = process_video(self.job, task, self.predictor, self.segmenter, on_frames=on_frames,
                              detector=self.detector)
        except VideoFailure as exc:
            return Outcome(ref.video_id, False, stage=exc.stage, reason=exc.reason,
                           worker=self.name)
        except DiskFullError as exc:
            return Outcome(ref.video_id, False, stage="store", reason=str(exc), disk_full=True,
                           worker=self.name)
        return Outcome(ref.video_id, True, r.frames, r.scored_frames, r.seconds, worker=self.name)
