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
removed. Before it renders, an export lists what it may write in
``DEST/.export-journal.json``, so that the files of a killed export that the next
one does not list are removed by that next one. Nothing outside DEST is ever
written or deleted.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cornermine.corpus.events import (
    sample_weights,
)
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.read import corpus_meta, corpus_selection, find_events
from cornermine.errors import DiskFullError, StoreError
from cornermine.export.config import ExportConfig, ExportSummary
from cornermine.export.formats import write_formats
from cornermine.export.formats.registry import LABELLING_VIEWS
from cornermine.export.manifest import (
    MANIFEST,
    manifest_meta,
    read_manifest,
    remove_stale,
    remove_view_files,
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
from cornermine.store.files import atomic_file, sweep_dead_temporaries
from cornermine.store.index import flag_changed
from cornermine.store.layout import prepare_dest, video_table_path
from cornermine.store.names import one_line
from cornermine.store.tables import read_meta
from cornermine.version import __version__
from cornermine.video.discover import VideoRef
from cornermine.video.identity import file_fingerprint, same_content

log = logging.getLogger(__name__)


def table_fingerprint(out: Path, vid: str) -> dict | None:
    """The fingerprint the table of video ``vid`` was scanned from, or None."""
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
    rows, geo, patches, scores, objects = plan_rows(out, events, meta, cfg)
    norm = meta.settings.name
    if dry_run:
        return ExportSummary(dest, pd.DataFrame(rows), seconds=time.perf_counter() - t0,
                             normalize=norm, selected=len(rows))
    old_rows, old_pending = read_manifest(dest, missing_ok=True, with_pending=True)
    old_views = old_view_files(dest)
    prepare_dest(dest, "export")
    trees = [dest / CLIPS_DIR, dest / OVERLAYS_DIR, dest / FRAMES_DIR]
    sweep_dead_temporaries(dest, trees)
    try:
        return _export(out, dest, cfg, rows, meta, norm, (patches, scores, objects),
                       (old_rows, old_pending, old_views), progress, t0)
    except DiskFullError:
        _remove_own_temporaries(dest, trees)  # the partial clip of this process
        raise


def _export(out: Path, dest: Path, cfg: ExportConfig, rows: list[dict], meta: CorpusMeta, norm: str,
            frame_scores: tuple[dict, dict, dict], previous: tuple[list[dict], list[str], list[str]],
            progress: bool, t0: float) -> ExportSummary:
    """Render, then write the manifest and the views (see :func:`export`).

    ``previous``: the earlier export's manifest rows, its pending deletions and its
    view files (relative to DEST)."""
    patches, scores, objects = frame_scores  # per (video_id, frame)
    old_rows, old_pending, old_views = previous
    encoder = resolve_codec(cfg.codec)
    segmenter, seg_fp = overlay_segmenter(meta) if cfg.overlay else (None, "none")
    summary = ExportSummary(dest, pd.DataFrame(), encoder=encoder, normalize=norm, selected=len(rows))
    old = {r["name"]: r for r in old_rows}
    finished: dict[str, dict] = {}
    todo: dict[str, list[tuple[dict, RenderJob, str]]] = {}
    fps_of = {}
    for r in rows:
        vid = r["video_id"]
        fps_of.setdefault(vid, table_fingerprint(out, vid))
        job = clip_job(r, cfg, dest, patches, scores, objects)
        key = row_key(r, cfg, encoder, fps_of[vid], seg_fp, job)
        prev = old.get(r["name"])
        if prev and prev.get("key") == key and all(p.is_file() for p in row_files(prev, dest)):
            finished[r["name"]] = {**r, **{k: prev.get(k) for k in FILE_COLUMNS}}
            summary.reused += 1
        else:
            todo.setdefault(vid, []).append((r, job, key))
    # What this export may write, with what a killed one may have left, before rendering:
    # whatever of it the new manifest does not list goes at the end, or at the next export.
    journal = read_journal(dest) | {p for items in todo.values() for _, job, _ in items
                                    for p in job_outputs(job, dest)}
    write_journal(dest, journal)
    with Progress(sum(map(len, todo.values())), "events", "event", bar=progress,
                  event="event_exported") as tracker:
        _render_all(out, meta, todo, fps_of, encoder, segmenter, summary, finished, dest, tracker)
    final = [finished[r["name"]] for r in rows if r["name"] in finished]
    weights = sample_weights(np.array([r["eps_peak"] for r in final]), cfg.weighting,
                             cfg.max_weight)
    for r, w in zip(final, weights):
        r["sample_weight"] = float(w)
    keep = {p for r in final for p in row_files(r, dest)}
    stale = [p for r in old_rows for p in row_files(r, dest) if p not in keep]
    stale += [dest / p for p in old_pending if dest / p not in keep]
    stale += [p for p in journaled_files(dest, journal) if p not in keep]
    footer = {"export": _cfg_dict(cfg), "out": str(out.resolve()), "corpus_config_hash": meta.config_hash,
              "normalize": norm, "cornermine_version": __version__, "format": EXPORT_FORMAT}
    pending = [p.relative_to(dest).as_posix() for p in stale]
    # The earlier views stay listed until the new ones are written, so that an export
    # killed in between leaves them to the next one to rebuild or remove.
    write_manifest(dest, final, {**footer, VIEW_FILES: old_views}, pending=pending)
    summary.removed = remove_stale(dest, stale)
    (dest / JOURNAL).unlink(missing_ok=True)
    # Every view is of this manifest: those asked for are rebuilt, and every file of an
    # earlier view that they did not write again (a view not asked for now) goes.
    summary.views = write_formats(dest, read_manifest(dest), manifest_meta(dest), cfg.formats)
    new_views = sorted({p.relative_to(dest).as_posix() for p in summary.views})
    summary.removed += remove_view_files(dest, [dest / p for p in old_views if p not in set(new_views)])
    if new_views != old_views:
        write_manifest(dest, final, {**footer, VIEW_FILES: new_views}, pending=pending)
    summary.rows = read_manifest(dest, as_frame=True)
    summary.seconds = time.perf_counter() - t0
    return summary


def _render_all(out, meta, todo, fps_of, encoder, segmenter, summary, finished, dest,
                tracker: Progress) -> None:
    """Render every planned clip (one decode per source) and book each row."""
    jobs = {vid: [j for _, j, _ in items] for vid, items in todo.items()}
    rendered = render_corpus_videos(meta, jobs, encoder=encoder, segmenter=segmenter,
                                    check=lambda ref: source_problem(out, ref, fps_of[ref.video_id]))
    for vid, ref, reason in rendered:
        for r, job, key in todo[vid]:
            err = reason or job.error
            if err:
                log.warning("event at frame %d of %s not exported: %s", r["peak_frame"], ref.path, err)
                summary.failures.append({"video_id": vid, "path": one_line(str(ref.path)),
                                         "peak_frame": r["peak_frame"], "reason": err})
                tracker.done(f"{r['name']} failed")
                continue
            finished[r["name"]] = finished_row(r, job, dest, encoder, key)
            summary.written += 1
            tracker.done(r["name"])


def source_problem(out: Path, ref: VideoRef, fingerprint) -> str | None:
    """Why the source cannot be cut any more, or None: by its size and first and last
    MiB (an export decodes only its clips, so it never reads whole files). A source that
    changed since its scan is flagged in OUT (:func:`flag_changed`), so that the next scan
    rescans it even when its stats look unchanged."""
    shown = one_line(str(ref.path))
    if not ref.path.exists():
        return f"source {shown} no longer exists"
    if fingerprint is None:
        log.warning("no score table for %s; cannot check that it is unchanged", ref.path)
        return None
    try:
        now = file_fingerprint(ref.path)
    except OSError as exc:
        return f"cannot read {shown}: {exc.strerror}"
    if not same_content(now, fingerprint):
        flag_changed(out, str(ref.path), ref.video_id, "changed since it was scanned")
        return f"{shown} changed since it was scanned; the next `cornermine scan` rescans it"
    return None


# --- the views: files of the labelling-tool views, listed in the manifest footer

VIEW_FILES = "view_files"  # manifest footer key: the views' files, relative to DEST


def old_view_files(dest: Path) -> list[str]:
    """The view files (relative to DEST) of the export in DEST, if any. A manifest of an
    older version does not list them: then every file in the folders of the views it
    asked for (``DEST/<format>/``, cornermine's own)."""
    if not (dest / MANIFEST).is_file():
        return []
    meta = manifest_meta(dest)
    listed = meta.get(VIEW_FILES)
    if isinstance(listed, list):
        return sorted(p for p in listed if isinstance(p, str) and p and not p.startswith("/")
                      and ".." not in Path(p).parts)
    asked = (meta.get("export") or {}).get("formats") or []
    found = []
    for name in asked:
        folder = dest / str(name)
        if name in LABELLING_VIEWS and folder.is_dir() and not folder.is_symlink():
            found += [f.relative_to(dest).as_posix() for f in folder.rglob("*")
                      if f.is_file() and not f.is_symlink()]
    return sorted(found)


# --- the journal: what a running export may leave behind ------------------------

JOURNAL = ".export-journal.json"


def job_outputs(job, dest: Path) -> list[str]:
    """Paths (relative to DEST) that rendering ``job`` may create: its files and its
    frames folder (whose every file then counts)."""
    paths = [job.clip, job.overlay, job.peak_still, job.frames_dir]
    return [p.relative_to(dest).as_posix() for p in paths if p is not None]


def read_journal(dest: Path) -> set[str]:
    """What an earlier export that did not finish may have written (relative paths)."""
    try:
        listed = json.loads((dest / JOURNAL).read_text())
    except (OSError, ValueError):
        return set()
    if not isinstance(listed, list):
        return set()
    return {p for p in listed if isinstance(p, str) and p and not p.startswith("/")
            and ".." not in Path(p).parts}


def write_journal(dest: Path, paths: set[str]) -> None:
    with atomic_file(dest / JOURNAL) as tmp:
        tmp.write_text(json.dumps(sorted(paths)))


def journaled_files(dest: Path, journal: set[str]) -> list[Path]:
    """The files a journal covers: its files, and every file in its frames folders."""
    found = []
    for rel in journal:
        p = dest / rel
        if p.is_dir() and not p.is_symlink():
            found += [f for f in p.iterdir() if f.is_file()]
        elif p.is_file():
            found.append(p)
    return found


def _remove_own_temporaries(dest: Path, trees: list[Path]) -> None:
    """Delete this process's ``.*.tmp-<pid>*`` files in DEST (a full disk stopped it)."""
    mine = f".tmp-{os.getpid()}"
    for folder in [dest, *[t for t in trees if t.is_dir() and not t.is_symlink()]]:
        for p in (folder.glob(".*.tmp-*") if folder == dest else folder.rglob(".*.tmp-*")):
            if mine in p.name and p.is_file() and not p.is_symlink():
                p.unlink(missing_ok=True)


def _cfg_dict(cfg: ExportConfig) -> dict:
    """The export settings as the manifest records them: the selection's fields, then ours."""
    d = {**dataclasses.asdict(cfg.selection), **dataclasses.asdict(cfg)}
    del d["selection"]
    d["formats"] = list(cfg.formats)
    return d
