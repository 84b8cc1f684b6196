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
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.events import (
    sample_weights,
)
from cornermine.corpus.modes import normalize_name
from cornermine.corpus.read import corpus_meta, corpus_selection, find_events
from cornermine.errors import StoreError
from cornermine.export.config import ExportConfig, ExportSummary
from cornermine.export.formats import write_formats
from cornermine.export.manifest import (
    manifest_meta,
    read_manifest,
    remove_stale,
    write_manifest,
)
from cornermine.export.media import resolve_codec
from cornermine.export.overlay import overlay_segmenter
from cornermine.export.plan import (
    CLIPS_DIR,
    EXPORT_FORMAT,
    FILE_COLUMNS,
    FRAMES_DIR,
    OVERLAYS_DIR,
    check_dest,
    clip_job,
    finished_row,
    plan_rows,
    row_files,
    row_key,
)
from cornermine.export.render import RenderJob, render_corpus_videos
from cornermine.progress import Progress
from cornermine.store.files import sweep_dead_temporaries
from cornermine.store.layout import mark_tool_folder, video_table_path
from cornermine.store.tables import read_meta
from cornermine.version import __version__
from cornermine.video.discover import VideoRef
from cornermine.video.identity import file_fingerprint, same_content

log = logging.getLogger(__name__)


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
        _render_all(meta, todo, fps_of, encoder, segmenter, summary, finished, dest, tracker)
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


def _render_all(meta, todo, fps_of, encoder, segmenter, summary, finished, dest,
                tracker: Progress) -> None:
    """Render every planned clip (one decode per source) and book each row."""
    jobs = {vid: [j for _, j, _ in items] for vid, items in todo.items()}
    rendered = render_corpus_videos(meta, jobs, encoder=encoder, segmenter=segmenter,
                                    check=lambda ref: _source_problem(ref, fps_of[ref.video_id]))
    for vid, ref, reason in rendered:
        for r, job, key in todo[vid]:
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
