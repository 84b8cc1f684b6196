"""The detector's settings (ScanConfig.detector, detect_size, detect_every) and the objects struct
of version 2: tables and configs made before the detector keep their meaning."""

from __future__ import annotations

import pyarrow as pa
import pytest

from cornermine.config import DEFAULT_DETECTOR, DETECT_SIZES, DETECTOR_NAMES, ScanConfig
from cornermine.detect import registry
from cornermine.errors import UsageError
from cornermine.store.tables import OBJECT_TYPE, OBJECT_TYPE_V1, VIDEO_SCHEMA, conform, known_schema

# ScanConfig().config_hash of cornermine b2de22a (0.2.x), and of its --segmenter none
# --predictor last --size 128x64 (tests/data/out_0.2.0)
OLD_DEFAULT_HASH = "b4aecf580af84fe5"
OLD_OUT_HASH = "81f4ef284b0bd155"


def test_without_a_detector_the_hash_is_the_old_one():
    assert ScanConfig(detector="none").config_hash == OLD_DEFAULT_HASH
    assert ScanConfig(detector="none", segmenter="none", predictor="last",
                      size=(128, 64)).config_hash == OLD_OUT_HASH
    assert ScanConfig(detector="none", detect_size=320, detect_every=4).config_hash == OLD_DEFAULT_HASH


def test_the_detector_settings_change_the_hash_but_the_batch_does_not():
    base = ScanConfig(detector="yolox-nano")
    assert base.config_hash != OLD_DEFAULT_HASH
    assert ScanConfig().config_hash == base.config_hash  # unset: the default detector
    assert base.replace(detect_size=320).config_hash != base.config_hash
    assert base.replace(detect_every=2).config_hash != base.config_hash
    # --detect-every counts frames from the video's start: any --batch, one configuration
    assert base.replace(detect_every=3, batch=2).config_hash == base.replace(detect_every=3).config_hash


def test_names_and_checks():
    assert DETECTOR_NAMES == tuple(registry.DETECTORS) and DEFAULT_DETECTOR == registry.DEFAULT_DETECTOR
    assert DETECT_SIZES == registry.DETECT_SIZES
    assert sorted(registry.ROAD_USERS.values()) == sorted(
        ["person", "bicycle", "car", "motorcycle", "bus", "truck", "train"])
    for bad, msg in (({"detector": "yolo"}, "--detector"), ({"detect_size": 300}, "--detect-size"),
                     ({"detect_every": 0}, "--detect-every")):
        with pytest.raises(UsageError, match=msg):
            ScanConfig(**bad)


def test_objects_of_version_1_read_with_the_new_fields_null():
    old = VIDEO_SCHEMA.set(VIDEO_SCHEMA.get_field_index("objects"),
                           pa.field("objects", pa.list_(OBJECT_TYPE_V1)))
    assert known_schema(old) and known_schema(VIDEO_SCHEMA)
    box = {"x0": 0.25, "y0": 0.5, "x1": 0.75, "y1": 1.0, "score": 2.0, "event": "moved"}
    rows = {f.name: pa.nulls(3, f.type) for f in old}
    rows["objects"] = pa.array([[box], None, []], pa.list_(OBJECT_TYPE_V1))
    table = conform(pa.Table.from_pydict(rows, schema=old))
    assert table.schema.field("objects").type == pa.list_(OBJECT_TYPE)
    assert table["objects"].to_pylist() == [[{**box, "label": None, "confidence": None, "track": None}],
                                            None, []]
