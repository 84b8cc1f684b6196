"""Planning an export: which files each selected event gets, and the key that tells an
unchanged file from one to re-encode. No file is written here.

A row is one event of the manifest (see :mod:`cornermine.export.manifest`); its
``<name>`` is ``<safe-stem>_<video_id>_f<peak:06d>``: ASCII letters, digits, ``.``,
``_`` and ``-`` only.
"""

from __future__ import annotations

import hashlib
import json
import re
import unicodedata
from pathlib import Path

import numpy as np

from cornermine.corpus.events import Event, patch_box, peak_patch
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.read import frame_objects, frame_patches
from cornermine.errors import UsageError
from cornermine.export.config import ExportConfig
from cornermine.export.render import Geometry, RenderJob, frame_path
from cornermine.store.layout import SCORES_DIR

EXPORT_FORMAT = 1
CLIPS_DIR, OVERLAYS_DIR, FRAMES_DIR = "clips", "overlays", "frames"
# Columns that describe the written files of a row (kept when a row is reused).
FILE_COLUMNS = ("clip_path", "overlay_path", "overlay_peak_path", "peak_frame_path", "frame_paths",
                "clip_codec", "key", "clip_end_frame", "clip_frames")


def safe_stem(rel_path: str, limit: int = 40) -> str:
    """A file-name-safe ASCII stem of a source's last path component."""
    stem = Path(rel_path.rstrip("/")).stem or Path(rel_path).name
    ascii_ = unicodedata.normalize("NFKD", stem).encode("ascii", "ignore").decode()
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", ascii_).strip("._-")[:limit].strip("._-")
    return clean or "video"


def clip_name(rel_path: str, video_id: str, peak_frame: int) -> str:
    return f"{safe_stem(rel_path)}_{video_id}_f{peak_frame:06d}"


def check_dest(out: Path, dest: Path, subfolders: tuple[str, ...] = ()) -> None:
    """Refuse a DEST that is OUT itself or lies inside OUT/scores, or is not a folder, or
    whose sub-folders (clips, overlays, frames and ``subfolders``) link out of it."""
    o, d = Path(out).resolve(), Path(dest).resolve()
    scores = o / SCORES_DIR
    if d == o:
        raise UsageError("--dest must not be the scan output folder OUT itself; use e.g. OUT/export")
    if d == scores or scores in d.parents:
        raise UsageError(f"--dest must not lie inside {scores}")
    if d.exists() and not d.is_dir():
        raise UsageError(f"--dest {dest} exists and is not a folder")
    for sub in (CLIPS_DIR, OVERLAYS_DIR, FRAMES_DIR, *subfolders):
        p = Path(dest) / sub
        if p.is_symlink() or (p.exists() and d not in p.resolve().parents):
            raise UsageError(f"{p} is a link out of --dest; cornermine only writes inside DEST: "
                             "replace it with a folder or use another --dest")


def plan_rows(out: Path, events: list[Event], meta: CorpusMeta, cfg: ExportConfig):
    """One manifest row per event, with clip range, names and the peak patch (no files yet).

    Returns (rows, Geometry without source size, patches, scores), the last two
    keyed by (video_id, frame) for the frames the overlays need.
    """
    videos = {v.video_id: v for v in meta.videos}
    scfg = meta.scan_config()
    analysis, p, grid = scfg.size, int(scfg.patch), meta.patch_grid or (0, 0)
    rows = []
    for rank, e in enumerate(events, 1):
        v = videos[e.video_id]
        src = v.source
        fps = float(src.fps)
        rows.append({
            "rank": rank, "video_id": e.video_id, "path": v.path, "rel_path": v.rel_path,
            "kind": v.kind, "start_frame": e.start_frame, "end_frame": e.end_frame,
            "peak_frame": e.peak_frame, "start_s": e.start_s, "end_s": e.end_s,
            "peak_s": e.peak_s, "eps_peak": e.eps_peak, "eps_mean": e.eps_mean,
            "n_frames": e.n_frames, "score": cfg.selection.score, "fps": fps,
            "source_width": int(src.width), "source_height": int(src.height),
            "clip_start_frame": max(0, e.start_frame - round(cfg.before * fps)),
            "clip_end_frame": e.end_frame + round(cfg.after * fps),
            "name": clip_name(v.rel_path, e.video_id, e.peak_frame),
        })
    ranges: dict[str, list[tuple[int, int]]] = {}
    for r in rows:
        lo, hi = ((r["clip_start_frame"], r["clip_end_frame"]) if cfg.overlay
                  else (r["peak_frame"], r["peak_frame"]))
        ranges.setdefault(r["video_id"], []).append((lo, hi))
    patches, scores = frame_patches(out, ranges, cfg.selection.score)
    for r in rows:
        rc = peak_patch(patches.get((r["video_id"], r["peak_frame"]), np.zeros(0)), grid)
        box = (patch_box(*rc, p, analysis, (r["source_width"], r["source_height"]))
               if rc[0] >= 0 else (-1, -1, -1, -1))
        r.update(patch_row=rc[0], patch_col=rc[1], box_x0=box[0], box_y0=box[1], box_x1=box[2],
                 box_y1=box[3])
    objects = frame_objects(out, ranges) if cfg.overlay else {}
    return rows, Geometry(analysis, p, grid, (0, 0)), patches, scores, objects


