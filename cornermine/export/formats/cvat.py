"""CVAT view: ``DEST/cvat/<name>.xml`` in "CVAT for video 1.1" format, one per clip,
the label definition ``labels.json`` and the bulk-creation script ``create_tasks.sh``.

A CVAT video task holds exactly one video, so each clip gets its own annotation
file. The event is one ``interpolation`` track of the peak-patch box, keyframed
at the event's first frame, peak and last frame and set ``outside`` right after
it; its scores ride along as attributes. Each detector track in the clip (the
scan's ``objects`` with a track id) is one more ``track``, labelled with its
class: a keyframe box on every frame it was seen, and an ``outside`` keyframe
on the first frame it is missing (then keyframes again where it comes back),
with its stored track id, the detector's confidence (empty where the tracker
carried the box), its score and its state as attributes. Frames are 0-based
clip frames, boxes in source pixels. An event without a peak patch gets a
whole-frame box.

CVAT keeps a track's attributes on an annotation upload only where the task's
label declares them, so ``labels.json`` is the label ``corner case`` with its
score attributes, and the detector's classes with theirs, in the JSON that CVAT's label editor (*Raw*) and its
``--labels`` / task API take. ``create_tasks.sh`` creates one project with that
label and one task per clip in it, uploading each clip's XML, with ``cvat-cli``
(``pip install cvat-cli``); it records what it created in ``created.txt``, so a
rerun after a failure resumes instead of creating duplicates. Files of earlier
exports that the manifest no longer lists are removed from DEST/cvat.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from cornermine.export.formats.common import (
    LABEL,
    ClipEvent,
    ClipTrack,
    TrackBox,
    read_clip_tracks,
    score_fields,
    track_labels,
    write_text,
)
from cornermine.store.tables import DETECTOR_LABELS

FOLDER = "cvat"
ATTRIBUTES = ("eps_peak", "eps_mean", "rank", "video_id", "peak_frame")
# A detector track's attributes: (name, mutable): its id is one per track, the rest per frame.
TRACK_ATTRIBUTES = (("track", False), ("confidence", True), ("score", True), ("event", True))
LABELS_FILE, SCRIPT_FILE = "labels.json", "create_tasks.sh"
COLOR, TRACK_COLOR = "#d62728", "#1f77b4"


def _attribute_spec(name: str, mutable: bool) -> dict:
    return {"name": name, "mutable": mutable, "input_type": "text", "default_value": "", "values": [""]}


def label_spec(labels: list[str] | tuple[str, ...] = DETECTOR_LABELS) -> list[dict]:
    """CVAT's label specification: ``corner case``, a rectangle label whose score
    attributes are read-only text (CVAT's number attributes hold integers in a range),
    then one rectangle label per detector class in ``labels`` with the track attributes."""
    spec = [{"name": LABEL, "color": COLOR, "type": "rectangle",
             "attributes": [_attribute_spec(name, False) for name in ATTRIBUTES]}]
    return spec + [{"name": name, "color": TRACK_COLOR, "type": "rectangle",
                    "attributes": [_attribute_spec(*a) for a in TRACK_ATTRIBUTES]} for name in labels]


SCRIPT = """#!/bin/sh
# Create the CVAT tasks of this export: one project with the label `corner case` and its
# score attributes (cvat/labels.json), then one task per clip in it, each with its
# annotations (cvat/<name>.xml, CVAT 1.1). Needs cvat-cli (pip install cvat-cli).
#   CVAT_ACCESS_TOKEN=<personal access token> sh cvat/create_tasks.sh
# Server and login go to cvat-cli through CVAT_CLI_ARGS, e.g.
#   CVAT_CLI_ARGS="--server-host https://cvat.example.com --auth me" sh cvat/create_tasks.sh
# CVAT_PROJECT_ID=N adds the tasks to an existing project (it must have the label above);
# CVAT_PROJECT_NAME names a new one (default: cornermine <this folder's name>).
# What was created is recorded in cvat/created.txt; a rerun skips it, so after a failure
# run the script again to resume.
set -eu
cd "$(dirname "$0")/.."
cli() {{ cvat-cli ${{CVAT_CLI_ARGS:-}} "$@"; }}
record=cvat/created.txt
touch "$record"
project="${{CVAT_PROJECT_ID:-$(awk '$1 == "project" {{ id = $2 }} END {{ print id }}' "$record")}}"
if [ -z "$project" ]; then
  out=$(cli project create "${{CVAT_PROJECT_NAME:-cornermine $(basename "$PWD")}}" \\
        --labels cvat/labels.json)
  project=$(echo "$out" | tail -n 1)
  echo "project $project" >> "$record"
fi
task() {{
  if awk -v n="$1" '$1 == "task" && $2 == n {{ found = 1 }} END {{ exit !found }}' "$record"; then
    return 0
  fi
  out=$(cli task create "$1" local "clips/$1.mp4" --project_id "$project" \\
        --annotation_path "cvat/$1.xml" --annotation_format "CVAT 1.1")
  echo "task $1 $(echo "$out" | tail -n 1)" >> "$record"
}}
{tasks}
echo "CVAT project $project: {n} task(s) in $record"
"""


def bulk_script(names: list[str]) -> str:
    """The shell script that creates a project and one task per clip ``names``."""
    quote = lambda t: "'" + t.replace("'", "'\\''") + "'"  # noqa: E731
    return SCRIPT.format(n=len(names),
                         tasks="\n".join(f"task {quote(n)}" for n in names))


def _sub(parent: ET.Element, tag: str, text=None, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})
    if text is not None:
        el.text = str(text)
    return el


def _meta(root: ET.Element, e: ClipEvent, r: dict, labels: list[str] | tuple[str, ...]) -> None:
    meta = _sub(root, "meta")
    task = _sub(meta, "task")
    for tag, value in (("name", e.name), ("size", e.n_frames), ("mode", "interpolation"),
                       ("overlap", 0), ("start_frame", 0), ("stop_frame", e.n_frames - 1)):
        _sub(task, tag, value)
    declared = _sub(task, "labels")
    for spec in label_spec(labels):
        label = _sub(declared, "label")
        _sub(label, "name", spec["name"])
        attrs = _sub(label, "attributes")
        for a in spec["attributes"]:
            attr = _sub(attrs, "attribute")
            for tag, value in (("name", a["name"]), ("mutable", str(a["mutable"])), ("input_type", "text"),
                               ("default_value", ""), ("values", "")):
                _sub(attr, tag, value)
    size = _sub(task, "original_size")
    _sub(size, "width", e.width)
    _sub(size, "height", e.height)
    _sub(meta, "source", Path(r["clip_path"]).name)


def _track_box(track: ET.Element, e: ClipEvent, t: ClipTrack, b: TrackBox, frame: int,
               outside: int) -> None:
    box = _sub(track, "box", frame=frame, keyframe=1, outside=outside, occluded=0,
               xtl=f"{b.x0 * e.width:.2f}", ytl=f"{b.y0 * e.height:.2f}",
               xbr=f"{b.x1 * e.width:.2f}", ybr=f"{b.y1 * e.height:.2f}", z_order=0)
    values = {"track": t.track, "confidence": "" if b.confidence is None else f"{b.confidence:.4f}",
              "score": f"{b.score:.4f}", "event": b.event}
    for name, _ in TRACK_ATTRIBUTES:
        _sub(box, "attribute", values[name], name=name)


def track_element(root: ET.Element, e: ClipEvent, t: ClipTrack, track_id: int) -> ET.Element:
    """The ``<track>`` of one detector track of clip ``e``: a keyframe per box, and an
    ``outside`` keyframe (the last box again) where each stretch of it ends in the clip."""
    track = _sub(root, "track", id=track_id, label=t.label, source="auto")
    for run, leave in zip(t.runs, t.leaves):
        for b in run:
            _track_box(track, e, t, b, b.frame, 0)
        if leave is not None:
            _track_box(track, e, t, run[-1], leave, 1)
    return track


def document(r: dict, tracks: list[ClipTrack] | None = None,
             labels: list[str] | tuple[str, ...] = DETECTOR_LABELS) -> ET.Element:
    """The ``<annotations>`` element for one manifest row, with the detector's ``tracks`` in
    its clip; ``labels``: the detector classes the task declares."""
    e = ClipEvent.of(r)
    root = ET.Element("annotations")
    _sub(root, "version", "1.1")
    _meta(root, e, r, labels)
    track = _sub(root, "track", id=0, label=LABEL, source="auto")
    x0, y0, x1, y1 = e.box if e.box is not None else (0, 0, e.width, e.height)
    fields = score_fields(r)
    frames = [(f, 0) for f in sorted({e.start, e.peak, e.end})]
    if e.end + 1 < e.n_frames:
        frames.append((e.end + 1, 1))
    for frame, outside in frames:
        box = _sub(track, "box", frame=frame, keyframe=1, outside=outside, occluded=0,
                   xtl=f"{x0:.2f}", ytl=f"{y0:.2f}", xbr=f"{x1:.2f}", ybr=f"{y1:.2f}", z_order=0)
        for name in ATTRIBUTES:
            _sub(box, "attribute", fields[name], name=name)
    for i, t in enumerate(tracks or (), 1):
        track_element(root, e, t, i)
    return root


def write(dest: Path, rows: list[dict], meta: dict) -> list[Path]:
    """Write one XML per row, ``labels.json`` and ``create_tasks.sh`` into DEST/cvat and
    drop the XML files of earlier exports."""
    folder = Path(dest) / FOLDER
    tracks = read_clip_tracks(rows, meta)
    labels = track_labels(tracks)
    written = []
    for r in rows:
        root = document(r, tracks.get(r["name"], []), labels)
        ET.indent(root)
        text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
        written.append(write_text(folder / f"{r['name']}.xml", text))
    keep = set(written)
    for old in folder.glob("*.xml"):
        if old not in keep and old.is_file() and not old.is_symlink():
            old.unlink()
    written.append(write_text(folder / LABELS_FILE, json.dumps(label_spec(labels), indent=1) + "\n"))
    script = write_text(folder / SCRIPT_FILE, bulk_script([r["name"] for r in rows]))
    os.chmod(script, 0o755)
    return written + [script]
