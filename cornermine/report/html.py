"""The HTML of ``cornermine report``: one page, inline CSS and JS, no network.

Each event is a card with an inline ``<video>`` player of its clip (the
heat-map still as poster, at least 480 px wide), a caption in page text, and
accept/reject controls (:mod:`cornermine.report.review`).

Every string that comes from the data (paths, names, ids) goes through
:func:`esc`, and every link through :func:`href` (percent-encoded, then escaped).
"""

from __future__ import annotations

import html
import os
import time
import urllib.parse
from pathlib import Path

from cornermine.corpus.groups import DEFAULT_GROUP_BY
from cornermine.corpus.meta import CorpusMeta, range_text
from cornermine.corpus.registry import MODES
from cornermine.report.review import (
    REVIEW_CSS,
    REVIEW_JS,
    events_json,
    toolbar,
    verdict_controls,
)
from cornermine.store.names import display_name

CSS = """
:root { --ink:#1d2330; --mute:#667085; --line:#e4e7ec; --bg:#f6f7f9; --card:#fff;
        --accent:#d62728; --amber:#f59e0b; }
* { box-sizing:border-box; }
body { margin:0; font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;
       color:var(--ink); background:var(--bg); }
header { background:linear-gradient(120deg,#111827,#312e81); color:#fff; padding:28px 40px 22px; }
header h1 { margin:0; font-size:26px; letter-spacing:.2px; }
header p { margin:6px 0 0; color:#c7d2fe; font-size:13px; word-break:break-all; }
main { max-width:1200px; margin:0 auto; padding:24px 32px 48px; }
h2 { font-size:18px; margin:34px 0 12px; }
h2 small { color:var(--mute); font-weight:400; font-size:13px; margin-left:8px; }
.stats { display:grid; grid-template-columns:repeat(auto-fill,minmax(170px,1fr)); gap:12px; }
.stat { background:var(--card); border:1px solid var(--line); border-radius:10px; padding:12px 14px; }
.stat b { display:block; font-size:22px; }
.stat span { color:var(--mute); font-size:12px; text-transform:uppercase; letter-spacing:.5px; }
.panel { background:var(--card); border:1px solid var(--line); border-radius:10px; padding:14px; }
.panel img { width:100%; height:auto; display:block; }
.config { color:var(--mute); font-size:13px; margin-top:10px; }
.config code { background:#eef0f4; padding:1px 5px; border-radius:4px; color:var(--ink); }
.grid { display:grid; grid-template-columns:repeat(auto-fill,minmax(480px,1fr)); gap:18px; }
.event { background:var(--card); border:1px solid var(--line); border-radius:10px; overflow:hidden; }
.event .player { position:relative; background:#000; }
.event video { width:100%; min-width:480px; display:block; aspect-ratio:16/9; background:#000; }
.rank { position:absolute; top:8px; right:8px; background:var(--accent); color:#fff;
        font-weight:700; border-radius:999px; padding:2px 12px; font-size:15px; pointer-events:none; }
.meta { padding:12px 14px 14px; font-size:15px; }
.meta .name { font-weight:600; word-break:break-all; }
.meta .caption { font-size:16px; margin:2px 0; }
.meta .row { color:var(--mute); font-size:14px; }
.bar { height:6px; background:#eef0f4; border-radius:3px; margin:8px 0; }
.bar i { display:block; height:6px; border-radius:3px; background:linear-gradient(90deg,#fbbf24,#d62728); }
.links a { color:#3730a3; text-decoration:none; margin-right:12px; font-weight:600; }
.timeline { margin-bottom:18px; }
.timeline h3 { margin:0 0 6px; font-size:14px; word-break:break-all; }
.legend { color:var(--mute); font-size:13px; }
footer { color:var(--mute); font-size:12px; text-align:center; padding:20px; }
"""


def esc(value) -> str:
    """``value`` as HTML text; a file name that is not UTF-8 in its display form."""
    return html.escape(display_name(str(value)), quote=True)


def href(target: Path, page_dir: Path) -> str:
    """A relative, percent-encoded, HTML-escaped link from the page to ``target``."""
    rel = Path(os.path.relpath(target, page_dir)).as_posix()
    return esc(urllib.parse.quote(rel))


def normalization_label(meta: CorpusMeta, score: str = "eps") -> str:
    """How the corpus was normalised, in words (from the corpus metadata), naming what
    is not the paper's method (eps from another column, another mode, ``score``
    eps_smooth)."""
    st = meta.settings
    mode = MODES[st.normalize]
    label = mode.words.format(q=st.clip or 0.0)
    if mode.grouped and st.group_by != DEFAULT_GROUP_BY:
        label = (label.replace("each video", "each group").replace("per video", "per group")
                 + f", grouped by {st.group_by}")
    unlike = st.not_the_papers(smoothed=score in ("eps_smooth", "eps_ego"))
    return label + (f" (not the paper's method: {'; '.join(unlike)})" if unlike else "")


def _stat(value, label: str) -> str:
    return f'<div class="stat"><b>{esc(value)}</b><span>{esc(label)}</span></div>'


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.1f} s"


def ranking_phrase(meta: CorpusMeta, score: str) -> str:
    """The column the events are ranked by and the smoothing it really used: the corpus'
    ``smooth`` (which a scan without ``--smooth`` leaves at the default), not the scan
    setting stored in its config."""
    smooth = meta.settings.smooth
    averaged = f"causal moving average over {smooth:g} s" if smooth > 0 else "no smoothing"
    if score == "eps_ego":
        return f"ranked by eps_ego (eps, {averaged}, plus the ego vehicle's sudden stop)"
    if score == "eps_smooth" and smooth > 0:
        return f"ranked by {score} ({averaged})"
    return f"ranked by {score} (no smoothing)"


