"""``OUT/runs.jsonl``: one line when a run starts and one when it ends (read by
``cornermine status``), and one whenever the corpus is built with other normalisation
settings than the last recorded ones (``corpus_settings``: so that a damaged
``corpus.parquet`` is rebuilt as it was). Trimmed to the last :data:`RUNS_KEEP` lines,
keeping the last settings line.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from cornermine.errors import disk_full_error, is_disk_full
from cornermine.store.files import atomic_file
from cornermine.store.layout import RUNS_FILE

# --- runs.jsonl: one line per run start and end ------------------------------

RUNS_KEEP = 1000  # lines kept when the log is compacted


def append_run(out: Path, record: dict) -> None:
    """Append one JSON line; a line torn by a kill is skipped by :func:`read_runs`."""
    path = Path(out) / RUNS_FILE
    record = {"time": time.time(), "host": socket.gethostname(), "pid": os.getpid(), **record}
    line = json.dumps(record, sort_keys=True, default=str) + "\n"
    try:
        if path.exists() and path.stat().st_size > 4 << 20:
            every = path.read_text(errors="replace").splitlines(keepends=True)
            lines = every[-RUNS_KEEP:]
            kept = [ln for ln in every if f'"event": "{SETTINGS_EVENT}"' in ln][-1:]
            if kept and kept[0] not in lines:
                lines = kept + lines
            with atomic_file(path) as tmp:
                tmp.write_text("".join(lines))
        with open(path, "a+b") as fh:
            # A power loss can leave a last line without its newline: start on a new
            # line, so that this record is not glued to the torn one and lost with it.
            torn = fh.seek(0, os.SEEK_END) > 0 and fh.seek(-1, os.SEEK_END) >= 0 and fh.read(1) != b"\n"
            fh.write((b"\n" if torn else b"") + line.encode())
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full_error(path) from None
        raise


def read_runs(out: Path) -> list[dict]:
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return []
    runs = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            runs.append(json.loads(line))
        except ValueError:
            continue
    return runs


def held_back(out: Path) -> int:
    """How many videos the last finished scan of OUT held back by ``--min-age``."""
    last = next((r for r in reversed(read_runs(out)) if r.get("event") == "end"), None)
    pending = last.get("videos_pending") if last else None
    return pending if isinstance(pending, int) else 0


SETTINGS_EVENT = "corpus_settings"
SETTINGS_KEYS = ("normalize", "clip", "smooth", "eps_source_asked", "group_by")


def recorded_settings(out: Path) -> dict | None:
    """The normalisation settings of the last corpus build (keys :data:`SETTINGS_KEYS`),
    or None when OUT records none (written by an older version)."""
    last = next((r for r in reversed(read_runs(out)) if r.get("event") == SETTINGS_EVENT), None)
    return None if last is None else {k: last.get(k) for k in SETTINGS_KEYS}


def record_settings(out: Path, meta: dict) -> None:
    """Log the settings of a corpus just built, unless they are the recorded ones."""
    settings = {k: meta.get(k) for k in SETTINGS_KEYS}
    if recorded_settings(out) != settings:
        append_run(out, {"event": SETTINGS_EVENT, **settings})
