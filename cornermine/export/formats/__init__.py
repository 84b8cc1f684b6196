"""Labelling-tool views of an export's manifest (``cornermine export --format NAME``).

The manifest (``DEST/manifest.parquet``) stays the canonical output; each format
here is a pure view of its rows, written next to it into ``DEST/<format>/``.
Every media path a format writes is relative to DEST (or to the format's own
file inside DEST), so copying or moving DEST keeps the views valid.

A writer takes (dest, rows, meta) -- the manifest rows as dicts and the
manifest's footer metadata -- and returns the paths it wrote.
"""

from __future__ import annotations

from pathlib import Path

from cornermine.errors import UsageError
from cornermine.export.formats.registry import VIEWS
from cornermine.lazy import import_object


def check_formats(names: tuple[str, ...]) -> tuple[str, ...]:
    """The formats in order without repeats; a UsageError names an unknown one."""
    bad = [n for n in names if n not in VIEWS]
    if bad:
        raise UsageError(f"--format must be one of {', '.join(VIEWS)}, got {bad[0]!r}")
    for name in dict.fromkeys(names):
        check = VIEWS[name].check
        if check is not None:
            import_object(check)()
    return tuple(dict.fromkeys(names))


def write_formats(dest: Path, rows: list[dict], meta: dict, names: tuple[str, ...]) -> list[Path]:
    """Write every named view of the manifest rows into DEST; returns the files written."""
    written: list[Path] = []
    for name in check_formats(names):
        writer = VIEWS[name].write
        if writer is not None:
            written += import_object(writer)(Path(dest), rows, meta)
    return written


__all__ = ["check_formats", "write_formats"]
