"""What a corpus build knows of OUT's per-video tables before it reads a frame: their
checked facts (:class:`~cornermine.corpus.meta.TableMeta`), their extremes, and the
records that let the next build skip a table that has not changed.

Committed tables are immutable (a rescan replaces the file), so a table whose size and
mtime match the last corpus' record is not read again: adding one video to 10,000 reads
one footer, not 10,000.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from cornermine.config import NON_SCORING_FIELDS
from cornermine.corpus.extremes import Extremes, table_extremes
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.modes import PAPER_SOURCE
from cornermine.corpus.read import current_meta
from cornermine.corpus.registry import MODES
from cornermine.corpus.table_meta import TableMeta, TableRecord
from cornermine.errors import LegacyLayoutError, StoreError
from cornermine.store.tables import check_video_table, read_meta, video_tables
from cornermine.video.identity import content_id


def config_diff(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The scoring settings in which two stored configurations (as stored: JSON) differ."""
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k not in NON_SCORING_FIELDS)


def check_compatible(metas: list[TableMeta], paths: list[Path]) -> str | None:
    """The one config hash shared by all tables; StoreError if they differ."""
    hashes = {m.config_hash for m in metas}
    if len(hashes) > 1:
        first = metas[0]
        odd = next(i for i, m in enumerate(metas) if m.config_hash != first.config_hash)
        diff = config_diff(read_meta(paths[0]).get("config") or {}, read_meta(paths[odd]).get("config") or {})
        raise StoreError(
            f"cannot normalise tables made with different configurations together: "
            f"{paths[0].name} and {paths[odd].name} differ in {', '.join(diff) or 'config'}; "
            "rescan them with one configuration or use separate --out folders"
        )
    return hashes.pop() if hashes else None


def _stat(p: Path) -> list[int]:
    st = p.stat()
    return [st.st_size, st.st_mtime_ns]


def table_meta(p: Path, stat: list[int], *cached: TableRecord | None) -> TableMeta:
    """The facts of one table whose [size, mtime_ns] is ``stat``: from a record (the last
    corpus', or an inventory of this run) whose stats still match (committed tables are
    immutable), else read and checked (:func:`cornermine.store.tables.check_video_table`)."""
    for c in cached:
        if c and c.stat == stat and c.meta is not None and c.meta.fingerprint:
            return c.meta
    return TableMeta.from_dict(check_video_table(p), p)


def check_identity(out: Path, metas: list[TableMeta], tables: list[Path]) -> None:
    """LegacyLayoutError when a table is named by a path-based id (OUT folders
    from cornermine 0.1), which ``cornermine migrate`` converts."""
    legacy = [p for p, m in zip(tables, metas)
              if p.stem != m.video_id or m.video_id != content_id(m.kind, m.fingerprint)]
    if legacy:
        raise LegacyLayoutError(
            f"{out} holds {len(legacy)} table(s) from cornermine 0.1, which identified videos by "
            f"path (e.g. {legacy[0].name}); run `cornermine migrate {out}` once: it renames "
            "them by content, keeps every row and runs no model")


def _cache(current: CorpusMeta | None) -> dict[str, TableRecord]:
    return {c.table: c for c in (current.table_cache if current else []) if c.table}


def inventory(out: Path, records: dict[str, TableRecord] | None = None) -> dict[str, TableMeta]:
    """video_id -> checked facts (:class:`TableMeta`: path, rel_path, kind, source,
    config_hash, fingerprint) of every table in ``OUT/scores`` (the scan's planner reads them).

    Reads only the footers of tables added or rewritten since the last corpus
    build. StoreError names a foreign or malformed file; LegacyLayoutError
    asks for ``cornermine migrate``. ``records``, if a dict, receives a record
    per table (name -> stat and facts) that :func:`cornermine.corpus.build.build_corpus`
    can reuse.
    """
    out = Path(out)
    tables = video_tables(out)
    cache = _cache(current_meta(out))
    metas = []
    for p in tables:
        stat = _stat(p)
        meta = table_meta(p, stat, cache.get(p.name))
        metas.append(meta)
        if records is not None:
            records[p.name] = TableRecord(table=None, stat=stat, meta=meta)
    check_identity(out, metas, tables)
    return {m.video_id: m for m in metas}


def cached_kind(current: CorpusMeta | None) -> str:
    """What the last corpus' per-table extremes are: ``""`` (raw), ``robust`` or
    ``robust-causal`` (per-video standardised). Grouped builds cache raw ones."""
    if current is None:
        return ""
    if current.extremes_kind is not None:
        return current.extremes_kind
    mode = current.normalize  # a corpus from before --group-by
    return mode if MODES[mode].robust else ""


def table_facts(tables: list[Path], current: CorpusMeta | None, smooth: float, robust: str = "",
                known: dict[str, TableRecord] | None = None, source: str = PAPER_SOURCE
                ) -> tuple[list[TableMeta], list[Extremes], list[TableRecord]]:
    """(facts, extremes, cache records) of every video table.

    robust: ``""`` for raw extremes, else the robust mode whose per-video standardised
    extremes to compute. A table whose record in ``current`` still matches (same size
    and mtime, same smoothing, kind and source) is not read again.
    """
    cache = _cache(current)
    # Cached extremes hold for the same smoothing and the same kind (raw, robust, causal).
    same_kind = (current is not None and current.smooth == smooth and cached_kind(current) == robust
                 and current.settings.eps_source == source)
    width = len(dataclasses.fields(Extremes))
    metas, per, records = [], [], []
    for p in tables:
        stat = _stat(p)
        c = cache.get(p.name)
        meta = table_meta(p, stat, c, (known or {}).get(p.name))
        if c and same_kind and c.stat == stat and c.extremes is not None and len(c.extremes) == width:
            ext = Extremes.from_list(c.extremes)
        else:
            ext = table_extremes(p, smooth, robust, source)
        metas.append(meta)
        per.append(ext)
        records.append(TableRecord(table=p.name, stat=stat, meta=meta, extremes=list(dataclasses.astuple(ext))))
    return metas, per, records
