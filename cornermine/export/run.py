"""Export: corpus -> events -> clips, frames, overlays and a manifest in DEST.

Layout of DEST (every path in the manifest is relative to DEST, posix)::

    manifest.parquet, manifest.csv      one row per exported event, best first
    clips/<name>.mp4                    source resolution and fps, --before/--after around the event
    overlays/<name>.mp4, <name>.jpg     --overlay: heat-map + relevant mask; the .jpg is the peak
    frames/<name>/f<frame:06d>.png      --frames peak|all

``<name>`` is ``<safe-stem>_<video_id>_f<peak:06d>``: ASCII letters, digits,
``.``, ``_`` and ``-`` only. Re-running an identical export re-encodes nothing
(each row keeps a ``key`` over everything its files depend on) and yields the
same files; files listed by the previous manifest but not by the new one are
removed. Nothing outside DEST is ever written or deleted.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import re
import time
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from .. import __version__
from .media import CODECS, resolve_codec
from ..errors import StoreError, UsageError
from ..events import (
    DEFAULT_MAX_WEIGHT, WEIGHTINGS, Event, Selection, bound_weights, patch_box, peak_patch, resolve_score,
    sample_weights, select, video_events,
)
from .formats import check_formats, write_formats
from .manifest import MANIFEST, manifest_meta, read_manifest, remove_stale, write_manifest
from ..normalization import normalize_name
from ..progress import Progress
from .render import Geometry, Job, frame_path, render_video
from ..normalization import corpus_meta
from ..store import (
    CORPUS_FILE, SCORES_DIR, mark_tool_folder, read_meta, sweep_dead_temporaries, video_table_path,
)
from ..video import VideoRef, file_fingerprint, same_content

log = logging.getLogger(__name__)

EXPORT_FORMAT = 1
CLIPS_DIR, OVERLAYS_DIR, FRAMES_DIR = "clips", "overlays", "frames"
FRAME_MODES = (None, "peak", "all")
# Columns that describe the written files of a row (kept when a row is reused).
FILE_COLUMNS = ("clip_path", "overlay_path", "overlay_peak_path", "peak_frame_path", "frame_paths",
                "clip_codec", "key", "clip_end_frame", "clip_frames")


@dataclass(frozen=True)
class ExportConfig:
    """What to write per event. ``before``/``after`` in seconds around the event."""

    selection: Selection
    before: float = 2.0
    after: float = 2.0
    frames: str | None = None
    overlay: bool = False
    weighting: str = "eps"
    codec: str = "auto"
    max_weight: float = DEFAULT_MAX_WEIGHT
    formats: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("before", "after"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 3600):
                raise UsageError(f"--{name} must lie in 0..3600 seconds, got {v}")
        if self.frames not in FRAME_MODES:
            raise UsageError(f"--frames must be peak or all, got {self.frames!r}")
        if self.weighting not in WEIGHTINGS:
            raise UsageError(f"--weighting must be one of {', '.join(WEIGHTINGS)}, got {self.weighting!r}")
        bound_weights([1.0], self.max_weight)  # validates the bound
        object.__setattr__(self, "formats", check_formats(tuple(self.formats)))
        if self.codec not in CODECS:
            raise UsageError(f"--codec must be one of {', '.join(CODECS)}, got {self.codec!r}")


@dataclass
class ExportSummary:
    """What an export did; ``rows`` is the manifest (for a dry run: the planned rows)."""

    dest: Path
    rows: pd.DataFrame
    encoder: str | None = None
    written: int = 0
    reused: int = 0
    removed: int = 0
    failures: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    normalize: str = "corpus"
    views: list[Path] = field(default_factory=list)


def safe_stem(rel_path: str, limit: int = 40) -> str:
    """A file-name-safe ASCII stem of a source's last path component."""
    stem = Path(rel_path.rstrip("/")).stem or Path(rel_path).name
    ascii_ = unicodedata.normalize("NFKD", stem).encode("ascii", "ignore").decode()
    clean = re.sub(r"[^A-Za-z0-9._-]+", "_", ascii_).strip("._-")[:limit].strip("._-")
    return clean or "video"


