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

Every folder cornermine writes carries the marker: OUT, the DEST of ``export``, ``report``
and ``segment``, and the ``--plot`` folder of ``evaluate``. Discovery never descends into a
folder that carries it, nor into one laid out as one of these (a folder of a version that wrote
no marker, a copy, a marker deleted): an OUT, an export or report DEST by a file and a folder
each holds, a segment DEST and a plots folder by the names of their pictures (named here, where
the layout check reads them). So a scan never mines its own output.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterable
from pathlib import Path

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


TOOL_KINDS = ("out", "export", "report", "segment", "plots")


def mark_tool_folder(folder: Path, kind: str) -> None:
    """Leave :data:`TOOL_MARKER` in a folder cornermine writes (``kind``: one of
    :data:`TOOL_KINDS`), so that a scan whose root contains it never reads cornermine's
    own output as videos."""
    marker = Path(folder) / TOOL_MARKER
    if not marker.exists():
        with atomic_file(marker) as tmp:
            tmp.write_text(json.dumps({"written_by": "cornermine", "kind": kind}) + "\n")


def tool_kind(folder: Path) -> str | None:
    """The kind a marked folder was written as (``out``, ``export``, ...), ``""`` for a
    marker that does not say, None without a marker."""
    marker = Path(folder) / TOOL_MARKER
    if not marker.is_file():
        return None
    try:
        return str(json.loads(marker.read_text()).get("kind") or "")
    except (OSError, ValueError, AttributeError):
        return ""


# A file that marks a folder cornermine wrote (an OUT, an export, report or segment DEST):
# discovery never descends into such a folder, so a scan never eats its own output.
TOOL_MARKER = ".cornermine"
# Folders from versions that wrote no marker, recognised by what they hold: a file and a folder.
_OUT_SIGNS = ("runs.jsonl", "scores")
_DEST_SIGNS = ("manifest.parquet", "clips")
_REPORT_SIGNS = ("index.html", "thumbs")


# The pictures of a segment DEST: an overlay and a class map per frame of each source.
SEGMENT_PICTURE = re.compile(r"(?P<frame>.+_f\d{6})(?P<labels>_labels)?\.png")
# The pictures of evaluate's --plot folder: the ROC curve and one timeline per video.
ROC_PLOT = "roc.png"
PLOT_PICTURE = re.compile(r"roc\.png|timeline_\d{2}_.+\.png")
_PICTURE_SUFFIXES = (".png", ".jpg", ".jpeg")


def segment_frame_paths(dest: Path, stem: str, frame: int) -> tuple[Path, Path]:
    """(overlay, class map) that ``cornermine segment`` writes for 0-based ``frame`` of the
    source named ``stem``: ``<stem>_f<frame:06d>.png`` and ``..._labels.png``."""
    base = f"{stem}_f{frame:06d}"
    return Path(dest) / f"{base}.png", Path(dest) / f"{base}_labels.png"


def timeline_plot_name(n: int, video_id: str) -> str:
    """The file name of ``evaluate --plot``'s ``n``-th timeline (0-based), of ``video_id``."""
    return f"timeline_{n:02d}_{video_id}.png"


def _pictures_laid_out(names: set[str]) -> bool:
    """Whether the pictures among ``names`` are all a segment DEST's (and some frame has
    both its overlay and its class map) or all a plots folder's (with its ROC curve)."""
    pictures = [n for n in names if n.lower().endswith(_PICTURE_SUFFIXES)]
    if not pictures:
        return False
    matches = [SEGMENT_PICTURE.fullmatch(n) for n in pictures]
    if all(matches):
        overlays = {m["frame"] for m in matches if m and not m["labels"]}
        if overlays & {m["frame"] for m in matches if m and m["labels"]}:
            return True
    return ROC_PLOT in names and all(PLOT_PICTURE.fullmatch(n) for n in pictures)


def is_tool_folder(folder: Path, names: Iterable[str]) -> bool:
    """Whether ``folder`` (whose entries are ``names``) is a folder cornermine wrote: marked
    so, or laid out as one of them (see the module docstring)."""
    names = set(names)
    if TOOL_MARKER in names:
        return True
    return any(all(n in names for n in signs) and (folder / signs[1]).is_dir()
               for signs in (_OUT_SIGNS, _DEST_SIGNS, _REPORT_SIGNS)) or _pictures_laid_out(names)


def is_out_folder(folder: Path) -> bool:
    """Whether ``folder`` is the OUT of a scan (marked so, or laid out as one)."""
    folder = Path(folder)
    kind = tool_kind(folder)
    if kind is not None:
        return kind == "out" or (kind == "" and (folder / SCORES_DIR).is_dir())
    return (folder / RUNS_FILE).is_file() and (folder / SCORES_DIR).is_dir()


def writable_folder(path: Path, option: str) -> Path:
    """``path``, created with its parents if needed: a one-line UsageError (exit 2) naming
    ``option`` when it exists and is not a folder, cannot be created, or cannot be written."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create {option} {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path} is not writable")
    return path


def prepare_dest(dest: str | Path, kind: str, option: str = "--dest") -> Path:
    """Create the DEST folder of ``export``, ``report`` or ``segment`` and mark it.

    A one-line UsageError (exit 2) when it cannot be: it exists and is not a folder,
    cannot be created (``/proc/x``, a read-only disk) or written, is the OUT of a scan,
    or lies inside an OUT's ``scores/``.
    """
    dest = Path(dest)
    refuse_out_inside(dest, option)
    writable_folder(dest, option)
    try:
        mark_tool_folder(dest, kind)  # a full disk passes as DiskFullError (exit 6)
    except OSError as exc:
        raise UsageError(f"{option} {dest} is not writable ({exc.strerror or exc})") from None
    return dest


def refuse_out_inside(dest: Path, option: str = "--dest") -> None:
    """UsageError when ``dest`` is the OUT of a scan or lies inside an OUT's ``scores/``
    (cornermine would mix its own tables with pictures)."""
    d = Path(dest).absolute()
    for folder in (d, *d.parents):
        if folder.is_dir() and is_out_folder(folder):
            if folder == d:
                raise UsageError(f"{option} {dest} is the output folder of a scan; use another "
                                 "folder (e.g. OUT/segment)")
            if (folder / SCORES_DIR) in (d, *d.parents):
                raise UsageError(f"{option} {dest} lies inside {folder / SCORES_DIR}, where only "
                                 "score tables belong")
            return


def check_writable(out: Path, command: str) -> None:
    """UsageError (exit 2) when ``command`` could not write OUT, before it starts."""
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"{out} is not writable; {command} rewrites files there")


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
