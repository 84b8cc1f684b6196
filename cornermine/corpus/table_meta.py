"""The facts of one per-video table (the footer of ``OUT/scores/<id>.parquet``) that a corpus
build and a scan's planner read, typed, and the build's cache record of a table.

:meth:`TableMeta.from_dict` and :meth:`TableMeta.to_dict` are the storage edge; a value of the
wrong type is a :class:`~cornermine.errors.MetadataError` naming the file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornermine.corpus.fields import MetadataFields


@dataclass
class SourceFacts:
    """What a video is, as probed: frames per second, frame count and size in pixels."""

    fps: float = 0.0
    frame_count: int = 0
    width: int = 0
    height: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str | Path, prefix: str = "source.") -> SourceFacts:
        f = MetadataFields(d if d is not None else {}, where, prefix)
        return cls(fps=f.number("fps", 0.0), frame_count=int(f.count("frame_count", 0) or 0),
                   width=f.count("width", 0), height=f.count("height", 0), extra=f.rest())

    def to_dict(self) -> dict[str, Any]:
        return {"fps": self.fps, "frame_count": self.frame_count, "height": self.height,
                "width": self.width, **self.extra}


@dataclass
class TableMeta:
    """The facts of one per-video table (``scores/<id>.parquet``) a corpus build needs:
    its video's id, path, rel_path (below the scan root), kind (file or images), source
    facts, the config hash it was scored with and the video's fingerprint."""

    video_id: str
    path: str
    rel_path: str
    kind: str
    source: SourceFacts
    config_hash: str | None
    fingerprint: dict[str, Any]

    KEYS = ("video_id", "path", "rel_path", "kind", "source", "config_hash", "fingerprint")

    @classmethod
    def from_dict(cls, d: Any, where: str | Path, prefix: str = "") -> TableMeta:
        f = MetadataFields(d, where, prefix)
        return cls(video_id=f.text("video_id", ""), path=f.text("path", ""), rel_path=f.text("rel_path", ""),
                   kind=f.text("kind", "file"),
                   source=SourceFacts.from_dict(f.obj("source"), where, f"{prefix}source."),
                   config_hash=f.text("config_hash"), fingerprint=f.obj("fingerprint") or {})

    def to_dict(self) -> dict[str, Any]:
        return {"config_hash": self.config_hash, "fingerprint": self.fingerprint, "kind": self.kind,
                "path": self.path, "rel_path": self.rel_path, "source": self.source.to_dict(),
                "video_id": self.video_id}


@dataclass
class TableRecord:
    """What the last build knew of one table, so that an unchanged one is not read again:
    its file name, [size, mtime_ns], its facts and (from a build) its Extremes as a list."""

    table: str | None
    stat: list[int]
    meta: TableMeta | None
    extremes: list[float] | None = None

    @classmethod
    def from_dict(cls, d: Any, where: str | Path) -> TableRecord:
        f = MetadataFields(d, where, "table_cache[].")
        meta = f.obj("meta")
        return cls(table=f.text("table"), stat=list(f.items("stat")),
                   meta=None if meta is None else TableMeta.from_dict(meta, where, "table_cache[].meta."),
                   extremes=f.get("extremes", list, None, "a list"))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"stat": self.stat, "meta": self.meta.to_dict() if self.meta else None}
        if self.table is not None:
            d["table"] = self.table
        if self.extremes is not None:
            d["extremes"] = self.extremes
        return d
