"""What every labelling-tool view needs from a manifest row: clip-relative frames, the box,
and the detector's tracks in the clip (the pre-labels)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from cornermine.corpus.read import frame_objects
from cornermine.store.files import atomic_file
from cornermine.store.names import display_name
from cornermine.store.tables import DETECTOR_LABELS, FrameObject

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


@dataclass(frozen=True)
class TrackBox:
    """One frame of a detector track in its clip: ``frame`` the 0-based clip frame, the box
    (x0, y0, x1, y1) as fractions of the frame's width and height, the detector's
    ``confidence`` (None where the tracker carried the box), ``score`` and ``event`` as
    stored (docs/schema.md)."""

    frame: int
    x0: float
    y0: float
    x1: float
    y1: float
    confidence: float | None
    score: float
    event: str


@dataclass(frozen=True)
class ClipTrack:
    """A detector track within one clip. ``runs``: its boxes, frame after frame, split where
    the track is missing from a scored frame; ``leaves[i]`` is the clip frame at which run i
    ends (the first scored frame without the track, else the frame after its last box), or
    None where the run lasts to the clip's last frame. ``label``: its most frequent class."""

    track: int
    label: str
    runs: tuple[tuple[TrackBox, ...], ...]
    leaves: tuple[int | None, ...]

    @property
    def boxes(self) -> tuple[TrackBox, ...]:
        return tuple(b for run in self.runs for b in run)


def clip_tracks(objects: dict[int, list[FrameObject]], clip_start: int, n_frames: int) -> list[ClipTrack]:
    """The detector tracks of one clip, by track id, from the objects of its source frames.

    objects: source frame -> that frame's stored objects, one key per *scored* frame
    (an empty list where it holds none; flow-cue objects are ignored). clip_start: the
    clip's first source frame; n_frames: its length. A track seen on two consecutive scored
    frames continues between them (a scan with ``--fps`` scores only some frames)."""
    scored = sorted(f - clip_start for f in objects if 0 <= f - clip_start < n_frames)
    seen: dict[int, list[tuple[int, FrameObject]]] = {}
    for f in scored:
        for o in objects[f + clip_start]:
            if o.track is not None:
                seen.setdefault(int(o.track), []).append((f, o))
    position = {f: i for i, f in enumerate(scored)}
    tracks = []
    for track, found in sorted(seen.items()):
        runs: list[list[TrackBox]] = []
        for f, o in found:
            box = TrackBox(f, float(o.x0), float(o.y0), float(o.x1), float(o.y1),
                           None if o.confidence is None else float(o.confidence), float(o.score), o.event)
            if runs and position[f] == position[runs[-1][-1].frame] + 1:
                runs[-1].append(box)
            else:
                runs.append([box])
        leaves = []
        for run in runs:
            after = position[run[-1].frame] + 1
            leave = scored[after] if after < len(scored) else run[-1].frame + 1
            leaves.append(leave if leave < n_frames else None)
        label = Counter(o.label or "object" for _, o in found).most_common(1)[0][0]
        tracks.append(ClipTrack(track, label, tuple(map(tuple, runs)), tuple(leaves)))
    return tracks


def read_clip_tracks(rows: list[dict], meta: dict) -> dict[str, list[ClipTrack]]:
    """Manifest row name -> the detector tracks of its clip, read from the scan output the
    manifest was exported from (``meta["out"]``); empty where the tables hold none."""
    out = meta.get("out")
    if not out or not rows:
        return {}
    ranges: dict[str, list[tuple[int, int]]] = {}
    for r in rows:
        ranges.setdefault(r["video_id"], []).append((int(r["clip_start_frame"]), int(r["clip_end_frame"])))
    objects = frame_objects(out, ranges, with_empty=True)
    by_video: dict[str, dict[int, list[FrameObject]]] = {}
    for (vid, f), entries in objects.items():
        by_video.setdefault(vid, {})[f] = entries
    return {r["name"]: clip_tracks(by_video.get(r["video_id"], {}), int(r["clip_start_frame"]),
                                   int(r["clip_frames"])) for r in rows}


def track_labels(tracks: dict[str, list[ClipTrack]]) -> list[str]:
    """The detector's classes, then any other class the tracks carry (sorted), for the label
    lists of the views."""
    found = {t.label for ts in tracks.values() for t in ts}
    return [*DETECTOR_LABELS, *sorted(found - set(DETECTOR_LABELS))]
