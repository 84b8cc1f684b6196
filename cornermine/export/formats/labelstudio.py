"""Label Studio view: ``DEST/labelstudio/tasks.json`` and its labelling config.

One video task per event, in Label Studio's JSON import format, with the
event as *predictions* (pre-annotations a labeller accepts or corrects):

* a ``timelinelabels`` region spanning the event's frames, and
* a ``videorectangle`` track: the peak-patch box as a keyframe at the event's
  first frame, peak and last frame, switched off on the frame after it, and
* one ``videorectangle`` per detector track in the clip (the scan's ``objects``
  with a track id), labelled with its class: a keyframe on every frame the track
  was seen, switched off (``enabled: false``: shown on that frame, hidden after
  it) on the last frame of each stretch it is seen for.

``config.xml`` is the matching labelling interface (Video + TimelineLabels +
VideoRectangle + Labels, with the detector's classes beside ``corner case``).
Label Studio counts frames from 1 and places boxes in percent of the frame.
The video URL is ``/data/local-files/?d=`` plus the clip's path relative to
DEST: start Label Studio with ``LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED=true`` and
``LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT=<DEST>``, wherever DEST has been copied
to, and add a Local Storage at ``<DEST>/clips`` (Label Studio refuses one at the
document root itself); ``examples/labelstudio_import.py`` does that and the
import through Label Studio's API.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cornermine.export.formats.common import (
    LABEL,
    ClipEvent,
    ClipTrack,
    read_clip_tracks,
    score_fields,
    track_labels,
    write_text,
)
from cornermine.store.tables import DETECTOR_LABELS

FOLDER = "labelstudio"
URL_PREFIX = "/data/local-files/?d="
TRACK_COLOUR = "#1f77b4"

CONFIG_TEMPLATE = """<View>
  <Header value="Is this a corner case? Correct the span and the box, or delete them."/>
  <Video name="video" value="$video" framerate="$fps" timelineHeight="80"/>
  <TimelineLabels name="span" toName="video">
    <Label value="{LABEL}" background="#d62728"/>
  </TimelineLabels>
  <Labels name="box_label" toName="video">
    <Label value="{LABEL}" background="#f59e0b"/>
{track_labels}
  </Labels>
  <VideoRectangle name="box" toName="video"/>
  <Choices name="verdict" toName="video" choice="single" showInline="true">
    <Choice value="accept"/>
    <Choice value="reject"/>
  </Choices>
</View>
"""


def config(labels: list[str] | tuple[str, ...] = DETECTOR_LABELS) -> str:
    """The labelling config, with the box labels ``corner case`` and ``labels`` (the
    detector's classes)."""
    lines = "\n".join(f'    <Label value={quoteattr(name)} background="{TRACK_COLOUR}"/>' for name in labels)
    return CONFIG_TEMPLATE.format(LABEL=LABEL, track_labels=lines)




def _keyframe(e: ClipEvent, frame: int, enabled: bool) -> dict:
    x0, y0, x1, y1 = e.box
    return {"frame": frame + 1, "enabled": enabled, "rotation": 0,
            "x": 100.0 * x0 / e.width, "y": 100.0 * y0 / e.height,
            "width": 100.0 * (x1 - x0) / e.width, "height": 100.0 * (y1 - y0) / e.height,
            "time": frame / e.fps}


def track_region(e: ClipEvent, t: ClipTrack) -> dict:
    """The ``videorectangle`` region of one detector track in clip ``e``; its score is the
    track's mean detector confidence (None: never matched by a detection)."""
    seq = []
    for run, leave in zip(t.runs, t.leaves):
        for b in run:
            seq.append({"frame": b.frame + 1, "enabled": not (b is run[-1] and leave is not None),
                        "rotation": 0, "x": 100.0 * b.x0, "y": 100.0 * b.y0,
                        "width": 100.0 * (b.x1 - b.x0), "height": 100.0 * (b.y1 - b.y0),
                        "time": b.frame / e.fps})
    region = {"id": f"{e.name}_track{t.track}", "from_name": "box", "to_name": "video",
              "type": "videorectangle", "origin": "prediction", "meta": {"text": [f"track {t.track}"]},
              "value": {"framesCount": e.n_frames, "duration": e.n_frames / e.fps, "sequence": seq,
                        "labels": [t.label]}}
    confidences = [b.confidence for b in t.boxes if b.confidence is not None]
    if confidences:
        region["score"] = sum(confidences) / len(confidences)
    return region


def task(r: dict, model_version: str, tracks: Sequence[ClipTrack] = ()) -> dict:
    """One Label Studio task (data + one prediction) for a manifest row, with the detector's
    ``tracks`` in its clip."""
    e = ClipEvent.of(r)
    result = [{
        "id": f"{e.name}_span", "from_name": "span", "to_name": "video", "type": "timelinelabels",
        "origin": "prediction",
        "value": {"ranges": [{"start": e.start + 1, "end": e.end + 1}], "timelinelabels": [LABEL]},
    }]
    if e.box is not None:
        seq = [_keyframe(e, f, True) for f in sorted({e.start, e.peak, e.end})]
        if e.end + 1 < e.n_frames:  # the track ends with the event
            seq.append(_keyframe(e, e.end + 1, False))
        result.append({
            "id": f"{e.name}_box", "from_name": "box", "to_name": "video", "type": "videorectangle",
            "origin": "prediction",
            "value": {"framesCount": e.n_frames, "duration": e.n_frames / e.fps, "sequence": seq,
                      "labels": [LABEL]},
        })
    result += [track_region(e, t) for t in tracks]
    data = {"video": URL_PREFIX + e.clip_path, "fps": e.fps, "name": e.name, **score_fields(r)}
    return {"data": data,
            "predictions": [{"model_version": model_version, "score": float(r["eps_peak"]),
                             "result": result}]}


def write(dest: Path, rows: list[dict], meta: dict) -> list[Path]:
    """Write ``tasks.json`` and ``config.xml`` into DEST/labelstudio."""
    version = f"cornermine {meta.get('cornermine_version', '')} {meta.get('normalize', '')}".strip()
    tracks = read_clip_tracks(rows, meta)
    tasks = [task(r, version, tracks.get(r["name"], [])) for r in rows]
    folder = Path(dest) / FOLDER
    return [write_text(folder / "tasks.json", json.dumps(tasks, indent=1)),
            write_text(folder / "config.xml", config(track_labels(tracks)))]
