"""Render the files of an export for one source video, in one streaming decode.

A :class:`RenderJob` is one event's outputs: the clip, the overlay clip, the peak
overlay still, PNG frames. :func:`render_video` decodes the video once from the
start (with the same decoder and frame numbering as the scan, so frame indices
match the corpus exactly), feeds each decoded frame to the jobs whose clip range
holds it, and stops after the last needed frame. Memory holds one decoded chunk
plus one open encoder per overlapping clip, however long the video is.
"""

from __future__ import annotations

import errno
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cornermine.corpus.meta import CorpusMeta
from cornermine.errors import DiskFullError, disk_full_error, is_disk_full
from cornermine.export.media import ClipWriter, write_image
from cornermine.export.overlay import draw_overlay, heat_image
from cornermine.segment.base import relevant_mask
from cornermine.video.decode import iter_chunks
from cornermine.video.discover import VideoRef

log = logging.getLogger(__name__)


@dataclass
class RenderJob:
    """The outputs of one event. Frames are source indices, inclusive.

    patches: source frame -> (rows*cols,) float32 patch eps (only scored frames).
    vmax: the heat value shown fully opaque (the largest patch eps of the peak frame).
    """

    name: str
    clip_start: int
    clip_end: int
    peak_frame: int
    box: tuple[int, int, int, int] | None
    clip: Path | None = None
    overlay: Path | None = None
    peak_still: Path | None = None
    frames_dir: Path | None = None
    frames_mode: str | None = None  # None | "peak" | "all"
    patches: dict[int, np.ndarray] = field(default_factory=dict)
    vmax: float = 0.0
    eps: dict[int, float] = field(default_factory=dict)
    objects: dict[int, list[tuple]] = field(default_factory=dict)  # frame -> top tracked objects
    # filled while rendering
    written_frames: list[Path] = field(default_factory=list)
    clip_frames: int = 0
    last_frame: int = -1
    error: str | None = None
    _writers: list[ClipWriter] = field(default_factory=list)


@dataclass(frozen=True)
class Geometry:
    """Analysis size (w, h), patch size P, patch grid (rows, cols), source size (w, h)."""

    analysis_wh: tuple[int, int]
    patch: int
    grid: tuple[int, int]
    source_wh: tuple[int, int]


def frame_path(job: RenderJob, frame: int) -> Path:
    return job.frames_dir / f"f{frame:06d}.png"


def _needs_overlay(job: RenderJob) -> bool:
    return job.overlay is not None or job.peak_still is not None


def _overlay_frame(job: RenderJob, rgb: np.ndarray, f: int, mask, geo: Geometry) -> np.ndarray:
    p = job.patches.get(f)
    heat = None if p is None else heat_image(p, geo.grid, geo.patch, geo.analysis_wh,
                                             geo.source_wh)
    e = job.eps.get(f)
    label = f"frame {f}" + ("" if e is None or np.isnan(e) else f"  eps {e:.3f}")
    if f == job.peak_frame:
        label += "  PEAK"
    return draw_overlay(rgb, heat, job.vmax, mask, job.box, label, job.objects.get(f))


def _feed(job: RenderJob, rgb: np.ndarray, f: int, mask, geo: Geometry, fps: float, encoder: str) -> None:
    if job.clip_frames == 0:
        if job.clip is not None:
            job._writers.append(ClipWriter(job.clip, fps, encoder))
        if job.overlay is not None:
            job._writers.append(ClipWriter(job.overlay, fps, encoder))
    over = _overlay_frame(job, rgb, f, mask, geo) if _needs_overlay(job) else None
    for w in job._writers:
        w.write(over if w.path == job.overlay else rgb)
    if f == job.peak_frame and job.peak_still is not None:
        write_image(job.peak_still, over, quality=88)
    if job.frames_mode == "all" or (job.frames_mode == "peak" and f == job.peak_frame):
        path = frame_path(job, f)
        write_image(path, rgb)
        job.written_frames.append(path)
    job.clip_frames += 1
    job.last_frame = f


def _finish(job: RenderJob) -> None:
    if job.error is None and job.clip_frames == 0:
        job.error = "no frame of the clip range could be decoded"
    try:
        for w in job._writers:
            if job.error is None:
                try:
                    w.close()
                except OSError as exc:
                    w.abort()  # no partial clip under a temporary name either
                    if is_disk_full(exc):
                        raise disk_full_error(w.path) from None
                    job.error = str(exc)
            else:
                w.abort()
    finally:
        for w in job._writers:
            w.abort()  # a no-op for a committed writer (its temporary is gone)
        job._writers.clear()


