"""``OUT/runs.jsonl``: one line when a run starts and one when it ends (read by
``cornermine status``), trimmed to the last :data:`RUNS_KEEP` lines.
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
            lines = path.read_text().splitlines(keepends=True)[-RUNS_KEEP:]
            with atomic_file(path) as tmp:
                tmp.write_text("".join(lines))
        with open(path, "a") as fh:
            fh.write(line)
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