def clip_name(rel_path: str, video_id: str, peak_frame: int) -> str:
    return f"{safe_stem(rel_path)}_{video_id}_f{peak_frame:06d}"


def iter_video_columns(out: Path, columns: list[str]) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """Stream the corpus one video at a time: (video_id, {column: (N,) array})."""
    pf = pq.ParquetFile(Path(out) / CORPUS_FILE)
    missing = [c for c in columns if c not in pf.schema_arrow.names]
    if missing:
        raise UsageError(f"the corpus has no column {', '.join(missing)}; "
                         f"it has {', '.join(n for n in pf.schema_arrow.names if n.startswith('eps'))}")
    cur, parts, seen = None, [], set()
    for b in pf.iter_batches(batch_size=1 << 16, columns=["video_id", *columns]):
        vids = b.column(0).to_numpy(zero_copy_only=False)
        cols = {c: b.column(c).to_numpy(zero_copy_only=False) for c in columns}
        cuts = [0, *(np.flatnonzero(vids[1:] != vids[:-1]) + 1).tolist(), len(vids)]
        for a, z in zip(cuts, cuts[1:]):
            if vids[a] != cur:
                if cur is not None:
                    yield cur, {c: np.concatenate([p[c] for p in parts]) for c in columns}
                if vids[a] in seen:
                    raise StoreError("corpus.parquet is not grouped by video; run `cornermine normalize`")
                cur, parts = vids[a], []
                seen.add(cur)
            parts.append({c: v[a:z] for c, v in cols.items()})
    if cur is not None:
        yield cur, {c: np.concatenate([p[c] for p in parts]) for c in columns}


def corpus_selection(out: str | Path, sel: Selection) -> Selection:
    """``sel`` with its score resolved against OUT's corpus columns (``auto``)."""
    names = pq.read_schema(Path(out) / CORPUS_FILE).names
    return dataclasses.replace(sel, score=resolve_score(sel.score, names))


def find_events(out: str | Path, sel: Selection) -> list[Event]:
    """The selected events of the corpus in OUT, best first (see :mod:`cornermine.events`)."""
    corpus_meta(Path(out))
    sel = corpus_selection(out, sel)
    cols = ["frame", "time_s", sel.score]
    per_video = (video_events(vid, c["frame"], c["time_s"], c[sel.score].astype(np.float64), sel)
                 for vid, c in iter_video_columns(Path(out), cols))
    return select(per_video, sel)


def collect_patches(out: Path, ranges: dict[str, list[tuple[int, int]]], score: str
                    ) -> tuple[dict[tuple[str, int], np.ndarray], dict[tuple[str, int], float]]:
    """patch_eps and score of the frames in ``ranges`` (video_id -> [(lo, hi)] inclusive)."""
    patches, scores = {}, {}
    pf = pq.ParquetFile(Path(out) / CORPUS_FILE)
    for b in pf.iter_batches(batch_size=1 << 14, columns=["video_id", "frame", score, "patch_eps"]):
        vids = b.column(0).to_numpy(zero_copy_only=False)
        frames = b.column(1).to_numpy()
        hit = np.zeros(len(vids), dtype=bool)
        for vid in set(np.unique(vids).tolist()) & ranges.keys():
            same = vids == vid
            for lo, hi in ranges[vid]:
                hit |= same & (frames >= lo) & (frames <= hi)
        eps = b.column(2).to_numpy(zero_copy_only=False)
        lists = b.column(3)
        for i in np.flatnonzero(hit).tolist():
            key = (vids[i], int(frames[i]))
            scores[key] = float(eps[i])
            if lists[i].is_valid:
                patches[key] = np.asarray(lists[i].values.to_numpy(zero_copy_only=False), np.float32)
    return patches, scores


def check_dest(out: Path, dest: Path) -> None:
    """Refuse a DEST that is OUT itself or lies inside OUT/scores, or is not a folder."""
    o, d = Path(out).resolve(), Path(dest).resolve()
    scores = o / SCORES_DIR
    if d == o:
        raise UsageError("--dest must not be the scan output folder OUT itself; use e.g. OUT/export")
    if d == scores or scores in d.parents:
        raise UsageError(f"--dest must not lie inside {scores}")
    if d.exists() and not d.is_dir():
        raise UsageError(f"--dest {dest} exists and is not a folder")
    for sub in (CLIPS_DIR, OVERLAYS_DIR, FRAMES_DIR):
        p = Path(dest) / sub
        if p.is_symlink() or (p.exists() and d not in p.resolve().parents):
            raise UsageError(f"{p} is a link out of --dest; cornermine only writes inside DEST: "
                             "replace it with a folder or use another --dest")


