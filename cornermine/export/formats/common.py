"""What every labelling-tool view needs from a manifest row: clip-relative frames, the box."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cornermine.store.files import atomic_file
from cornermine.store.names import display_name

# The one label every view uses for a mined event.
LABEL = "corner case"


@dataclass(frozen=True)
class ClipEvent:
    """One manifest row in the coordinates of its clip.

    Frames are 0-based indices into ``DEST/clip_path`` (inclusive ends);
    ``box`` is (x0, y0, x1, y1) in source pixels, half-open, or None when the
    event has no peak patch; ``width``/``height`` are the clip's (= source) size.
    """

    name: str
    clip_path: str
    fps: float
    n_frames: int
    start: int
    peak: int
    end: int
    width: int
    height: int
    box: tuple[int, int, int, int] | None

    @classmethod
    def of(cls, r: dict) -> ClipEvent:
        off = int(r["clip_start_frame"])
        box = None if int(r["patch_row"]) < 0 else (
            int(r["box_x0"]), int(r["box_y0"]), int(r["box_x1"]), int(r["box_y1"]))
        n = int(r["clip_frames"])
        return cls(r["name"], r["clip_path"], float(r["fps"]), n,
                   int(r["start_frame"]) - off, int(r["peak_frame"]) - off,
                   min(int(r["end_frame"]) - off, n - 1),
                   int(r["source_width"]), int(r["source_height"]), box)


def score_fields(r: dict) -> dict:
    """The scores and source coordinates every view carries along with an event."""
    return {
        "rank": int(r["rank"]), "video_id": r["video_id"], "source_path": display_name(r["rel_path"]),
        "start_frame": int(r["start_frame"]), "peak_frame": int(r["peak_frame"]),
        "end_frame": int(r["end_frame"]), "peak_s": float(r["peak_s"]),
        "eps_peak": float(r["eps_peak"]), "eps_mean": float(r["eps_mean"]), "score": r["score"],
        "sample_weight": float(r["sample_weight"]),
    }


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
