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
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..corpus import corpus_meta, corpus_selection, find_events
from ..errors import StoreError, UsageError
from ..events import DEFAULT_MAX_WEIGHT, WEIGHTINGS, Selection, bound_weights, sample_weights
from ..normalization import normalize_name
from ..progress import Progress
from ..store import mark_tool_folder, read_meta, sweep_dead_temporaries, video_table_path
from ..video import VideoRef, file_fingerprint, same_content
from .formats import check_formats, write_formats
from .manifest import manifest_meta, read_manifest, remove_stale, write_manifest
from .media import CODECS, resolve_codec
from .overlay import overlay_segmenter
from .plan import (
    CLIPS_DIR, EXPORT_FORMAT, FILE_COLUMNS, FRAME_MODES, FRAMES_DIR, OVERLAYS_DIR, check_dest, clip_job,
    finished_row, plan_rows, row_files, row_key,
)
from .render import Geometry, RenderJob, render_video

log = logging.getLogger(__name__)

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


def _source_fingerprint(out: Path, vid: str):
    try:
        return read_meta(video_table_path(out, vid)).get("fingerprint")
    except StoreError:
        return None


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
    rows, geo, patches, scores = plan_rows(out, events, meta, cfg)
    norm = normalize_name(meta.get("normalize"), meta.get("clip"), meta.get("group_by"))
    if dry_run:
        return ExportSummary(dest, pd.DataFrame(rows), seconds=time.perf_counter() - t0,
                             normalize=norm)
    old_rows, old_pending = read_manifest(dest, missing_ok=True, with_pending=True)
    dest.mkdir(parents=True, exist_ok=True)
    mark_tool_folder(dest, "export")
    sweep_dead_temporaries(dest, [dest / CLIPS_DIR, dest / OVERLAYS_DIR, dest / FRAMES_DIR])
    encoder = resolve_codec(cfg.codec)
    segmenter, seg_fp = overlay_segmenter(meta) if cfg.overlay else (None, "none")
    summary = ExportSummary(dest, pd.DataFrame(), encoder=encoder, normalize=norm)
    old = {r["name"]: r for r in old_rows}
    finished: dict[str, dict] = {}
    todo: dict[str, list[tuple[dict, RenderJob, str]]] = {}
    fps_of = {}
    for r in rows:
        vid = r["video_id"]
        fps_of.setdefault(vid, _source_fingerprint(out, vid))
        job = clip_job(r, cfg, dest, patches, scores)
        key = row_key(r, cfg, encoder, fps_of[vid], seg_fp, job)
        prev = old.get(r["name"])
        if prev and prev.get("key") == key and all(p.is_file() for p in row_files(prev, dest)):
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
    keep = {p for r in final for p in row_files(r, dest)}
    stale = [p for r in old_rows for p in row_files(r, dest) if p not in keep]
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
            finished[r["name"]] = finished_row(r, job, dest, encoder, key)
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
    """The export settings as the manifest records them: the selection's fields, then ours."""
    d = {**dataclasses.asdict(cfg.selection), **dataclasses.asdict(cfg)}
    del d["selection"]
    d["formats"] = list(cfg.formats)
    return d
