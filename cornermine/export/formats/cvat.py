"""CVAT view: ``DEST/cvat/<name>.xml`` in "CVAT for video 1.1" format, one per clip.

A CVAT video task holds exactly one video, so each clip gets its own
annotation file: create a task from ``clips/<name>.mp4`` (label
``corner case``, or the project's labels imported from the file) and upload
``cvat/<name>.xml`` with *Upload annotations -> CVAT 1.1*. The event is one
``interpolation`` track of the peak-patch box, keyframed at the event's first
frame, peak and last frame and set ``outside`` right after it; its scores ride
along as attributes. Frames are 0-based clip frames, boxes in source pixels.
An event without a peak patch gets a whole-frame box. Files of earlier
exports that the manifest no longer lists are removed from DEST/cvat.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from cornermine.export.formats.common import LABEL, ClipEvent, score_fields, write_text

FOLDER = "cvat"
ATTRIBUTES = ("eps_peak", "eps_mean", "rank", "video_id", "peak_frame")


def _sub(parent: ET.Element, tag: str, text=None, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})
    if text is not None:
        el.text = str(text)
    return el


def _meta(root: ET.Element, e: ClipEvent, r: dict) -> None:
    meta = _sub(root, "meta")
    task = _sub(meta, "task")
    for tag, value in (("name", e.name), ("size", e.n_frames), ("mode", "interpolation"),
                       ("overlap", 0), ("start_frame", 0), ("stop_frame", e.n_frames - 1)):
        _sub(task, tag, value)
    label = _sub(_sub(task, "labels"), "label")
    _sub(label, "name", LABEL)
    attrs = _sub(label, "attributes")
    for name in ATTRIBUTES:
        a = _sub(attrs, "attribute")
        for tag, value in (("name", name), ("mutable", "False"), ("input_type", "text"),
                           ("default_value", ""), ("values", "")):
            _sub(a, tag, value)
    size = _sub(task, "original_size")
    _sub(size, "width", e.width)
    _sub(size, "height", e.height)
    _sub(meta, "source", Path(r["clip_path"]).name)


def document(r: dict) -> ET.Element:
    """The ``<annotations>`` element for one manifest row."""
    e = ClipEvent.of(r)
    root = ET.Element("annotations")
    _sub(root, "version", "1.1")
    _meta(root, e, r)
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
    return root


def write(dest: Path, rows: list[dict], meta: dict) -> list[Path]:
    """Write one XML per row into DEST/cvat and drop the XML files of earlier exports."""
    folder = Path(dest) / FOLDER
    written = []
    for r in rows:
        root = document(r)
        ET.indent(root)
        text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
        written.append(write_text(folder / f"{r['name']}.xml", text))
    keep = set(written)
    for old in folder.glob("*.xml"):
        if old not in keep and old.is_file() and not old.is_symlink():
            old.unlink()
    return written
