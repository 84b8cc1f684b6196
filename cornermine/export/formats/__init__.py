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
from typing import Callable

from cornermine.errors import UsageError
from cornermine.export.formats import cvat, fiftyone_view, labelstudio

Writer = Callable[[Path, list, dict], list]

# "manifest" is always written; it is listed so that `--format manifest` is valid.
FORMATS: dict[str, Writer | None] = {
    "manifest": None,
    "labelstudio": labelstudio.write,
    "cvat": cvat.write,
    "fiftyone": fiftyone_view.write,
}


def check_formats(names: tuple[str, ...]) -> tuple[str, ...]:
    """The formats in order without repeats; a UsageError names an unknown one."""
    bad = [n for n in names if n not in FORMATS]
    if bad:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {bad[0]!r}")
    if "fiftyone" in names:
        fiftyone_view.check_installed()
    return tuple(dict.fromkeys(names))


def write_formats(dest: Path, rows: list[dict], meta: dict, names: tuple[str, ...]) -> list[Path]:
    """Write every named view of the manifest rows into DEST; returns the files written."""
    written: list[Path] = []
    for name in check_formats(names):
        writer = FORMATS[name]
        if writer is not None:
            written += writer(Path(dest), rows, meta)
    return written


__all__ = ["FORMATS", "check_formats", "write_formats"]
