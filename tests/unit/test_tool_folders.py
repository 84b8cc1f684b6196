"""Every kind of folder cornermine writes (OUT, the DEST of export, report and segment, the
plots of evaluate) is never mined by a scan, also without its marker (a copy, an older
version): each is recognised by its layout. The same pictures and clips in a folder of the
user's are mined, so each check would fail if the layout were not recognised."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cornermine.relevance.preview import write_png
from cornermine.store.layout import (
    ROC_PLOT,
    TOOL_KINDS,
    TOOL_MARKER,
    is_tool_folder,
    mark_tool_folder,
    segment_frame_paths,
    timeline_plot_name,
)
from cornermine.video.discover import discover_archive

FRAMES = 12  # "ten or more frames": an image sequence by any measure


def _picture(path: Path, labels: bool = False) -> Path:
    """A real PNG, as cornermine writes it: RGB overlay, or a uint8 class map."""
    rng = np.random.default_rng(len(path.name))
    shape = (16, 32) if labels else (16, 32, 3)
    write_png(path, rng.integers(0, 19 if labels else 255, shape, dtype=np.uint8))
    return path


def _clip(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x00" * 64)  # discovery goes by name; a video file of the user's would do
    return path


def write_out(folder: Path) -> None:
    """An OUT: its runs log and score tables (a picture beside them, as a user might leave)."""
    (folder / "scores").mkdir(parents=True)
    (folder / "runs.jsonl").write_text(json.dumps({"event": "start"}) + "\n")
    (folder / "scores" / ("0" * 16 + ".parquet")).write_bytes(b"")
    for i in range(FRAMES):
        _picture(folder / f"frame_{i:04d}.png")


def write_export(folder: Path) -> None:
    """An export DEST: its manifest, clips and stills."""
    folder.mkdir(parents=True)
    (folder / "manifest.parquet").write_bytes(b"")
    for i in range(3):
        _clip(folder / "clips" / f"event_{i:03d}.mp4")
    (folder / "frames").mkdir()
    for i in range(FRAMES):
        _picture(folder / "frames" / f"event_000_{i:06d}.png")


def write_report(folder: Path) -> None:
    """A report DEST: the page and its thumbnails."""
    (folder / "thumbs").mkdir(parents=True)
    (folder / "index.html").write_text("<html></html>")
    for i in range(FRAMES):
        _picture(folder / "thumbs" / f"event_{i:03d}.png")


def write_segment(folder: Path) -> None:
    """A ``cornermine segment`` DEST: an overlay and a class map per frame, named as the
    command names them, for two sources."""
    folder.mkdir(parents=True)
    for stem in ("drive", "crossing"):
        for frame in range(0, 25 * FRAMES, 25):
            overlay, labels = segment_frame_paths(folder, stem, frame)
            _picture(overlay)
            _picture(labels, labels=True)


def write_plots(folder: Path) -> None:
    """The ``evaluate --plot`` folder: the ROC curve and one timeline per video."""
    folder.mkdir(parents=True)
    _picture(folder / ROC_PLOT)
    for n in range(FRAMES):
        _picture(folder / timeline_plot_name(n, f"{n:016x}"))


WRITERS = {"out": write_out, "export": write_export, "report": write_report,
           "segment": write_segment, "plots": write_plots}


def test_every_kind_of_tool_folder_has_a_layout_check():
    assert set(WRITERS) == set(TOOL_KINDS)


def _found_below(root: Path, folder: Path) -> list[Path]:
    found = discover_archive([root])
    return [r.path for r in found.refs if folder in (r.path, *r.path.parents)]


@pytest.mark.parametrize("kind", sorted(WRITERS))
@pytest.mark.parametrize("marked", [True, False], ids=["marked", "marker gone"])
def test_a_folder_cornermine_wrote_is_never_mined(tmp_path, kind, marked):
    root = tmp_path / "archive"
    _clip(root / "drive.mp4")
    folder = root / kind
    WRITERS[kind](folder)
    if marked:
        mark_tool_folder(folder, kind)
    assert (folder / TOOL_MARKER).exists() == marked
    found = discover_archive([root])
    assert [r.path for r in found.refs] == [root / "drive.mp4"]
    assert folder in found.tool_folders


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_the_same_media_in_a_folder_of_the_users_are_mined(tmp_path, kind):
    """The control: the pictures and clips of each layout, without the files that make it
    cornermine's (or with one picture of the user's among a segment DEST's), are videos."""
    root = tmp_path / "archive"
    folder = root / kind
    WRITERS[kind](folder)
    if kind == "segment":
        _picture(folder / "holiday.png")  # a picture cornermine did not write
    elif kind == "plots":
        (folder / ROC_PLOT).unlink()
    else:
        for sign in ("runs.jsonl", "manifest.parquet", "index.html"):
            (folder / sign).unlink(missing_ok=True)
    assert not is_tool_folder(folder, [p.name for p in folder.iterdir()])
    assert _found_below(root, folder)


def test_a_segment_dest_needs_both_pictures_of_a_frame(tmp_path):
    """Overlays alone (a user's frames that happen to end in _f000000) are not a segment DEST."""
    folder = tmp_path / "seg"
    folder.mkdir()
    for frame in range(FRAMES):
        _picture(segment_frame_paths(folder, "cam", frame)[0])
    assert not is_tool_folder(folder, [p.name for p in folder.iterdir()])
    shutil.copy(folder / segment_frame_paths(folder, "cam", 0)[0].name,
                segment_frame_paths(folder, "cam", 0)[1])
    assert is_tool_folder(folder, [p.name for p in folder.iterdir()])
