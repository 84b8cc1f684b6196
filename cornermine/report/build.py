"""``cornermine report``: a self-contained HTML review page of a scan and its top events.

``DEST/index.html`` embeds every picture as a base64 data URI (plots as PNG,
thumbnails as JPEG) and loads nothing from the network; only the clip links point
to files. By default the report runs the export itself (``--top`` events, clips
only) into ``DEST/clips``; with ``export_dir`` it reads that export's manifest
instead and links to its clips. Thumbnails are that export's overlay stills when it
has them, else rendered into ``DEST/thumbs`` from the stored patch scores, with the
segmenter run on the peak frame of each shown event only (never on every clip frame).
Plots use matplotlib's Agg backend.
"""

from __future__ import annotations

import base64
import io
import logging
import time
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

from .. import __version__
from ..export.media import resolve_codec, thumbnail
from ..errors import UsageError
from ..events import Selection, resolve_score
from ..export.run import (
    ExportConfig, overlay_segmenter, check_dest, collect_patches, corpus_meta, export, iter_video_columns,
)
from ..export.manifest import read_manifest
from ..normalization import QUANTILE_MODES, normalize_name
from ..export.render import Geometry, Job, render_video
from .html import render_page
from ..score import minmax_normalize
from ..store import CORPUS_FILE, read_errors
from ..video import VideoRef

log = logging.getLogger(__name__)

HIST_BINS = 50


@dataclass(frozen=True)
class ReportConfig:
    """``top`` events shown (and exported), ``videos`` timelines, ``export_dir`` to reuse."""

    top: int = 12
    videos: int = 4
    min_gap: float = 2.0
    per_video_max: int | None = None
    score: str = "auto"
    export_dir: Path | None = None

    def __post_init__(self) -> None:
        if not (1 <= self.top <= 500):
            raise UsageError(f"--top must lie in 1..500 for a report, got {self.top}")
        if not (0 <= self.videos <= 50):
            raise UsageError(f"--videos must lie in 0..50, got {self.videos}")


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


def minmax_histogram(out: Path, meta: dict, score: str) -> np.ndarray | None:
    """Under a quantile normalisation, the histogram ``eps`` would have had under the
    paper's min-max (corpus-wide or per video, as normalised), to show what the
    quantile changed; None otherwise. One streaming pass over the column eps normalises."""
    if meta.get("normalize") not in QUANTILE_MODES or score != "eps":
        return None
    per_video = meta.get("normalize") == "video-quantile"
    ranges = {v["video_id"]: v for v in meta["videos"]} if per_video else {}
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    source = meta.get("eps_source") or "eps_prime"
    for vid, c in iter_video_columns(out, [source]):
        ext = ranges.get(vid, meta)
        eps = minmax_normalize(c[source].astype(np.float64), ext["eps_prime_min"],
                               ext["eps_prime_max"])
        hist += np.histogram(eps[~np.isnan(eps)], bins=HIST_BINS, range=(0.0, 1.0))[0]
    return hist


def video_series(out: Path, video_id: str, score: str) -> dict[str, np.ndarray]:
    """time_s, score, mse, mse_blur of one video (reads only its rows)."""
    t = pq.read_table(Path(out) / CORPUS_FILE, columns=["time_s", score, "mse", "mse_blur"],
                      filters=[("video_id", "==", video_id)])
    return {c: t[c].to_numpy(zero_copy_only=False).astype(np.float64) for c in t.column_names}


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def distribution_plot(hist: np.ndarray, peaks: list[float], score: str,
                      minmax_hist: np.ndarray | None = None, mode: str = "min-max") -> str:
    """Histogram of the score over [0, 1]; with ``minmax_hist`` (a quantile mode) the
    min-max histogram of the same frames is drawn over it as an outline."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 2.8))
    edges = np.linspace(0, 1, len(hist) + 1)
    ax.bar(edges[:-1], np.maximum(hist, 0), width=edges[1] - edges[0], align="edge",
           color="#4c72b0", edgecolor="white", linewidth=0.4, label=f"{score}, {mode}")
    if minmax_hist is not None:
        ax.stairs(minmax_hist, edges, color="#111827", lw=1.2, label=f"{score}, min-max (the paper's)")
        ax.legend(loc="upper center", fontsize=8, frameon=False)
    ax.set_yscale("symlog", linthresh=1)
    for p in peaks:
        ax.axvline(p, color="#c44e52", lw=1, alpha=0.7)
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"{score} (normalised corner-case score)")
    ax.set_ylabel("frames")
    ax.set_title("Distribution of the corner-case score; red lines: exported event peaks",
                 fontsize=10)
    ax.spines[["top", "right"]].set_visible(False)
    return _png(fig)


def timeline_plot(series: dict[str, np.ndarray], events: list[dict], score: str) -> str:
    """The paper's Fig. 6 layout: upper panel eps with events, lower panel D_MSE."""
    import matplotlib.pyplot as plt

    t = series["time_s"]
    fig, (up, low) = plt.subplots(2, 1, figsize=(9, 4.2), sharex=True,
                                  gridspec_kw={"height_ratios": [1.1, 1]})
    up.plot(t, series[score], color="#d62728", lw=1.3, label=f"{score} (corner-case score)")
    for e in events:
        up.axvspan(e["start_s"] - 0.5 / e["fps"], e["end_s"] + 0.5 / e["fps"], color="#ffbf00",
                   alpha=0.35, lw=0)
        up.annotate(f"#{e['rank']}", (e["peak_s"], e["eps_peak"]), textcoords="offset points",
                    xytext=(0, 4), ha="center", fontsize=8, color="#7a4a00")
        up.plot([e["peak_s"]], [e["eps_peak"]], "v", color="#7a4a00", ms=5)
    up.set_ylim(0, 1.15)
    up.set_ylabel(score)
    up.legend(loc="upper left", fontsize=8, frameon=False)
    low.plot(t, series["mse"], "--", color="#1f77b4", lw=1, label="D_MSE unblurred")
    low.plot(t, series["mse_blur"], "-", color="#2ca02c", lw=1.3, label="D_MSE blurred")
    low.set_ylabel("D_MSE")
    low.set_xlabel("time (s)")
    low.legend(loc="upper left", fontsize=8, frameon=False)
    for ax in (up, low):
        ax.spines[["top", "right"]].set_visible(False)
        ax.grid(alpha=0.25)
    return _png(fig)