def clip_job(r: dict, cfg: ExportConfig, dest: Path, patches: dict, scores: dict,
             objects: dict | None = None) -> RenderJob:
    name, vid = r["name"], r["video_id"]
    objects = objects or {}
    box = None if r["patch_row"] < 0 else (r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"])
    job = RenderJob(name, r["clip_start_frame"], r["clip_end_frame"], r["peak_frame"], box,
              clip=dest / CLIPS_DIR / f"{name}.mp4")
    if cfg.overlay:
        job.overlay = dest / OVERLAYS_DIR / f"{name}.mp4"
        job.peak_still = dest / OVERLAYS_DIR / f"{name}.jpg"
        rng = range(job.clip_start, job.clip_end + 1)
        job.patches = {f: patches[(vid, f)] for f in rng if (vid, f) in patches}
        job.eps = {f: scores[(vid, f)] for f in rng if (vid, f) in scores}
        job.objects = {f: objects[(vid, f)] for f in rng if (vid, f) in objects}
        peak = job.patches.get(job.peak_frame)
        pool = [peak] if peak is not None and peak.size else list(job.patches.values())
        job.vmax = max((float(np.nanmax(a)) for a in pool if a.size), default=0.0)
    if cfg.frames:
        job.frames_dir, job.frames_mode = dest / FRAMES_DIR / name, cfg.frames
    return job


def row_key(r: dict, cfg: ExportConfig, encoder: str, fingerprint, seg_fp: str, job: RenderJob) -> str:
    """Hash of everything the files of a row depend on; equal keys mean equal files."""
    h = hashlib.sha256()
    spec = {k: r[k] for k in ("path", "video_id", "clip_start_frame", "clip_end_frame",
                              "peak_frame", "box_x0", "box_y0", "box_x1", "box_y1")}
    spec.update(format=EXPORT_FORMAT, fingerprint=fingerprint, encoder=encoder,
                overlay=cfg.overlay, frames=cfg.frames, segmenter=seg_fp if cfg.overlay else None)
    h.update(json.dumps(spec, sort_keys=True, default=str).encode())
    for f in sorted(job.patches):
        h.update(job.patches[f].tobytes())
    h.update(json.dumps(sorted(job.eps.items()), default=str).encode())
    if job.objects:
        h.update(json.dumps(sorted(job.objects.items()), default=str).encode())
    return h.hexdigest()[:32]


def row_files(r: dict, dest: Path) -> list[Path]:
    paths = [r.get("clip_path"), r.get("overlay_path"), r.get("overlay_peak_path"),
             *(r.get("frame_paths") or [])]
    return [dest / p for p in paths if p]


def finished_row(r: dict, job: RenderJob, dest: Path, encoder: str, key: str) -> dict:
    def rel(p: Path | None) -> str | None:
        return None if p is None else p.relative_to(dest).as_posix()

    r = dict(r, clip_path=rel(job.clip), overlay_path=rel(job.overlay),
             overlay_peak_path=rel(job.peak_still), clip_codec=encoder, key=key,
             clip_end_frame=job.last_frame, clip_frames=job.clip_frames,
             frame_paths=[rel(p) for p in job.written_frames])
    r["peak_frame_path"] = (rel(frame_path(job, job.peak_frame)) if job.frames_mode else None)
    return r
