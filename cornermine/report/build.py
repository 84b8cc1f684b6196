"""``cornermine report``: a self-contained HTML review page of a scan and its top events.

``DEST/index.html`` embeds every picture as a base64 data URI (plots as PNG,
thumbnails as JPEG) and loads nothing from the network; only the clip links point
to files. By default the report runs the export itself (``--top`` events, clips
only) into DEST (clips in ``DEST/clips``, the manifest beside ``index.html``, so
DEST can be passed as ``--export`` later); with ``export_dir`` it reads that export's manifest
instead and links to its clips. Thumbnails are that export's overlay stills when it
has them, else rendered into ``DEST/thumbs`` from the stored patch scores, with the
segmenter run on the peak frame of each shown event only (never on every clip frame).
Plots use matplotlib's Agg backend.
"""

from __future__ import annotations

import base64
import dataclasses
import logging
import time
from pathlib import Path

import cv2
import numpy as np

from cornermine.corpus.meta import CorpusMeta, Stats
from cornermine.corpus.read import (
    corpus_meta,
    corpus_selection,
    frame_objects,
    frame_patches,
    iter_video_columns,
    video_series,
)
from cornermine.corpus.registry import MODES
from cornermine.errors import UsageError
from cornermine.export.config import ExportConfig
from cornermine.export.manifest import manifest_meta, read_manifest
from cornermine.export.media import resolve_codec, thumbnail
from cornermine.export.overlay import overlay_segmenter
from cornermine.export.plan import check_dest
from cornermine.export.render import RenderJob, render_corpus_videos
from cornermine.export.run import export, source_problem, table_fingerprint
from cornermine.report.config import ReportConfig
from cornermine.report.html import render_page
from cornermine.report.plots import distribution_plot, timeline_plot
from cornermine.score import minmax_normalize
from cornermine.store.files import atomic_file
from cornermine.store.layout import prepare_dest
from cornermine.store.tables import read_errors
from cornermine.version import __version__

log = logging.getLogger(__name__)

HIST_BINS = 50


def corpus_stats(out: Path, score: str) -> dict:
    """One streaming pass: histogram of the score, counts and per-video extremes."""
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    per_video, frames, scored, seconds = {}, 0, 0, 0.0
    for vid, c in iter_video_columns(out, ["time_s", score]):
        s = c[score].astype(np.float64)
        ok = s[~np.isnan(s)]
        hist += np.histogram(ok, bins=HIST_BINS, range=(0.0, 1.0))[0]
        frames += len(s)
        scored += len(ok)
        dur = float(c["time_s"].max() - c["time_s"].min()) if len(s) > 1 else 0.0
        seconds += dur
        per_video[vid] = {"max": float(ok.max()) if len(ok) else float("nan"),
                          "mean": float(ok.mean()) if len(ok) else float("nan"), "seconds": dur}
    return {"hist": hist, "frames": frames, "scored": scored, "seconds": seconds,
            "per_video": per_video}


def minmax_histogram(out: Path, meta: CorpusMeta, score: str) -> np.ndarray | None:
    """Under a quantile normalisation, the histogram ``eps`` would have had under the
    paper's min-max (corpus-wide or per video, as normalised), to show what the
    quantile changed; None otherwise. One streaming pass over the column eps normalises."""
    settings = meta.settings
    mode = MODES[settings.normalize]
    if not mode.quantile or score != "eps":
        return None
    ranges: dict[str, Stats] = {v.video_id: v for v in meta.videos} if mode.per_group else {}
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    source = settings.eps_source
    for vid, c in iter_video_columns(out, [source]):
        ext = ranges.get(vid, meta)
        eps = minmax_normalize(c[source].astype(np.float64), ext.eps_prime_min, ext.eps_prime_max)
        hist += np.histogram(eps[~np.isnan(eps)], bins=HIST_BINS, range=(0.0, 1.0))[0]
    return hist


def _jpeg_uri(rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(thumbnail(rgb), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, 82])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode() if ok else ""


