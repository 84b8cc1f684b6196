"""The layout of an output folder OUT, the marker of folders cornermine writes, and the
check that a folder is an OUT.

Layout of OUT::

    scores/<video_id>.parquet          one table per fully scanned video
    scores/.parts/<video_id>/part-*.parquet   progress of a video being scanned
    corpus.parquet                     every frame with normalised eps
    errors.parquet                     videos that failed, with stage and reason
    index.parquet                      cache: source and table stats of done videos
    runs.jsonl                         one line when a run starts, one when it ends
    .lock                              see cornermine.store.lock
    .cornermine                        the tool marker (TOOL_MARKER)

Discovery never descends into a folder that carries the marker (or, for folders from
versions that wrote none, looks like an OUT or an export DEST), so a scan never mines its
own output.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Iterable

from cornermine.errors import UsageError
from cornermine.store.files import atomic_file

log = logging.getLogger(__name__)


SCORES_DIR = "scores"
PARTS_DIR = ".parts"
CORPUS_FILE = "corpus.parquet"
ERRORS_FILE = "errors.parquet"
INDEX_FILE = "index.parquet"
RUNS_FILE = "runs.jsonl"


def scores_dir(out: Path) -> Path:
    return Path(out) / SCORES_DIR


def video_table_path(out: Path, video_id: str) -> Path:
    return scores_dir(out) / f"{video_id}.parquet"


def parts_dir(out: Path, video_id: str) -> Path:
    return scores_dir(out) / PARTS_DIR / video_id


def mark_tool_folder(folder: Path, kind: str) -> None:
    """Leave :data:`video.TOOL_MARKER` in an OUT or export DEST, so that a scan
    whose root contains it never reads cornermine's own output as videos."""
    marker = Path(folder) / TOOL_MARKER
    if not marker.exists():
        with atomic_file(marker) as tmp:
            tmp.write_text(json.dumps({"written_by": "cornermine", "kind": kind}) + "\n")


# A file that marks a folder cornermine wrote (an OUT or an export DEST):
# discovery never descends into such a folder, so a scan never eats its own output.
TOOL_MARKER = ".cornermine"
# Folders from versions that wrote no marker, recognised by what they hold.
_OUT_SIGNS = ("runs.jsonl", "scores")
_DEST_SIGNS = ("manifest.parquet", "clips")


def is_tool_folder(folder: Path, names: Iterable[str]) -> bool:
    """Whether ``folder`` (whose entries are ``names``) is an OUT or export DEST."""
    names = set(names)
    if TOOL_MARKER in names:
        return True
    return any(all(n in names for n in signs) and (folder / signs[1]).is_dir()
               for signs in (_OUT_SIGNS, _DEST_SIGNS))


def check_out_folder(out: str | Path) -> Path:
    """``out`` if it is the output folder of a scan, else UsageError (exit 2)."""
    out = Path(out)
    if not out.is_dir():
        raise UsageError(f"{out} is not an output folder of a scan (no such folder)")
    if not any((out / n).exists() for n in (TOOL_MARKER, RUNS_FILE, SCORES_DIR, CORPUS_FILE)):
        raise UsageError(f"{out} is not an output folder of a scan (run `cornermine scan ... "
                         f"--out {out}` first)")
    return out


def sweep_temporaries(out: Path) -> int:
    """Delete ``.*.tmp-*`` files left by killed writers; call only under the lock."""
    out = Path(out)
    n = 0
    dirs = [out, scores_dir(out)]
    pdir = scores_dir(out) / PARTS_DIR
    if pdir.is_dir():
        dirs += [d for d in pdir.iterdir() if d.is_dir()]
    for d in dirs:
        if not d.is_dir():
            continue
        for p in d.glob(".*.tmp-*"):
            p.unlink(missing_ok=True)
            n += 1
    if n:
        log.info("removed %d temporary file(s) left by an interrupted run", n)
    return n
