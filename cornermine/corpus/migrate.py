"""``cornermine migrate``: convert an OUT folder of cornermine 0.1 to content identity.

cornermine 0.1 named a video ``sha256(<root name>/<path below root>)``, which
merged different files whose folders shared a name and split one file
reached through two roots. From 0.2 a video is its content
(:func:`video.content_id`). Migration renames every table by content; it
needs no model and keeps every row. Two 0.1 tables of the same content (one
file scanned through two roots) become one, and the command says so.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornermine.corpus.build import build_corpus
from cornermine.corpus.table_meta import TableMeta
from cornermine.store.layout import (
    INDEX_FILE,
    mark_tool_folder,
    sweep_temporaries,
    video_table_path,
)
from cornermine.store.lock import OutLock
from cornermine.store.tables import (
    check_video_table,
    drop_parts,
    rewrite_table,
    video_tables,
    videos_in_progress,
)
from cornermine.video.identity import content_id, file_fingerprint, same_content

log = logging.getLogger(__name__)


@dataclass
class MigrationSummary:
    """Tables ``renamed`` to content ids, ``merged`` (the same content twice:
    the second copy removed, paths listed), ``unchanged``, and in-progress
    videos whose partial work was dropped (they are scanned again)."""

    renamed: int = 0
    unchanged: int = 0
    merged: list[str] = field(default_factory=list)
    restarted: int = 0


def _current_fingerprint(meta: TableMeta) -> dict[str, Any]:
    """0.1 hashed frame mtimes into image-folder fingerprints; take the
    content-only one from the folder while it exists."""
    folder = Path(meta.path)
    if meta.kind == "images" and folder.is_dir():
        try:
            return file_fingerprint(folder)
        except OSError:
            pass
    return meta.fingerprint


def migrate(out: str | Path, *, wait: float = 0.0) -> MigrationSummary:
    """Rename every table of ``out`` to its content id and rebuild the corpus.

    Holds the lock on ``out``. Safe to repeat: an OUT already migrated is left
    as it is, index and corpus included. Otherwise ``index.parquet`` (a cache keyed by the old ids) is dropped and
    rebuilt by the next scan.
    """
    from cornermine.store.layout import check_out_folder, check_writable

    out = check_out_folder(out)
    check_writable(out, "migrate")
    summary = MigrationSummary()
    with OutLock(out, wait, command="cornermine migrate"):
        mark_tool_folder(out, "out")
        sweep_temporaries(out)
        for table in video_tables(out):
            meta = TableMeta.from_dict(check_video_table(table), table)
            fp = _current_fingerprint(meta)
            vid = content_id(meta.kind, fp)
            if table.stem == vid == meta.video_id and same_content(fp, meta.fingerprint):
                summary.unchanged += 1
                continue
            target = video_table_path(out, vid)
            if target.exists() and target != table:
                log.warning("%s and another table hold the same video (%s); keeping one",
                            table.name, meta.path)
                summary.merged.append(meta.path)
            else:
                rewrite_table(table, target, video_id=vid, fingerprint=fp)
                summary.renamed += 1
            if target != table:
                table.unlink()
        for vid in videos_in_progress(out):
            drop_parts(out, vid)
            summary.restarted += 1
        if summary.renamed or summary.merged or summary.restarted:
            # the index and the corpus name the old ids; an OUT already current keeps both
            (out / INDEX_FILE).unlink(missing_ok=True)
            build_corpus(out, force=True)
    return summary