def _stats_block(meta: CorpusMeta, stats: dict, rows: list, errors: int, score: str) -> str:
    cfg = meta.config or {}  # as stored, so that sizes read [512, 256]
    cards = [
        _stat(meta.n_videos, "videos"), _stat(f"{stats['frames']:,}", "frames"),
        _stat(f"{stats['scored']:,}", "scored frames"), _stat(_duration(stats["seconds"]), "of video"),
        _stat(len(rows), "events shown"), _stat(errors, "failed videos"),
    ]
    conf = ", ".join(f"<code>{esc(k)}={esc(cfg.get(k))}</code>" for k in
                     ("predictor", "segmenter", "size", "history", "blur", "patch"))
    return (f'<div class="stats">{"".join(cards)}</div>'
            f'<div class="config">Scan: {conf}; {esc(ranking_phrase(meta, score))}; '
            f'{esc(range_text(meta))}; config hash '
            f'<code>{esc(meta.config_hash)}</code></div>')


def _event_card(idx: int, r: dict, base: Path, dest: Path) -> str:
    clip = href(base / r["clip_path"], dest)
    links = [f'<a href="{clip}">clip file</a>']
    if r.get("overlay_path"):
        links.append(f'<a href="{href(base / r["overlay_path"], dest)}">heat-map clip</a>')
    patch = f"patch ({r['patch_row']}, {r['patch_col']})" if r["patch_row"] >= 0 else "no patch"
    poster = f' poster="{r["thumb"]}"' if r.get("thumb") else ""
    return (
        f'<div class="event" data-idx="{idx}"><div class="player">'
        f'<video controls preload="none" playsinline{poster} src="{clip}" '
        f'aria-label="clip of event {esc(r["rank"])}"></video>'
        f'<span class="rank">#{esc(r["rank"])}</span></div><div class="meta">'
        f'<div class="caption"><b>#{esc(r["rank"])}</b> &middot; {esc(r["score"])} '
        f'<b>{r["eps_peak"]:.3f}</b> &middot; peak frame {esc(r["peak_frame"])} '
        f'({r["peak_s"]:.2f} s)</div>'
        f'<div class="name">{esc(r["rel_path"])}</div>'
        f'<div class="bar"><i style="width:{max(2.0, 100 * float(r["eps_peak"])):.1f}%"></i></div>'
        f'<div class="row">event {r["start_s"]:.2f}-{r["end_s"]:.2f} s '
        f'(frames {esc(r["start_frame"])}-{esc(r["end_frame"])}), mean {r["eps_mean"]:.3f}, '
        f'{esc(patch)}</div>'
        f'<div class="links">{"".join(links)}</div>{verdict_controls(idx)}</div></div>'
    )


def render_page(*, out: Path, dest: Path, base: Path, meta: CorpusMeta, stats: dict, rows: list,
                timelines: list, errors: int, score: str, version: str, distribution: str) -> str:
    """The whole page as a string."""
    cards = "".join(_event_card(i, r, base, dest) for i, r in enumerate(rows)) \
        or "<p>No events were selected.</p>"
    names = {r["video_id"]: r["rel_path"] for r in rows}
    tools = toolbar(sorted(((esc(v), esc(n)) for v, n in names.items()), key=lambda x: x[1]))
    report_id = esc(f"{Path(out).resolve()}:{meta.config_hash}")
    norm = normalization_label(meta, score)
    tl = "".join(
        f'<div class="panel timeline"><h3>{esc(t["rel_path"])}</h3>'
        f'<img src="{t["plot"]}" alt="timeline of {esc(t["rel_path"])}"></div>' for t in timelines)
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    seg = (meta.config or {}).get("segmenter", "none")  # as stored: absent is none
    mask_note = "" if seg == "none" else ", cyan outline: relevant classes"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>cornermine report: {esc(Path(out).name)}</title>
<style>{CSS}{REVIEW_CSS}</style></head>
<body data-report-id="{report_id}">
<header><h1>Corner cases in {esc(Path(out).name)}</h1>
<p>{esc(Path(out).resolve())} &middot; generated {esc(when)} by cornermine {esc(version)}</p></header>
<main>
<h2>Corpus</h2>
{_stats_block(meta, stats, rows, errors, score)}
<h2>Score distribution<small>{esc(score)} over every scored frame (log scale);
normalised {esc(norm)}</small></h2>
<div class="panel"><img src="{distribution}" alt="distribution of {esc(score)}"></div>
<h2>Top events<small>poster: heat-map of patch eps{mask_note}, green box: peak patch;
play for the clip; accept or reject, then save review.csv</small></h2>
{tools}
<div class="grid" id="cm-grid">{cards}</div>
<script type="application/json" id="cm-events">{events_json(rows)}</script>
<script>{REVIEW_JS}</script>
<h2>Timelines<small>upper: {esc(score)} with exported events (amber, #rank);
lower: D_MSE unblurred (dashed) and blurred (solid), as in Bolte et al. 2019, Fig. 6</small></h2>
{tl or "<p>No timelines.</p>"}
</main>
<footer>cornermine {esc(version)} &middot; self-contained page: pictures are embedded,
clips are files next to it; review.csv goes to your downloads folder</footer>
</body></html>
"""
