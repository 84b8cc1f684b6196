"""The review tools of ``cornermine report``: sorting, filtering, accept/reject, review.csv.

Plain JavaScript inlined into the page; no server and no network. The events
travel as JSON in ``<script type="application/json" id="cm-events">``; each
card carries ``data-idx`` into that list. Verdicts and notes live in the page
(and in ``localStorage`` under the report's id, so a reload keeps them);
*Save review.csv* downloads them as a CSV with the columns of
:data:`REVIEW_COLUMNS`, which ``cornermine evaluate --labels review.csv`` reads
(accepted events become labelled intervals, see :mod:`cornermine.evaluation.labels`).
"""

from __future__ import annotations

import json

from cornermine.store.names import display_name

# Order of the columns of review.csv (the JS below writes them in this order).
REVIEW_COLUMNS = ("video_id", "path", "rank", "peak_frame", "start_frame", "end_frame",
                  "start_s", "end_s", "eps_peak", "verdict", "note")

REVIEW_CSS = """
.tools { position:sticky; top:0; z-index:5; background:var(--card); border:1px solid var(--line);
         border-radius:10px; padding:10px 14px; display:flex; flex-wrap:wrap; gap:10px 18px;
         align-items:center; margin-bottom:14px; font-size:14px; }
.tools label { color:var(--mute); }
.tools select, .tools button, .verdict button, .verdict input { font:inherit; font-size:14px; }
.tools .count { margin-left:auto; color:var(--mute); }
button.save { background:#3730a3; color:#fff; border:0; border-radius:6px; padding:6px 14px;
              font-weight:600; cursor:pointer; }
.verdict { display:flex; gap:8px; align-items:center; margin-top:10px; }
.verdict button { border:1px solid var(--line); background:#f9fafb; border-radius:6px;
                  padding:4px 12px; cursor:pointer; font-weight:600; }
.verdict input { flex:1; min-width:0; border:1px solid var(--line); border-radius:6px; padding:4px 8px; }
.event[data-verdict="accept"] { border-color:#16a34a; box-shadow:0 0 0 2px #16a34a55; }
.event[data-verdict="reject"] { border-color:#9ca3af; opacity:.72; }
.event[data-verdict="accept"] button.accept { background:#16a34a; color:#fff; border-color:#16a34a; }
.event[data-verdict="reject"] button.reject { background:#4b5563; color:#fff; border-color:#4b5563; }
"""


def events_json(rows: list[dict]) -> str:
    """The events as JSON that is safe inside a <script> element."""
    keep = [{c: r.get(c) for c in REVIEW_COLUMNS if c not in ("verdict", "note", "path")}
            | {"path": display_name(r.get("rel_path") or ""), "peak_s": r.get("peak_s")} for r in rows]
    text = json.dumps(keep, default=float)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def toolbar(videos: list[tuple[str, str]]) -> str:
    """The sort / filter / save bar; ``videos`` = [(video_id, escaped name)]."""
    opts = "".join(f'<option value="{vid}">{name}</option>' for vid, name in videos)
    return (
        '<div class="tools" id="cm-tools">'
        '<label>Sort <select id="cm-sort">'
        '<option value="score">score, highest first</option>'
        '<option value="video">video, then time</option>'
        '<option value="time">time in video</option></select></label>'
        f'<label>Video <select id="cm-video"><option value="">all videos</option>{opts}</select></label>'
        '<label>Show <select id="cm-show"><option value="">all events</option>'
        '<option value="open">not reviewed</option><option value="accept">accepted</option>'
        '<option value="reject">rejected</option></select></label>'
        '<button type="button" class="save" id="cm-save">Save review.csv</button>'
        '<span class="count" id="cm-count"></span></div>'
    )


def verdict_controls(idx: int) -> str:
    return (f'<div class="verdict"><button type="button" class="accept" data-verdict="accept" '
            f'data-idx="{idx}">Accept</button><button type="button" class="reject" '
            f'data-verdict="reject" data-idx="{idx}">Reject</button>'
            f'<input type="text" class="note" data-idx="{idx}" placeholder="note" '
            f'aria-label="note for event {idx + 1}"></div>')