def plan(out: Path, events: list[Event], meta: dict, cfg: ExportConfig):
    """One manifest row per event, with clip range, names and the peak patch (no files yet).

    Returns (rows, Geometry without source size, patches, scores), the last two
    keyed by (video_id, frame) for the frames the overlays need.
    """
    videos = {v["video_id"]: v for v in meta["videos"]}
    scfg = meta["config"]
    analysis, p, grid = tuple(scfg["size"]), int(scfg["patch"]), tuple(meta["patch_grid"])
    rows = []
    for rank, e in enumerate(events, 1):
        v = videos[e.video_id]
        src = v["source"]
        fps = float(src["fps"])
        rows.append({
            "rank": rank, "video_id": e.video_id, "path": v["path"], "rel_path": v["rel_path"],
            "kind": v["kind"], "start_frame": e.start_frame, "end_frame": e.end_frame,
            "peak_frame": e.peak_frame, "start_s": e.start_s, "end_s": e.end_s,
            "peak_s": e.peak_s, "eps_peak": e.eps_peak, "eps_mean": e.eps_mean,
            "n_frames": e.n_frames, "score": cfg.selection.score, "fps": fps,
            "source_width": int(src["width"]), "source_height": int(src["height"]),
            "clip_start_frame": max(0, e.start_frame - round(cfg.before * fps)),
            "clip_end_frame": e.end_frame + round(cfg.after * fps),
            "name": clip_name(v["rel_path"], e.video_id, e.peak_frame),
        })
    ranges: dict[str, list[tuple[int, int]]] = {}
    for r in rows:
        lo, hi = ((r["clip_start_frame"], r["clip_end_frame"]) if cfg.overlay
                  else (r["peak_frame"], r["peak_frame"]))
        ranges.setdefault(r["video_id"], []).append((lo, hi))
    patches, scores = collect_patches(out, ranges, cfg.selection.score)
    for r in rows:
        rc = peak_patch(patches.get((r["video_id"], r["peak_frame"]), np.zeros(0)), grid)
        box = (patch_box(*rc, p, analysis, (r["source_width"], r["source_height"]))
               if rc[0] >= 0 else (-1, -1, -1, -1))
        r.update(patch_row=rc[0], patch_col=rc[1], box_x0=box[0], box_y0=box[1], box_x1=box[2],
                 box_y1=box[3])
    return rows, Geometry(analysis, p, grid, (0, 0)), patches, scores


