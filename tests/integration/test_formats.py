"""`cornermine export --format labelstudio|cvat|fiftyone`: each view of the manifest is
checked against its tool's format (a JSON schema of Label Studio's task import, and
label-studio-sdk's validator where installed; an XSD of CVAT for video 1.1 and, where
installed, datumaro; fiftyone), and survives copying DEST elsewhere."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import socket
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pytest

from ..conftest import private_copy
from .test_export_cli import cli, scan, two_videos

pytestmark = pytest.mark.slow  # every test here scans video end to end

DATA = Path(__file__).parents[1] / "data"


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
    return importlib.util.find_spec(module) is not None


def _manifest(dest: Path) -> pd.DataFrame:
    return pd.read_parquet(dest / "manifest.parquet")


def _config_tags(config: str) -> tuple[dict, set, set]:
    """({control name: (tag, toName)}, object names, label values) of a labelling config."""
    root = ET.fromstring(config)
    controls = {el.get("name"): (el.tag, el.get("toName")) for el in root.iter()
                if el.get("toName") is not None}
    objects = {el.get("name") for el in root.iter() if el.tag == "Video"}
    labels = {el.get("value") for el in root.iter() if el.tag == "Label"}
    return controls, objects, labels


def test_labelstudio_tasks_follow_label_studio_import_format(export_dir):
    jsonschema = pytest.importorskip("jsonschema", reason="pip install -e '.[test]'")
    config = (export_dir / "labelstudio" / "config.xml").read_text()
    tasks = json.loads((export_dir / "labelstudio" / "tasks.json").read_text())
    schema = json.loads((DATA / "labelstudio_tasks.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(tasks, schema)
    controls, objects, labels = _config_tags(config)
    root = ET.fromstring(config)
    variables = {el.get("value")[1:] for el in root.iter() if (el.get("value") or "").startswith("$")}
    variables |= {el.get("framerate")[1:] for el in root.iter() if el.get("framerate")}
    m = _manifest(export_dir)
    assert len(tasks) == len(m) >= 2
    for task, r in zip(tasks, m.itertuples()):
        assert variables <= set(task["data"])  # every $variable of the config has a value
        (pred,) = task["predictions"]
        for region in pred["result"]:  # each region names a control of the config and its type
            tag, to_name = controls[region["from_name"]]
            assert tag.lower() == region["type"] and region["to_name"] == to_name in objects
            assert set(region["value"].get("labels", []) + region["value"].get("timelinelabels", [])) <= labels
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
            assert kinds["videorectangle"]["framesCount"] == r.clip_frames


@pytest.mark.labelstudio
def test_labelstudio_view_passes_label_studio_sdks_own_validator(export_dir):
    # The labelstudio-check extra pins OpenCV < 4.13, so the test extra leaves it out and
    # .ci/run runs this test in an environment of its own.
    pytest.importorskip("label_studio_sdk", reason="pip install -e '.[test,labelstudio-check]' "
                        "(it pins OpenCV < 4.13: use an environment of its own)")
    from label_studio_sdk.label_interface import LabelInterface

    config = (export_dir / "labelstudio" / "config.xml").read_text()
    tasks = json.loads((export_dir / "labelstudio" / "tasks.json").read_text())
    assert tasks
    li = LabelInterface(config)
    li.validate()
    for task in tasks:
        assert li.validate_task({"data": task["data"]})
        assert li.validate_prediction(task["predictions"][0], return_errors=True) == []


def test_cvat_xml_is_cvat_for_video_1_1(export_dir):
    xmlschema = pytest.importorskip("xmlschema")
    schema = xmlschema.XMLSchema(str(DATA / "cvat_video_1_1.xsd"))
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
    if _has("datumaro"):
        _check_in_datumaro(export_dir)


def test_cvat_label_definition_declares_every_track_attribute(export_dir):
    """A task upload keeps a track's attributes only where the task's label declares them."""
    label, *classes = json.loads((export_dir / "cvat" / "labels.json").read_text())
    assert label["name"] == "corner case" and label["type"] == "rectangle"
    # the detector's classes, for its tracks (tests/integration/test_prelabels.py)
    assert [c["name"] for c in classes] == ["person", "bicycle", "car", "motorcycle", "bus", "truck", "train"]
    for spec in (label, *classes):
        assert spec["type"] == "rectangle"
        for a in spec["attributes"]:  # CVAT's attribute spec, as its label editor and API take it
            assert set(a) == {"name", "mutable", "input_type", "default_value", "values"}
            assert a["input_type"] in {"checkbox", "radio", "number", "text", "select"}
            assert isinstance(a["values"], list) and a["mutable"] is (spec is not label and a["name"] != "track")
    declared = {a["name"] for a in label["attributes"]}
    for xml in (export_dir / "cvat").glob("*.xml"):
        root = ET.parse(xml).getroot()
        event = root.find("track[@label='corner case']")
        assert {b.get("name") for b in event.iter("attribute")} == declared
        specs = {el.findtext("name"): {a.findtext("name") for a in el.iter("attribute")} for el in root.iter("label")}
        assert specs == {s["name"]: {a["name"] for a in s["attributes"]} for s in (label, *classes)}


def test_cvat_bulk_script_creates_one_project_and_a_task_per_clip_and_resumes(export_dir, tmp_path):
    export_dir = private_copy(export_dir, tmp_path / export_dir.name)  # the script records into it
    script = export_dir / "cvat" / "create_tasks.sh"
    assert os.access(script, os.X_OK)
    assert subprocess.run(["sh", "-n", str(script)]).returncode == 0
    # A stand-in for cvat-cli (no CVAT server here) that logs its arguments, checks that
    # the files they name exist, and prints a new id as cvat-cli does; the third call fails.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "cvat-cli").write_text(
        "#!/bin/sh\nn=$(($(wc -l < \"$CALLS\") + 1))\necho \"$*\" >> \"$CALLS\"\n"
        "[ \"$n\" = \"$FAIL_AT\" ] && exit 1\n"
        "for f in \"$@\"; do case \"$f\" in cvat/*|clips/*) [ -f \"$f\" ] || exit 3;; esac; done\n"
        "echo \"$((100 + n))\"\n")
    (bin_dir / "cvat-cli").chmod(0o755)
    calls = tmp_path / "calls.txt"
    calls.touch()
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "CALLS": str(calls),
           "CVAT_CLI_ARGS": "--server-host http://cvat.local --auth me"}
    first = subprocess.run(["sh", str(script)], env={**env, "FAIL_AT": "3"}, capture_output=True, text=True)
    assert first.returncode != 0  # stopped at the failing call, what was created is recorded
    again = subprocess.run(["sh", str(script)], env={**env, "FAIL_AT": "0"}, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    log = calls.read_text().splitlines()
    m = _manifest(export_dir)
    assert log[0] == "--server-host http://cvat.local --auth me project create " \
        f"cornermine {export_dir.name} --labels cvat/labels.json"
    tasks = [ln for ln in log if " task create " in ln]
    assert len(tasks) == len(m) + 1  # one retried after the failure, none twice once created
    for name in m["name"]:
        done = [ln for ln in tasks if ln.split(" task create ")[1].startswith(f"{name} local ")]
        assert done and done[-1].endswith(f"local clips/{name}.mp4 --project_id 101 --annotation_path "
                                          f"cvat/{name}.xml --annotation_format CVAT 1.1")
    record = (export_dir / "cvat" / "created.txt").read_text().split("\n")
    assert record[0] == "project 101" and len([r for r in record if r.startswith("task ")]) == len(m)
    rerun = subprocess.run(["sh", str(script)], env={**env, "FAIL_AT": "0"}, capture_output=True, text=True)
    assert rerun.returncode == 0 and len(calls.read_text().splitlines()) == len(log)  # nothing new


def _check_in_datumaro(export_dir: Path) -> None:
    """datumaro is what CVAT itself imports annotations with; it pins pandas ~=2.3 and
    pyarrow ~=25, so no extra pulls it: `pip install datumaro` adds this check."""
    import datumaro as dm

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


def test_fiftyone_format_without_fiftyone_names_its_extra_in_one_line(export_dir, tmp_path):
    if _has("fiftyone"):
        pytest.skip("fiftyone is installed: the view itself is checked instead")
    out = export_dir.parent.parent / "out"
    res = cli("export", out, "--top", "1", "--dest", tmp_path / "x", "--format", "fiftyone", ok=False)
    assert res.exit_code == 2 and "pip install 'cornermine[fiftyone]'" in res.output
    assert len(res.output.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


@pytest.mark.fiftyone
def test_fiftyone_dataset_loads_with_fiftyone(export_dir):
    # The view is written by fiftyone itself; its extra pins OpenCV < 5, so .ci/run runs this
    # test in an environment of its own.
    pytest.importorskip("fiftyone", reason="pip install -e '.[test,fiftyone]' "
                        "(it pins OpenCV < 5: use an environment of its own)")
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


def test_labelstudio_import_helper_names_a_missing_view_and_an_unreachable_server(export_dir, tmp_path, capsys):
    spec = importlib.util.spec_from_file_location(
        "labelstudio_import", Path(__file__).parents[2] / "examples" / "labelstudio_import.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with socket.socket() as sock:  # a port that nothing listens on
        sock.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{sock.getsockname()[1]}"
    assert mod.main([str(tmp_path), "--url", url, "--token", "t"]) == 2
    assert "--format labelstudio" in capsys.readouterr().err
    # the first request fails with one line, before anything is created
    assert mod.main([str(export_dir), "--url", url, "--token", "a" * 40]) == 1
    assert f"Label Studio refused: POST {url}/api/projects" in capsys.readouterr().err
