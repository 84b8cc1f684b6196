"""The corpus metadata (the footer of the side table ``OUT/corpus.parquet/_corpus.parquet``,
or of the single ``corpus.parquet`` file of cornermine <= 0.2) and its parts, typed (a
video table's own facts are :mod:`cornermine.corpus.table_meta`'s).

:meth:`CorpusMeta.from_dict` and :meth:`CorpusMeta.to_dict` are the storage edge: the
footer's JSON is read into these dataclasses once, and every reader gets attributes.

Versions. ``meta_version`` counts the layout of this metadata; a file without it was
written before the metadata had a version (version 1) and reads with these defaults
for keys that older versions did not write:

* ``normalize``: ``corpus`` (:data:`~cornermine.corpus.registry.LEGACY_NORMALIZE`;
  every version wrote the key, and the first knew only corpus-wide min-max);
* ``eps_source``: ``eps_prime`` (the paper's eps', the only source before there was a choice);
* ``smooth``: None (before ``eps_smooth``; the corpus has no such column, read as 0 s;
  a rebuild that names none takes the scan's or the new-corpus default);
* ``clip``: None (no quantile mode); ``group_by``: ``video`` (before ``--group-by``);
* ``eps_source_asked``, ``extremes_kind``, ``inputs_digest``, ``cornermine_version``: None
  (the next build computes them again; nothing cached is trusted).

Keys that a newer version added and this one does not know are kept in ``extra`` and
written back. A value of the wrong type is a :class:`~cornermine.errors.MetadataError`
naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornermine.config import ScanConfig
from cornermine.corpus.fields import MetadataFields, drop_none
from cornermine.corpus.groups import DEFAULT_GROUP_BY, parse_group_by
from cornermine.corpus.modes import PAPER_SOURCE, normalize_name, not_the_papers
from cornermine.corpus.registry import DEFAULT_NORMALIZE, LEGACY_NORMALIZE, MODES, NORMALIZE_MODES
from cornermine.corpus.table_meta import SourceFacts, TableMeta, TableRecord
from cornermine.errors import UsageError
from cornermine.store.runs import SETTINGS_KEYS

META_VERSION = 2  # 1: files written before the metadata carried a version



def _warn_dict_access() -> None:
    warnings.warn("the corpus metadata is a CorpusMeta: read its attributes (meta.n_videos), or "
                  "meta.to_dict() for the stored JSON; reading it as a dict will stop working",
                  DeprecationWarning, stacklevel=3)


@dataclass
class Stats:
    """The statistics one video (or group, or the corpus) was normalised with; each None
    where its mode does not use it. Extremes of eps' (raw, or standardised under the
    robust modes; eps' units) and of the patch eps'; those of the smoothed eps' when the
    corpus smooths; the percentiles (``*_q``) the quantile modes map to 1; the median and
    robust sigma of the robust mode."""

    eps_prime_min: float | None = None
    eps_prime_max: float | None = None
    patch_eps_prime_min: float | None = None
    patch_eps_prime_max: float | None = None
    eps_smooth_min: float | None = None
    eps_smooth_max: float | None = None
    eps_prime_q: float | None = None
    patch_eps_prime_q: float | None = None
    eps_smooth_q: float | None = None
    eps_prime_median: float | None = None
    eps_prime_sigma: float | None = None

    @staticmethod
    def read(f: MetadataFields) -> dict[str, float | None]:
        return {s.name: f.number(s.name) for s in dataclasses.fields(Stats)}

    def stats_dict(self) -> dict[str, float]:
        """The statistics that are set, as stored."""
        return {s.name: getattr(self, s.name) for s in dataclasses.fields(Stats)
                if getattr(self, s.name) is not None}

    def add_stats(self, *parts: Stats) -> None:
        """Set the statistics that are set in ``parts`` (a later one wins)."""
        for part in parts:
            for name, value in part.stats_dict().items():
                setattr(self, name, value)


@dataclass
class VideoRecord(Stats):
    """One video of the corpus, in corpus order: its id, where it was found, what it is,
    its group (grouped corpora) and the statistics it was normalised with."""

    video_id: str = ""
    path: str = ""
    rel_path: str = ""
    kind: str = "file"
    source: SourceFacts = field(default_factory=SourceFacts)
    group: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str | Path, prefix: str = "videos[].") -> VideoRecord:
        f = MetadataFields(d, where, prefix)
        return cls(video_id=f.text("video_id", ""), path=f.text("path", ""),
                   rel_path=f.text("rel_path", ""), kind=f.text("kind", "file"),
                   source=SourceFacts.from_dict(f.obj("source"), where, f"{prefix}source."),
                   group=f.text("group"), **Stats.read(f), extra=f.rest())

    @classmethod
    def of_table(cls, table: TableMeta) -> VideoRecord:
        """The corpus' record of one table's video (no statistics yet)."""
        return cls(video_id=table.video_id, path=table.path, rel_path=table.rel_path, kind=table.kind,
                   source=dataclasses.replace(table.source, extra=dict(table.source.extra)))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"video_id": self.video_id, "path": self.path, "rel_path": self.rel_path,
                             "kind": self.kind, "source": self.source.to_dict()}
        if self.group is not None:
            d["group"] = self.group
        return {**d, **self.stats_dict(), **self.extra}


@dataclass
class GroupRecord(Stats):
    """One group of a grouped corpus: its label, its size and its statistics."""

    group: str = ""
    n_videos: int = 0
    n_frames: int = 0
    n_scored_frames: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str | Path) -> GroupRecord:
        f = MetadataFields(d, where, "groups[].")
        return cls(group=f.text("group", ""), n_videos=f.count("n_videos"), n_frames=f.count("n_frames"),
                   n_scored_frames=f.count("n_scored_frames"), **Stats.read(f), extra=f.rest())

    def to_dict(self) -> dict[str, Any]:
        return {"group": self.group, "n_videos": self.n_videos, "n_frames": self.n_frames,
                "n_scored_frames": self.n_scored_frames, **self.stats_dict(), **self.extra}


@dataclass(frozen=True)
class CorpusSettings:
    """How a corpus was normalised: what its metadata's keys mean, with the defaults of
    the module docstring for a corpus that lacks them. normalize: a mode of
    :mod:`cornermine.corpus.registry`; eps_source: the stored column eps normalises;
    smooth: seconds of eps_smooth (0: none); clip: the percentile of the quantile modes
    or None; group_by: the grouping spec; n_groups: groups of a grouped corpus, else None.
    """

    normalize: str = LEGACY_NORMALIZE
    eps_source: str = PAPER_SOURCE
    smooth: float = 0.0
    clip: float | None = None
    group_by: str = DEFAULT_GROUP_BY
    n_groups: int | None = None

    @property
    def name(self) -> str:
        """The mode as reports name it (:func:`cornermine.corpus.modes.normalize_name`)."""
        return normalize_name(self.normalize, self.clip, self.group_by)

    def not_the_papers(self, smoothed: bool = True) -> list[str]:
        """How this corpus' ranking differs from the paper's
        (:func:`cornermine.corpus.modes.not_the_papers`); the smoothing counts where
        ``smoothed`` (the ``eps_smooth`` ranking, not ``eps``)."""
        return not_the_papers(self.eps_source, self.normalize, self.smooth if smoothed else 0.0,
                              self.clip, self.group_by)


@dataclass
class RebuildSettings:
    """The settings a corpus build keeps when the call names none: those of the corpus
    there (or, for a damaged one, of the runs log's last ``corpus_settings`` line). Each
    None where it was not recorded: all None for a new corpus, which gets the defaults."""

    normalize: str | None = None
    clip: float | None = None
    smooth: float | None = None
    eps_source_asked: str | None = None
    group_by: str | None = None

    KEYS = SETTINGS_KEYS  # the runs log's corpus_settings line

    @classmethod
    def from_dict(cls, d: Any, where: str | Path) -> RebuildSettings:
        f = MetadataFields(d, where, fix="")  # a recorded line without a mode: see the module docstring
        return cls(normalize=f.choice("normalize", NORMALIZE_MODES, LEGACY_NORMALIZE), clip=f.number("clip"),
                   smooth=f.number("smooth"),
                   eps_source_asked=f.text("eps_source_asked"), group_by=f.text("group_by"))

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.KEYS}

    @property
    def mode(self) -> str:
        """The mode a rebuild keeps: the recorded one, else (a new corpus) the default."""
        return self.normalize or DEFAULT_NORMALIZE


_OPTIONAL_KEYS = ("cornermine_version", "smooth", "eps_source_asked", "inputs_digest", "extremes_kind",
                  "groups", "group_cache", "eps_smooth_min", "eps_smooth_max", "eps_prime_q",
                  "patch_eps_prime_q", "eps_smooth_q")


@dataclass
class CorpusMeta(Stats):
    """The metadata of ``OUT/corpus.parquet`` (see the module docstring for versions).

    normalize, clip, smooth (seconds; None: not recorded), eps_source (the column used),
    eps_source_asked (the column asked for), group_by: the settings (:attr:`settings`);
    config_hash and config: the scan configuration of every table (``config`` as stored:
    JSON, lists for tuples; :meth:`scan_config`); patch_grid: (rows, cols) of patches;
    the :class:`Stats` of the whole corpus; n_videos, n_frames, n_scored_frames: counts;
    inputs_digest: the tables and settings the corpus was built from; videos: one
    :class:`VideoRecord` each in corpus order; groups: one :class:`GroupRecord` per group
    of a grouped corpus, else None; group_cache and table_cache: what the next build
    reuses; extremes_kind: what the cached per-table extremes are (``""`` raw, or a
    robust mode's name); extra: keys this version does not know, kept.
    """

    meta_version: int = META_VERSION
    cornermine_version: str | None = None
    normalize: str = LEGACY_NORMALIZE
    clip: float | None = None
    smooth: float | None = None
    eps_source: str = PAPER_SOURCE
    eps_source_asked: str | None = None
    group_by: str = DEFAULT_GROUP_BY
    config_hash: str | None = None
    config: dict[str, Any] | None = None
    patch_grid: tuple[int, int] | None = None
    n_videos: int = 0
    n_frames: int = 0
    n_scored_frames: int = 0
    inputs_digest: str | None = None
    videos: list[VideoRecord] = field(default_factory=list)
    groups: list[GroupRecord] | None = None
    group_cache: list[dict[str, Any]] | None = None
    table_cache: list[TableRecord] = field(default_factory=list)
    extremes_kind: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any, where: str | Path) -> CorpusMeta:
        """Read the footer's JSON object of ``where`` (the file, for errors)."""
        at = str(where)
        f = MetadataFields(d, at)
        group_by = f.text("group_by", DEFAULT_GROUP_BY)
        try:
            parse_group_by(group_by)
        except UsageError as exc:
            raise f.bad("group_by", group_by, f"a --group-by spec ({exc})") from None
        grid = f.get("patch_grid", list, None, "a list [rows, cols]")
        if grid is not None and (len(grid) != 2 or not all(isinstance(x, int) for x in grid)):
            raise f.bad("patch_grid", grid, "a list [rows, cols]")
        groups = f.get("groups", list, None, "a list")
        group_cache = f.get("group_cache", list, None, "a list")
        return cls(
            meta_version=f.count("meta_version", 1), cornermine_version=f.text("cornermine_version"),
            normalize=f.choice("normalize", NORMALIZE_MODES, LEGACY_NORMALIZE), clip=f.number("clip"),
            smooth=f.number("smooth"), eps_source=f.text("eps_source", PAPER_SOURCE) or PAPER_SOURCE,
            eps_source_asked=f.text("eps_source_asked"), group_by=group_by or DEFAULT_GROUP_BY,
            config_hash=f.text("config_hash"), config=f.obj("config"),
            patch_grid=None if grid is None else (grid[0], grid[1]),
            n_videos=f.count("n_videos"), n_frames=f.count("n_frames"),
            n_scored_frames=f.count("n_scored_frames"), inputs_digest=f.text("inputs_digest"),
            videos=[VideoRecord.from_dict(v, at) for v in f.items("videos")],
            groups=None if groups is None else [GroupRecord.from_dict(g, at) for g in groups],
            group_cache=group_cache,
            table_cache=[TableRecord.from_dict(c, at) for c in f.items("table_cache")],
            extremes_kind=f.text("extremes_kind"), **Stats.read(f), extra=f.rest())

    def to_dict(self) -> dict[str, Any]:
        """The footer's JSON object (keys that are None and only written when known left out)."""
        d: dict[str, Any] = {
            "meta_version": self.meta_version, "cornermine_version": self.cornermine_version,
            "normalize": self.normalize, "clip": self.clip, "smooth": self.smooth,
            "eps_source": self.eps_source, "eps_source_asked": self.eps_source_asked,
            "group_by": self.group_by, "config_hash": self.config_hash, "config": self.config,
            "patch_grid": list(self.patch_grid) if self.patch_grid is not None else None,
            **self.stats_dict(),
            "n_videos": self.n_videos, "n_frames": self.n_frames, "n_scored_frames": self.n_scored_frames,
            "inputs_digest": self.inputs_digest, "videos": [v.to_dict() for v in self.videos],
            "groups": None if self.groups is None else [g.to_dict() for g in self.groups],
            "group_cache": self.group_cache, "table_cache": [c.to_dict() for c in self.table_cache],
            "extremes_kind": self.extremes_kind,
        }
        return {**drop_none(d, _OPTIONAL_KEYS), **self.extra}

    @property
    def settings(self) -> CorpusSettings:
        """How this corpus was normalised, with the defaults for an older file."""
        return CorpusSettings(normalize=self.normalize, eps_source=self.eps_source,
                              smooth=float(self.smooth or 0.0), clip=self.clip, group_by=self.group_by,
                              n_groups=None if self.groups is None else len(self.groups))

    def rebuild_settings(self) -> RebuildSettings:
        """The settings a rebuild of this corpus keeps (None where not recorded)."""
        return RebuildSettings(normalize=self.normalize, clip=self.clip, smooth=self.smooth,
                               eps_source_asked=self.eps_source_asked, group_by=self.group_by)

    def scan_config(self) -> ScanConfig:
        """The scan configuration of the corpus' tables (the default one where none is stored)."""
        return ScanConfig.from_dict(self.config or {})

    # Until callers of api.normalize and ScanSummary.corpus move to attributes: the dict they got.
    def __getitem__(self, key: str) -> Any:
        _warn_dict_access()
        return self.to_dict()[key]

    def get(self, key: str, default: Any = None) -> Any:
        _warn_dict_access()
        return self.to_dict().get(key, default)

    def __contains__(self, key: str) -> bool:
        _warn_dict_access()
        return key in self.to_dict()


def range_label(meta: CorpusMeta) -> str:
    """What the corpus' ``eps_prime_min``/``eps_prime_max`` are the range of, in words:
    the stored column eps normalises (``eps_source``), raw under the min-max and quantile
    modes, and standardised per video (or group) by median/MAD under the robust modes, where
    it is no longer in eps' units and can be negative."""
    st = meta.settings
    mode = MODES[st.normalize]
    if mode.robust:
        per = "group" if st.group_by != DEFAULT_GROUP_BY else "video"
        causal = " of the frames before" if mode.causal else ""
        return f"{st.eps_source} standardised by its {per}'s median/MAD{causal}"
    return st.eps_source


def range_text(meta: CorpusMeta) -> str:
    """``"<range_label> range [lo, hi]"`` of a corpus' metadata."""
    lo, hi = meta.eps_prime_min, meta.eps_prime_max
    num = lambda x: "nan" if x is None else f"{x:.4g}"  # noqa: E731
    return f"{range_label(meta)} range [{num(lo)}, {num(hi)}]"