def _abort_all(jobs: list[RenderJob]) -> None:
    for j in jobs:
        for w in j._writers:
            w.abort()
        j._writers.clear()


def _wants_mask(job: RenderJob, f: int) -> bool:
    """Whether frame ``f`` is drawn with a mask outline for ``job``: every frame of an
    overlay clip, else only the peak frame of a peak still."""
    if job.overlay is not None and job.clip_start <= f <= job.clip_end:
        return True
    return job.peak_still is not None and f == job.peak_frame


def _masks(chunk, active: list[RenderJob], segmenter, relevant_ids: tuple[int, ...],
           out_hw: tuple[int, int]) -> dict[int, np.ndarray]:
    """Relevant-class masks, (h, w) bool, keyed by position in the chunk, for only the
    frames some job draws an outline on (a report of stills segments one frame per event)."""
    if segmenter is None:
        return {}
    need = [k for k, f in enumerate(chunk.frame.tolist()) if any(_wants_mask(j, f) for j in active)]
    if not need:
        return {}
    maps = segmenter.segment(chunk.rgb[need], out_hw)
    if maps is None:
        return {}
    return dict(zip(need, relevant_mask(maps, relevant_ids, maps.shape)))


def render_video(ref: VideoRef, jobs: list[RenderJob], *, fps: float, image_fps: float, encoder: str,
                 geo: Geometry, segmenter=None, relevant_ids: tuple[int, ...] = (),
                 batch: int = 16) -> None:
    """Write every job's files for video ``ref``. Errors are left in ``job.error``.

    fps: source frame rate (frames/s) for the clips. segmenter: rebuilt scan
    segmenter for the relevant-class outline of overlays (None: no outline).
    """
    end = max(j.clip_end for j in jobs)
    start = min(j.clip_start for j in jobs)
    aw, ah = geo.analysis_wh
    pending = sorted(jobs, key=lambda j: j.clip_start)
    try:
        for chunk in iter_chunks(ref, batch, None, image_fps):
            if chunk.frame[-1] < start:
                continue
            active = [j for j in pending if j.error is None and j.clip_start <= chunk.frame[-1]
                      and j.clip_end >= chunk.frame[0]]
            masks = _masks(chunk, active, segmenter, relevant_ids, (ah, aw))
            for k, f in enumerate(chunk.frame.tolist()):
                for j in active:
                    if j.clip_start <= f <= j.clip_end:
                        _feed(j, chunk.rgb[k], f, masks.get(k), geo, fps, encoder)
            for j in [j for j in pending if j.last_frame >= j.clip_end]:
                _finish(j)
                pending.remove(j)
            if chunk.frame[-1] >= end:
                break
    except DiskFullError:
        _abort_all(pending)
        raise
    except Exception as exc:  # noqa: BLE001 - one bad video must not end the export
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            _abort_all(pending)
            where = exc.filename or next((j.clip for j in pending if j.clip is not None), "clips")
            raise disk_full_error(where) from None
        for j in pending:
            j.error = j.error or f"{type(exc).__name__}: {exc}"
    except BaseException:  # interrupted: remove temporary files, keep finished clips
        _abort_all(pending)
        raise
    try:
        for j in pending:  # the video ended before these clip ranges did
            _finish(j)
    except DiskFullError:
        _abort_all(pending)
        raise


def render_corpus_videos(meta: CorpusMeta, jobs: dict[str, list[RenderJob]], *, encoder: str, segmenter,
                         check: Callable[[VideoRef], str | None] | None = None
                         ) -> Iterator[tuple[str, VideoRef, str | None]]:
    """Render the jobs of several videos of one corpus, one decode per source: the one
    renderer of export clips and report stills.

    meta: the corpus metadata (``videos``, ``config``, ``patch_grid``); jobs: video_id ->
    its render jobs; check: why a source cannot be cut any more (changed, gone), or None.
    Yields (video_id, ref, reason the video was not rendered or None) after each video;
    a job that failed on its own carries its ``error``.
    """
    videos = {v.video_id: v for v in meta.videos}
    scfg = meta.scan_config()
    relevant = scfg.relevant_ids if segmenter is not None else ()
    for vid, video_jobs in jobs.items():
        v = videos[vid]
        ref = VideoRef(Path(v.path), v.kind, v.rel_path, vid)
        reason = check(ref) if check is not None else None
        if reason is None:
            geo = Geometry(scfg.size, int(scfg.patch), meta.patch_grid or (0, 0),
                           (v.source.width, v.source.height))
            render_video(ref, video_jobs, fps=v.source.fps, image_fps=float(scfg.image_fps),
                         encoder=encoder, geo=geo, segmenter=segmenter, relevant_ids=relevant)
        yield vid, ref, reason