def _jpeg_uri(rgb: np.ndarray) -> str:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(thumbnail(rgb), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, 82])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode() if ok else ""


def render_stills(out: Path, meta: dict, rows: list[dict], folder: Path) -> dict[str, Path]:
    """Peak overlay stills for manifest rows that have none (one decode per video)."""
    ranges = {}
    for r in rows:
        ranges.setdefault(r["video_id"], []).append((r["peak_frame"], r["peak_frame"]))
    patches, scores = collect_patches(out, ranges, rows[0]["score"] if rows else "eps")
    seg, _ = overlay_segmenter(meta, ExportConfig(Selection(top=1), overlay=True))
    scfg = meta["config"]
    relevant = ()
    if seg is not None:
        from ..config import ScanConfig
        relevant = ScanConfig.from_dict(scfg).relevant_ids
    videos = {v["video_id"]: v for v in meta["videos"]}
    stills: dict[str, Path] = {}
    for vid in ranges:
        v = videos[vid]
        jobs = []
        for r in (r for r in rows if r["video_id"] == vid):
            box = None if r["patch_row"] < 0 else (r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"])
            p = patches.get((vid, r["peak_frame"]))
            job = Job(r["name"], r["peak_frame"], r["peak_frame"], r["peak_frame"], box,
                      peak_still=folder / f"{r['name']}.jpg",
                      patches={} if p is None else {r["peak_frame"]: p},
                      eps={r["peak_frame"]: scores.get((vid, r["peak_frame"]), float("nan"))},
                      vmax=0.0 if p is None else float(np.nanmax(p)))
            jobs.append(job)
        geo = Geometry(tuple(scfg["size"]), int(scfg["patch"]), tuple(meta["patch_grid"]),
                       (int(v["source"]["width"]), int(v["source"]["height"])))
        ref = VideoRef(Path(v["path"]), v["kind"], v["rel_path"], vid)
        render_video(ref, jobs, fps=float(v["source"]["fps"]), image_fps=float(scfg["image_fps"]),
                     encoder=resolve_codec("auto"), geo=geo, segmenter=seg, relevant_ids=relevant)
        stills.update({j.name: j.peak_still for j in jobs if j.error is None})
    return stills


def _event_rows(out: Path, dest: Path, meta: dict, cfg: ReportConfig,
                progress: bool = False) -> tuple[list[dict], Path]:
    """Manifest rows of the events shown, and the folder their paths are relative to."""
    if cfg.export_dir is not None:
        base = Path(cfg.export_dir)
        return read_manifest(base)[: cfg.top], base
    base = dest / "clips"
    sel = Selection(top=cfg.top, min_gap=cfg.min_gap, per_video_max=cfg.per_video_max,
                    score=cfg.score)
    # Clips only: overlay videos would segment every clip frame; the stills below
    # segment one frame per event. Overlay videos are ``export --overlay``'s job.
    summary = export(out, base, ExportConfig(sel, overlay=False), progress=progress)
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
    check_dest(out, dest)
    t0 = time.perf_counter()
    meta = corpus_meta(out)
    cfg = dataclasses.replace(cfg, score=resolve_score(cfg.score, pq.read_schema(out / CORPUS_FILE).names))
    stats = corpus_stats(out, cfg.score)
    rows, base = _event_rows(out, dest, meta, cfg, progress)
    dest.mkdir(parents=True, exist_ok=True)
    missing = [r for r in rows if not (r.get("overlay_peak_path") and (base / r["overlay_peak_path"]).is_file())]
    stills = render_stills(out, meta, missing, dest / "thumbs") if missing else {}
    for r in rows:
        still = stills.get(r["name"]) or (base / r["overlay_peak_path"] if r.get("overlay_peak_path") else None)
        img = cv2.imread(str(still)) if still is not None else None
        r["thumb"] = _jpeg_uri(cv2.cvtColor(img, cv2.COLOR_BGR2RGB)) if img is not None else ""
    names = {v["video_id"]: v["rel_path"] for v in meta["videos"]}
    top_videos = list(dict.fromkeys(r["video_id"] for r in rows))[: cfg.videos]
    timelines = []
    for vid in top_videos:
        evs = [r for r in rows if r["video_id"] == vid]
        timelines.append({"video_id": vid, "rel_path": names.get(vid, vid), "events": evs,
                          "plot": timeline_plot(video_series(out, vid, cfg.score), evs, cfg.score)})
    page = render_page(
        out=out, dest=dest, base=base, meta=meta, stats=stats, rows=rows, timelines=timelines,
        errors=read_errors(out).num_rows, score=cfg.score, version=__version__,
        distribution=distribution_plot(stats["hist"], [r["eps_peak"] for r in rows], cfg.score,
                                       minmax_histogram(out, meta, cfg.score),
                                       normalize_name(meta.get("normalize"), meta.get("clip"))),
    )
    path = dest / "index.html"
    tmp = dest / ".index.html.tmp"
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    log.info("report written to %s in %.1f s", path, time.perf_counter() - t0)
    return path