def _job(r: dict, cfg: ExportConfig, dest: Path, patches: dict, scores: dict) -> Job:
    name, vid = r["name"], r["video_id"]
    box = None if r["patch_row"] < 0 else (r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"])
    job = Job(name, r["clip_start_frame"], r["clip_end_frame"], r["peak_frame"], box,
              clip=dest / CLIPS_DIR / f"{name}.mp4")
    if cfg.overlay:
        job.overlay = dest / OVERLAYS_DIR / f"{name}.mp4"
        job.peak_still = dest / OVERLAYS_DIR / f"{name}.jpg"
        rng = range(job.clip_start, job.clip_end + 1)
        job.patches = {f: patches[(vid, f)] for f in rng if (vid, f) in patches}
        job.eps = {f: scores[(vid, f)] for f in rng if (vid, f) in scores}
        peak = job.patches.get(job.peak_frame)
        pool = [peak] if peak is not None and peak.size else list(job.patches.values())
        job.vmax = max((float(np.nanmax(a)) for a in pool if a.size), default=0.0)
    if cfg.frames:
        job.frames_dir, job.frames_mode = dest / FRAMES_DIR / name, cfg.frames
    return job


def row_key(r: dict, cfg: ExportConfig, encoder: str, fingerprint, seg_fp: str, job: Job) -> str:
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
    return h.hexdigest()[:32]


def _files(r: dict, dest: Path) -> list[Path]:
    paths = [r.get("clip_path"), r.get("overlay_path"), r.get("overlay_peak_path"),
             *(r.get("frame_paths") or [])]
    return [dest / p for p in paths if p]


def overlay_segmenter(meta: dict, cfg: ExportConfig):
    """The scan's segmenter for overlay masks; None for ``--segmenter none`` or no overlay."""
    if not cfg.overlay or meta["config"].get("segmenter", "none") == "none":
        return None, "none"
    from ..config import ScanConfig
    from ..segment import build_segmenter

    scfg = ScanConfig.from_dict(meta["config"])
    seg = build_segmenter(scfg)
    used = dict(meta["config"].get("model_fingerprints") or {}).get("segmenter")
    if used and used != seg.fingerprint:
        log.warning("segmenter %s differs from the scan's (%s); overlay masks may not match "
                    "the scores", seg.fingerprint, used)
    return seg, seg.fingerprint


def _source_fingerprint(out: Path, vid: str):
    try:
        return read_meta(video_table_path(out, vid)).get("fingerprint")
    except StoreError:
        return None


def _finished_row(r: dict, job: Job, dest: Path, encoder: str, key: str) -> dict:
    def rel(p: Path | None) -> str | None:
        return None if p is None else p.relative_to(dest).as_posix()

    r = dict(r, clip_path=rel(job.clip), overlay_path=rel(job.overlay),
             overlay_peak_path=rel(job.peak_still), clip_codec=encoder, key=key,
             clip_end_frame=job.last_frame, clip_frames=job.clip_frames,
             frame_paths=[rel(p) for p in job.written_frames])
    r["peak_frame_path"] = (rel(frame_path(job, job.peak_frame)) if job.frames_mode else None)
    return r


def export(out: str | Path, dest: str | Path, cfg: ExportConfig, *, dry_run: bool = False,
           progress: bool = False) -> ExportSummary:
    """Select events in OUT's corpus and write their clips and manifest into DEST.

    With ``dry_run`` nothing is written or created; ``rows`` holds the plan.
    ``progress`` draws a bar over the events to encode; without it each finished event
    is logged (INFO).
    Events whose source is missing, changed since the scan, or fails to
    decode are left out and listed in ``failures``; the rest are exported.
    """
    t0 = time.perf_counter()
    out, dest = Path(out), Path(dest)
    check_dest(out, dest)
    meta = corpus_meta(out)
    cfg = dataclasses.replace(cfg, selection=corpus_selection(out, cfg.selection))
    events = find_events(out, cfg.selection)
    rows, geo, patches, scores = plan(out, events, meta, cfg)
    norm = normalize_name(meta.get("normalize"), meta.get("clip"))
    if dry_run:
        return ExportSummary(dest, pd.DataFrame(rows), seconds=time.perf_counter() - t0,
                             normalize=norm)
    old_rows, old_pending = read_manifest(dest, missing_ok=True, with_pending=True)
    dest.mkdir(parents=True, exist_ok=True)
    mark_tool_folder(dest, "export")
    sweep_dead_temporaries(dest, [dest / CLIPS_DIR, dest / OVERLAYS_DIR, dest / FRAMES_DIR])
    encoder = resolve_codec(cfg.codec)
    segmenter, seg_fp = overlay_segmenter(meta, cfg)
    summary = ExportSummary(dest, pd.DataFrame(), encoder=encoder, normalize=norm)
    old = {r["name"]: r for r in old_rows}
    finished: dict[str, dict] = {}
    todo: dict[str, list[tuple[dict, Job, str]]] = {}
    fps_of = {}
    for r in rows:
        vid = r["video_id"]
        fps_of.setdefault(vid, _source_fingerprint(out, vid))
        job = _job(r, cfg, dest, patches, scores)
        key = row_key(r, cfg, encoder, fps_of[vid], seg_fp, job)
        prev = old.get(r["name"])
        if prev and prev.get("key") == key and all(p.is_file() for p in _files(prev, dest)):
            finished[r["name"]] = {**r, **{k: prev.get(k) for k in FILE_COLUMNS}}
            summary.reused += 1
        else:
            todo.setdefault(vid, []).append((r, job, key))
    with Progress(sum(map(len, todo.values())), "events", "event", bar=progress,
                  event="event_exported") as tracker:
        _render_all(out, meta, todo, fps_of, encoder, segmenter, geo, summary, finished, dest,
                    tracker)
    final = [finished[r["name"]] for r in rows if r["name"] in finished]
    weights = sample_weights(np.array([r["eps_peak"] for r in final]), cfg.weighting,
                             cfg.max_weight)
    for r, w in zip(final, weights):
        r["sample_weight"] = float(w)
    keep = {p for r in final for p in _files(r, dest)}
    stale = [p for r in old_rows for p in _files(r, dest) if p not in keep]
    stale += [dest / p for p in old_pending if dest / p not in keep]
    write_manifest(dest, final, {"export": _cfg_dict(cfg), "out": str(out.resolve()),
                                 "corpus_config_hash": meta.get("config_hash"),
                                 "normalize": norm,
                                 "cornermine_version": __version__, "format": EXPORT_FORMAT},
                   pending=[p.relative_to(dest).as_posix() for p in stale])
    summary.removed = remove_stale(dest, stale)
    if cfg.formats:
        summary.views = write_formats(dest, read_manifest(dest), manifest_meta(dest), cfg.formats)
    summary.rows = read_manifest(dest, as_frame=True)
    summary.seconds = time.perf_counter() - t0
    return summary


def _render_all(out, meta, todo, fps_of, encoder, segmenter, geo, summary, finished, dest,
                tracker: Progress) -> None:
    videos = {v["video_id"]: v for v in meta["videos"]}
    relevant = ()
    if segmenter is not None:
        from ..config import ScanConfig
        relevant = ScanConfig.from_dict(meta["config"]).relevant_ids
    image_fps = float(meta["config"].get("image_fps", 10.0))
    for vid, items in todo.items():
        v = videos[vid]
        ref = VideoRef(Path(v["path"]), v["kind"], v["rel_path"], vid)
        reason = _source_problem(ref, fps_of[vid])
        if reason is None:
            g = Geometry(geo.analysis_wh, geo.patch, geo.grid,
                         (int(v["source"]["width"]), int(v["source"]["height"])))
            jobs = [j for _, j, _ in items]
            render_video(ref, jobs, fps=float(v["source"]["fps"]), image_fps=image_fps,
                         encoder=encoder, geo=g, segmenter=segmenter, relevant_ids=relevant)
        for r, job, key in items:
            err = reason or job.error
            if err:
                log.warning("event at frame %d of %s not exported: %s", r["peak_frame"], ref.path, err)
                summary.failures.append({"video_id": vid, "path": str(ref.path),
                                         "peak_frame": r["peak_frame"], "reason": err})
                tracker.done(f"{r['name']} failed")
                continue
            finished[r["name"]] = _finished_row(r, job, dest, encoder, key)
            summary.written += 1
            tracker.done(r["name"])


def _source_problem(ref: VideoRef, fingerprint) -> str | None:
    """Why the source cannot be cut any more, or None."""
    if not ref.path.exists():
        return f"source {ref.path} no longer exists"
    if fingerprint is None:
        log.warning("no score table for %s; cannot check that it is unchanged", ref.path)
        return None
    try:
        now = file_fingerprint(ref.path)
    except OSError as exc:
        return f"cannot read {ref.path}: {exc.strerror}"
    if not same_content(now, fingerprint):
        return f"{ref.path} changed since it was scanned; rescan it before exporting"
    return None


def _cfg_dict(cfg: ExportConfig) -> dict:
    s = cfg.selection
    return {"top": s.top, "threshold": s.threshold, "min_gap": s.min_gap,
            "per_video_max": s.per_video_max, "extent": s.extent, "score": s.score,
            "before": cfg.before, "after": cfg.after, "frames": cfg.frames,
            "overlay": cfg.overlay, "weighting": cfg.weighting, "codec": cfg.codec,
            "max_weight": cfg.max_weight, "formats": list(cfg.formats)}


__all__ = ["ExportConfig", "ExportSummary", "MANIFEST", "check_dest", "clip_name", "export",
           "find_events", "read_manifest", "safe_stem"]