def render_stills(out: Path, meta: CorpusMeta, rows: list[dict], folder: Path) -> dict[str, Path]:
    """Peak overlay stills (``folder/<name>.jpg``) for manifest rows that have none, drawn by
    the export's renderer (one decode per video)."""
    ranges: dict[str, list[tuple[int, int]]] = {}
    for r in rows:
        ranges.setdefault(r["video_id"], []).append((r["peak_frame"], r["peak_frame"]))
    patches, scores = frame_patches(out, ranges, rows[0]["score"] if rows else "eps")
    objects = frame_objects(out, ranges)
    jobs: dict[str, list[RenderJob]] = {}
    for r in rows:
        vid, peak = r["video_id"], r["peak_frame"]
        box = None if r["patch_row"] < 0 else (r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"])
        p = patches.get((vid, peak))
        jobs.setdefault(vid, []).append(RenderJob(
            r["name"], peak, peak, peak, box, peak_still=folder / f"{r['name']}.jpg",
            patches={} if p is None else {peak: p}, eps={peak: scores.get((vid, peak), float("nan"))},
            vmax=0.0 if p is None else float(np.nanmax(p)),
            objects={peak: objects[(vid, peak)]} if (vid, peak) in objects else {}))
    seg, _ = overlay_segmenter(meta)
    left_out = set()
    for vid, ref, reason in render_corpus_videos(
            meta, jobs, encoder=resolve_codec("auto"), segmenter=seg,
            check=lambda ref: source_problem(out, ref, table_fingerprint(out, ref.video_id))):
        if reason:
            log.warning("report: no thumbnail for %s: %s", ref.path, reason)
            left_out.add(vid)
    return {j.name: j.peak_still for vid, js in jobs.items() if vid not in left_out
            for j in js if j.error is None}


def _event_rows(out: Path, dest: Path, meta: CorpusMeta, cfg: ReportConfig,
                progress: bool = False) -> tuple[list[dict], Path]:
    """Manifest rows of the events shown, and the folder their paths are relative to."""
    if cfg.export_dir is not None:
        base = Path(cfg.export_dir)
        rows = read_manifest(base)
        known = {v.video_id for v in meta.videos}
        foreign = [r for r in rows if r["video_id"] not in known]
        if foreign:
            of, vid = manifest_meta(base).get("out"), foreign[0]["video_id"]
            if of == str(Path(out).resolve()):
                raise UsageError(f"--export {base} lists video {vid}, which the corpus of {out} no longer "
                                 "holds; export again, or leave --export out")
            raise UsageError(f"--export {base} is an export of {of or 'another scan'}, not of {out} (video "
                             f"{vid} is not in its corpus); pass an export of this OUT, or leave --export out")
        return rows[: cfg.selection.top], base
    base = dest  # clips in DEST/clips, the manifest beside index.html: DEST is an export too
    # Clips only: overlay videos would segment every clip frame; the stills below
    # segment one frame per event. Overlay videos are ``export --overlay``'s job.
    summary = export(out, base, ExportConfig(cfg.selection, overlay=False), progress=progress)
    for f in summary.failures:
        log.warning("report: event at frame %d of %s left out: %s", f["peak_frame"], f["path"],
                    f["reason"])
    return read_manifest(base), base


def build_report(out: str | Path, dest: str | Path, cfg: ReportConfig | None = None, *,
                 progress: bool = False) -> Path:
    """Write ``DEST/index.html`` for the scan in OUT; returns its path.

    ``progress`` draws a bar over the events it exports; without it each is logged."""
    cfg = cfg or ReportConfig()
    out, dest = Path(out), Path(dest)
    check_dest(out, dest, ("thumbs",))
    t0 = time.perf_counter()
    meta = corpus_meta(out)
    prepare_dest(dest, "report")
    sel = corpus_selection(out, cfg.selection)
    cfg = dataclasses.replace(cfg, selection=sel)
    stats = corpus_stats(out, sel.score)
    rows, base = _event_rows(out, dest, meta, cfg, progress)
    missing = [r for r in rows if not (r.get("overlay_peak_path") and (base / r["overlay_peak_path"]).is_file())]
    stills = render_stills(out, meta, missing, dest / "thumbs") if missing else {}
    for r in rows:
        still = stills.get(r["name"]) or (base / r["overlay_peak_path"] if r.get("overlay_peak_path") else None)
        img = cv2.imread(str(still)) if still is not None else None
        r["thumb"] = _jpeg_uri(cv2.cvtColor(img, cv2.COLOR_BGR2RGB)) if img is not None else ""
    names = {v.video_id: v.rel_path for v in meta.videos}
    top_videos = list(dict.fromkeys(r["video_id"] for r in rows))[: cfg.videos]
    timelines = []
    for vid in top_videos:
        evs = [r for r in rows if r["video_id"] == vid]
        timelines.append({"video_id": vid, "rel_path": names.get(vid, vid), "events": evs,
                          "plot": timeline_plot(video_series(out, vid, ["time_s", sel.score, "mse", "mse_blur"]),
                                                evs, sel.score)})
    page = render_page(
        out=out, dest=dest, base=base, meta=meta, stats=stats, rows=rows, timelines=timelines,
        errors=read_errors(out).num_rows, score=sel.score, version=__version__,
        distribution=distribution_plot(stats["hist"], [r["eps_peak"] for r in rows], sel.score,
                                       minmax_histogram(out, meta, sel.score),
                                       meta.settings.name),
    )
    path = dest / "index.html"
    with atomic_file(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    log.info("report written to %s in %.1f s", path, time.perf_counter() - t0)
    return path