REVIEW_JS = """
(function () {
  const events = JSON.parse(document.getElementById('cm-events').textContent);
  const grid = document.getElementById('cm-grid');
  const cards = Array.from(grid.querySelectorAll('.event'));
  const store = 'cornermine-review:' + document.body.dataset.reportId;
  let state = {};
  try { state = JSON.parse(localStorage.getItem(store) || '{}'); } catch (e) { state = {}; }
  const key = i => events[i].video_id + ':' + events[i].peak_frame;
  function remember() { try { localStorage.setItem(store, JSON.stringify(state)); } catch (e) {} }
  function paint() {
    let acc = 0, rej = 0;
    for (const card of cards) {
      const s = state[key(+card.dataset.idx)] || {};
      if (s.verdict) card.dataset.verdict = s.verdict; else delete card.dataset.verdict;
      acc += s.verdict === 'accept'; rej += s.verdict === 'reject';
      const note = card.querySelector('input.note');
      if (note && document.activeElement !== note) note.value = s.note || '';
    }
    document.getElementById('cm-count').textContent =
      acc + ' accepted, ' + rej + ' rejected, ' + (events.length - acc - rej) + ' to review';
    filter();
  }
  function filter() {
    const vid = document.getElementById('cm-video').value;
    const show = document.getElementById('cm-show').value;
    for (const card of cards) {
      const e = events[+card.dataset.idx], v = (state[key(+card.dataset.idx)] || {}).verdict;
      const ok = (!vid || e.video_id === vid) &&
        (!show || (show === 'open' ? !v : v === show));
      card.hidden = !ok;
    }
  }
  const orders = {
    score: (a, b) => b.eps_peak - a.eps_peak || a.rank - b.rank,
    video: (a, b) => (a.path < b.path ? -1 : a.path > b.path ? 1 : 0) || a.peak_frame - b.peak_frame,
    time: (a, b) => a.peak_s - b.peak_s || a.rank - b.rank,
  };
  function sort() {
    const cmp = orders[document.getElementById('cm-sort').value];
    cards.slice().sort((x, y) => cmp(events[+x.dataset.idx], events[+y.dataset.idx]))
      .forEach(c => grid.appendChild(c));
  }
  grid.addEventListener('click', ev => {
    const b = ev.target.closest('button[data-verdict]');
    if (!b) return;
    const k = key(+b.dataset.idx), s = state[k] || {};
    s.verdict = s.verdict === b.dataset.verdict ? '' : b.dataset.verdict;
    state[k] = s; remember(); paint();
  });
  grid.addEventListener('input', ev => {
    if (!ev.target.matches('input.note')) return;
    const k = key(+ev.target.dataset.idx);
    state[k] = Object.assign(state[k] || {}, {note: ev.target.value}); remember();
  });
  function cell(v) {
    let t = v === null || v === undefined ? '' : String(v);
    if (/^[=+\\-@\\t\\r]/.test(t)) t = "'" + t;  // no formulas when opened in a spreadsheet
    return /[",\\n\\r]/.test(t) ? '"' + t.replace(/"/g, '""') + '"' : t;
  }
  function csv() {
    const cols = COLUMNS;
    const lines = [cols.join(',')];
    events.forEach((e, i) => {
      const s = state[key(i)] || {};
      if (!s.verdict && !s.note) return;
      const row = Object.assign({}, e, {verdict: s.verdict || '', note: s.note || ''});
      lines.push(cols.map(c => cell(row[c])).join(','));
    });
    return lines.join('\\n') + '\\n';
  }
  document.getElementById('cm-save').addEventListener('click', () => {
    const a = document.createElement('a');
    a.href = URL.createObjectURL(new Blob([csv()], {type: 'text/csv'}));
    a.download = 'review.csv';
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
  });
  document.getElementById('cm-sort').addEventListener('change', sort);
  document.getElementById('cm-video').addEventListener('change', filter);
  document.getElementById('cm-show').addEventListener('change', filter);
  paint();
})();
""".replace("COLUMNS", json.dumps(list(REVIEW_COLUMNS)))
