"""`cornermine export --format labelstudio|cvat|fiftyone`: each view of the manifest is
loaded back by its tool's own library (label-studio-sdk; an XSD of CVAT for video 1.1 and,
where installed, datumaro; fiftyone), and survives copying DEST elsewhere."""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from .test_export_cli import cli, scan, two_videos


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("formats")
    out = scan(two_videos(d / "videos"), d / "out", "--history", "2")
    formats = ["labelstudio", "cvat"]
    if _has("fiftyone"):
        formats.append("fiftyone")
    dest = d / "exp"
    res = cli("export", out, "--top", "3", "--min-gap", "0.5", "--dest", dest,
              *[a for f in formats for a in ("--format", f)])
    assert "labelling-tool views:" in res.output and "normalised per robust" in res.output
    # a copy somewhere else must work the same
    moved = d / "elsewhere" / "copy"
    shutil.copytree(dest, moved, symlinks=True)
    shutil.rmtree(dest)
    return moved


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _manifest(dest: Path) -> pd.DataFrame:
    return pd.read_parquet(dest / "manifest.parquet")


def test_labelstudio_tasks_validate_with_label_studio_sdk(export_dir):
    sdk = pytest.importorskip("label_studio_sdk.label_interface")
    config = (export_dir / "labelstudio" / "config.xml").read_text()
    li = sdk.LabelInterface(config)
    li.validate()  # the labelling config passes Label Studio's own schema
    tasks = json.loads((export_dir / "labelstudio" / "tasks.json").read_text())
    m = _manifest(export_dir)
    assert len(tasks) == len(m) >= 2
    for task, r in zip(tasks, m.itertuples()):
        assert li.validate_task({"data": task["data"]})
        (pred,) = task["predictions"]
        assert li.validate_prediction(pred, return_errors=True) == []
        # the clip is found relative to DEST, wherever DEST now is
        rel = task["data"]["video"].removeprefix("/data/local-files/?d=")
        assert (export_dir / rel).is_file() and rel == r.clip_path
        kinds = {x["type"]: x["value"] for x in pred["result"]}
        span = kinds["timelinelabels"]["ranges"][0]
        assert span == {"start": r.start_frame - r.clip_start_frame + 1,
                        "end": r.end_frame - r.clip_start_frame + 1}
        if r.patch_row >= 0:
            seq = kinds["videorectangle"]["sequence"]
            peak = next(s for s in seq if s["frame"] == r.peak_frame - r.clip_start_frame + 1)
            assert peak["x"] == pytest.approx(100 * r.box_x0 / r.source_width)
            assert peak["width"] == pytest.approx(100 * (r.box_x1 - r.box_x0) / r.source_width)


def test_cvat_xml_is_cvat_for_video_1_1(export_dir):
    xmlschema = pytest.importorskip("xmlschema")
    schema = xmlschema.XMLSchema(str(Path(__file__).parents[1] / "data" / "cvat_video_1_1.xsd"))
    m = _manifest(export_dir)
    for r in m.itertuples():
        schema.validate(str(export_dir / "cvat" / f"{r.name}.xml"))
        root = ET.parse(export_dir / "cvat" / f"{r.name}.xml").getroot()
        assert root.tag == "annotations" and root.findtext("version") == "1.1"
        task = root.find("meta/task")
        assert task.findtext("mode") == "interpolation"
        assert int(task.findtext("size")) == r.clip_frames
        assert (export_dir / "clips" / root.findtext("meta/source")).is_file()
        (track,) = root.findall("track")
        boxes = track.findall("box")
        inside = [int(b.get("frame")) for b in boxes if b.get("outside") == "0"]
        assert min(inside) == r.start_frame - r.clip_start_frame
        assert max(inside) == min(r.end_frame, r.clip_end_frame) - r.clip_start_frame
        peak = next(b for b in boxes if int(b.get("frame")) == r.peak_frame - r.clip_start_frame)
        if r.patch_row >= 0:
            assert float(peak.get("xtl")) == r.box_x0 and float(peak.get("ybr")) == r.box_y1
        attrs = {a.get("name"): a.text for a in peak.findall("attribute")}
        assert float(attrs["eps_peak"]) == pytest.approx(r.eps_peak)
    assert len(list((export_dir / "cvat").glob("*.xml"))) == len(m)


def test_cvat_xml_loads_in_datumaro(export_dir):
    # datumaro is what CVAT itself imports annotations with; it pins pandas ~=2.3 and
    # pyarrow ~=25, so it is not in the test extra: `pip install datumaro` to run this.
    dm = pytest.importorskip("datumaro")
    m = _manifest(export_dir)
    r = m.iloc[0]
    one = export_dir.parent / "cvat_one"
    one.mkdir(exist_ok=True)
    shutil.copy(export_dir / "cvat" / f"{r['name']}.xml", one / "annotations.xml")
    ds = dm.Dataset.import_from(str(one), "cvat")  # the library CVAT itself imports with
    boxes = {int(item.id.split("_")[-1]): a for item in ds for a in item.annotations
             if a.type == dm.AnnotationType.bbox and not a.attributes["outside"]}
    labels = ds.categories()[dm.AnnotationType.label]
    assert {labels[b.label].name for b in boxes.values()} == {"corner case"}
    assert min(boxes) == r["start_frame"] - r["clip_start_frame"]
    peak = boxes[r["peak_frame"] - r["clip_start_frame"]]
    if r["patch_row"] >= 0:
        assert peak.points == [r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"]]
    assert float(peak.attributes["eps_peak"]) == pytest.approx(r["eps_peak"])


def test_fiftyone_dataset_loads_with_fiftyone(export_dir):
    pytest.importorskip("fiftyone")
    from fiftyone.utils.data.importers import FiftyOneVideoLabelsDatasetImporter

    m = _manifest(export_dir)
    importer = FiftyOneVideoLabelsDatasetImporter(str(export_dir / "fiftyone"))
    with importer:
        samples = list(importer)
    assert len(samples) == len(m)
    by_clip = {Path(s[0]).resolve(): s for s in samples}
    for r in m.itertuples():
        video_path, _, label, frames = by_clip[(export_dir / r.clip_path).resolve()]
        assert Path(video_path).is_file()
        (event,) = label["event"].detections
        assert event.label == "corner case"
        assert event.support == [r.start_frame - r.clip_start_frame + 1,
                                 min(r.end_frame, r.clip_end_frame) - r.clip_start_frame + 1]
        assert event.confidence == pytest.approx(r.eps_peak)
        assert event["eps_peak"] == pytest.approx(r.eps_peak) and event["video_id"] == r.video_id
        if r.patch_row >= 0:
            (det,) = frames[r.peak_frame - r.clip_start_frame + 1]["peak_patch"].detections
            assert det.bounding_box[0] == pytest.approx(r.box_x0 / r.source_width)


def test_unknown_format_is_a_one_line_usage_error(export_dir, tmp_path):
    out = export_dir.parent.parent / "out"
    res = cli("export", out, "--top", "1", "--dest", tmp_path / "x", "--format", "coco", ok=False)
    assert res.exit_code == 2 and "--format must be one of" in res.output
