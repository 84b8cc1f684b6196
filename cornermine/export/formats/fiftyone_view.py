"""FiftyOne view: ``DEST/fiftyone/``, a ``fo.types.FiftyOneVideoLabelsDataset``.

Written through the real ``fiftyone`` package (``pip install 'cornermine[fiftyone]'``):
its label classes and its converter to the dataset type's ETA VideoLabels
files (``fiftyone.utils.eta.to_video_labels``). One video sample per clip:

* ``event``: an ``fo.TemporalDetection`` (label ``corner case``) over the
  event's frames, confidence ``eps_peak``, with the scores and source
  coordinates as its attributes (``eps_peak``, ``eps_mean``, ``rank``,
  ``video_id``, ``peak_frame``, ``sample_weight``, ...);
* ``peak_patch`` on the peak frame: an ``fo.Detections`` with the peak-patch
  box (relative [x, y, w, h], as FiftyOne stores boxes);
* ``tracks`` on every frame a detector track was seen on: an ``fo.Detections``
  with one ``fo.Detection`` per track, its class as ``label``, the track id as
  ``index`` (FiftyOne's object-track index), the detector's ``confidence``
  (None where the tracker carried the box), and its ``score`` and ``event``
  (docs/schema.md) as attributes.

FiftyOne numbers frames from 1. ``manifest.json`` points at ``../clips/``,
so nothing is copied and a copied DEST still loads::

    ds = fo.Dataset.from_dir("DEST/fiftyone", fo.types.FiftyOneVideoLabelsDataset)
    # loaded, ``event`` is an fo.TemporalDetections holding that one detection
    ds.set_values("eps_peak", [e[0] for e in ds.values("event.detections.eps_peak")])

This dataset type is used rather than ``fo.types.FiftyOneDataset`` because
writing needs no database: FiftyOne's bundled MongoDB (``fiftyone-db``) is
downloaded when that package is built, which fails where only package
registries are reachable. Loading with ``fo.Dataset.from_dir`` does need that
database (docs/labelling.md says how to get it offline); the importer
``FiftyOneVideoLabelsDatasetImporter`` reads the samples without one.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

from cornermine.errors import UsageError
from cornermine.export.formats.common import (
    LABEL,
    ClipEvent,
    ClipTrack,
    read_clip_tracks,
    score_fields,
    write_text,
)

FOLDER = "fiftyone"


def check_installed() -> None:
    """UsageError now, before any clip is encoded, when fiftyone is missing."""
    if importlib.util.find_spec("fiftyone") is None:
        raise UsageError("--format fiftyone needs the fiftyone package: "
                         "pip install 'cornermine[fiftyone]'")


def _fiftyone():
    os.environ.setdefault("FIFTYONE_DO_NOT_TRACK", "true")
    try:
        import fiftyone.core.labels as fol
        import fiftyone.utils.eta as foue
    except ImportError as exc:
        raise UsageError("--format fiftyone needs the fiftyone package: "
                         f"pip install 'cornermine[fiftyone]' ({exc})") from None
    return fol, foue


def track_detections(fol, tracks: list[ClipTrack]) -> dict[int, dict]:
    """{frame number (from 1): {"tracks": fo.Detections}} of the detector ``tracks`` of a clip."""
    per_frame: dict[int, list] = {}
    for t in tracks:
        for b in t.boxes:
            per_frame.setdefault(b.frame + 1, []).append(fol.Detection(
                label=t.label, bounding_box=[b.x0, b.y0, b.x1 - b.x0, b.y1 - b.y0],
                confidence=b.confidence, index=t.track, score=b.score, event=b.event))
    return {f: {"tracks": fol.Detections(detections=d)} for f, d in sorted(per_frame.items())}


def sample_labels(fol, r: dict, tracks: list[ClipTrack] | None = None) -> tuple[dict, dict]:
    """(sample-level labels, {frame number: frame labels}) of one manifest row, with the
    detector's ``tracks`` in its clip."""
    e = ClipEvent.of(r)
    event = fol.TemporalDetection(label=LABEL, support=[e.start + 1, e.end + 1],
                                  confidence=float(r["eps_peak"]), **score_fields(r))
    frames = track_detections(fol, tracks or [])
    if e.box is not None:
        x0, y0, x1, y1 = e.box
        box = [x0 / e.width, y0 / e.height, (x1 - x0) / e.width, (y1 - y0) / e.height]
        frames.setdefault(e.peak + 1, {})["peak_patch"] = fol.Detections(detections=[
            fol.Detection(label=LABEL, bounding_box=box, confidence=float(r["eps_peak"]))])
    return {"event": event}, frames


def write(dest: Path, rows: list[dict], meta: dict) -> list[Path]:
    """Write ``manifest.json`` and ``labels/<name>.json`` into DEST/fiftyone."""
    fol, foue = _fiftyone()
    import eta.core.datasets as etad
    import eta.core.utils as etau

    folder = Path(dest) / FOLDER
    index = etad.LabeledDatasetIndex(etau.get_class_name(etad.LabeledVideoDataset))
    # the mode the export's manifest records, as the Label Studio view names it; none guessed
    normalized = f", normalize {meta['normalize']}" if meta.get("normalize") else ""
    index.description = f"cornermine {meta.get('cornermine_version', '')} export{normalized}"
    tracks = read_clip_tracks(rows, meta)
    written = []
    for r in rows:
        label, frames = sample_labels(fol, r, tracks.get(r["name"], []))
        labels = foue.to_video_labels(label=label, frames=frames)
        path = folder / "labels" / f"{r['name']}.json"
        written.append(write_text(path, labels.to_str(pretty_print=True)))
        index.append(etad.LabeledDataRecord(f"../{r['clip_path']}", f"labels/{r['name']}.json"))
    keep = set(written)
    for old in (folder / "labels").glob("*.json"):
        if old not in keep and old.is_file() and not old.is_symlink():
            old.unlink()
    written.append(write_text(folder / "manifest.json", index.to_str(pretty_print=True)))
    return written
