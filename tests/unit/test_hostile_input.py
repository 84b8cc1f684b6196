"""Input an archive and a spreadsheet really hold: file names that are bytes, labels with a
byte-order mark and CRLF, a runs log torn by a power loss, the flag rules of evaluate."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cornermine.errors import UsageError
from cornermine.evaluation.config import EvalConfig
from cornermine.evaluation.labels import load_labels
from cornermine.evaluation.matching import Video
from cornermine.evaluation.truth import video_truth
from cornermine.export.manifest import read_manifest, write_manifest
from cornermine.store.index import read_index, write_index
from cornermine.store.names import display_name, name_bytes, one_line, stored_name
from cornermine.store.runs import append_run, read_runs
from cornermine.store.tables import read_error_rows, write_errors

from ..conftest import REPO, write_video

# Names Linux allows: any bytes but "/" and NUL.
NOT_UTF8 = os.fsdecode(b"bad\xff\xfename.mp4")
NEWLINE = "two\nlines.mp4"
LONG = "x" * 251 + ".mp4"  # a 255-byte component, the most ext4 allows


@pytest.mark.parametrize("name", [NOT_UTF8, NEWLINE, LONG, "plain é.mp4"])
def test_names_survive_their_stored_forms(name):
    assert stored_name(display_name(name), name_bytes(name)) == name
    display_name(name).encode("utf-8")  # always valid text
    assert "\n" not in one_line(name)


def test_display_form_by_hand():
    assert display_name(NOT_UTF8) == "bad\\xff\\xfename.mp4"
    assert name_bytes(NOT_UTF8) == b"bad\xff\xfename.mp4"
    assert name_bytes("plain é.mp4") is None  # UTF-8 names keep a null bytes column
    assert one_line(NEWLINE) == "two\\nlines.mp4"


def test_index_errors_and_manifest_keep_the_exact_bytes(tmp_path):
    names = [str(tmp_path / n) for n in (NOT_UTF8, NEWLINE, LONG, "ok.mp4")]
    index = {p: {"video_id": f"{i:016x}", "rel_path": "root/" + Path(p).name, "path": p, "size": 1,
                 "mtime_ns": 2, "ctime_ns": 3, "ino": 4, "content": "c", "full": None, "config_hash": "h",
                 "table_size": 5, "table_mtime_ns": 6} for i, p in enumerate(names)}
    write_index(tmp_path, index)
    back = read_index(tmp_path)
    assert sorted(back) == sorted(names)
    assert {p: r["rel_path"] for p, r in back.items()} == {p: r["rel_path"] for p, r in index.items()}

    write_errors(tmp_path, [{"video_id": "v", "path": p, "stage": "open", "reason": f"{p} is not a video",
                             "fingerprint": "{}", "config_hash": "h"} for p in names])
    assert sorted(r["path"] for r in read_error_rows(tmp_path)) == sorted(names)

    rows = [{"rank": i + 1, "video_id": "v", "path": p, "rel_path": "root/" + Path(p).name, "name": f"n{i}"}
            for i, p in enumerate(names)]
    write_manifest(tmp_path, rows, {}, [])
    assert [r["path"] for r in read_manifest(tmp_path)] == names
    assert list(read_manifest(tmp_path, as_frame=True)["rel_path"]) == [r["rel_path"] for r in rows]
    (tmp_path / "manifest.csv").read_text(encoding="utf-8")  # the CSV copy is valid UTF-8


def test_the_decoder_opens_any_name(tmp_path):
    # In one child process: OpenCV handed a name it cannot encode ends the process (SIGSEGV).
    names = [tmp_path / n for n in (NOT_UTF8, NEWLINE, LONG)]
    video = write_video(tmp_path / "small.mp4", [np.full((48, 64, 3), 10 * i, np.uint8) for i in range(5)])
    for p in names:
        p.write_bytes(video.read_bytes())
    code = ("import os, sys; from pathlib import Path; from cornermine.video.decode import probe, iter_chunks; "
            "from cornermine.video.discover import VideoRef\n"
            "for arg in sys.argv[1:]:\n"
            "    ref = VideoRef(Path(os.fsdecode(bytes.fromhex(arg))), 'file', 'x')\n"
            "    info = probe(ref); n = sum(len(c.frame) for c in iter_chunks(ref, batch=16))\n"
            "    print(info.width, info.height, n)")
    r = subprocess.run([sys.executable, "-c", code, *(os.fsencode(str(p)).hex() for p in names)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    seen = [tuple(map(int, line.split())) for line in r.stdout.splitlines()]
    assert seen == [(64, 48, 5)] * 3


def test_a_torn_runs_log_keeps_the_next_record(tmp_path):
    append_run(tmp_path, {"event": "start", "run_id": "first"})
    with open(tmp_path / "runs.jsonl", "ab") as fh:
        fh.write(b'{"event": "end", "run_id": "fi\x00\x00\x00')  # a power loss: no newline
    append_run(tmp_path, {"event": "start", "run_id": "second"})
    assert [r["run_id"] for r in read_runs(tmp_path)] == ["first", "second"]


VIDEOS = [Video("a" * 16, "/data/drives/2019/drive1.mp4", "drives/2019/drive1.mp4", "file", 10.0)]
BOM = "\ufeff"


def test_labels_with_a_byte_order_mark_and_crlf(tmp_path):
    # what a spreadsheet's "CSV UTF-8" writes
    p = tmp_path / "labels.csv"
    p.write_bytes((BOM + "path,start,end,unit\r\n2019/drive1.mp4,2,4,frames\r\n").encode("utf-8"))
    labels = load_labels(p, VIDEOS)
    assert labels.form == "intervals"
    assert video_truth(labels, "a" * 16, np.arange(6), np.arange(6) / 10).y.tolist() == [0, 0, 1, 1, 1, 0]


def test_review_csv_with_a_byte_order_mark_keeps_its_video_ids(tmp_path):
    p = tmp_path / "review.csv"
    p.write_bytes((BOM + "video_id,start_frame,end_frame,verdict\r\n" + "a" * 16 + ",1,2,accept\r\n")
                  .encode("utf-8"))
    labels = load_labels(p, VIDEOS)
    assert labels.video_ids == {"a" * 16}
    assert video_truth(labels, "a" * 16, np.arange(4), np.arange(4) / 10).events == [(1, 2)]


def test_evaluate_takes_the_flag_rules_of_normalize_and_export():
    with pytest.raises(UsageError, match="--clip needs --normalize quantile"):
        EvalConfig(normalize="robust", clip=50)
    assert EvalConfig(normalize="quantile").clip == 99.0
    assert EvalConfig(normalize="quantile", clip=50).clip == 50.0
    assert EvalConfig().clip is None
    for theta in (0.0, 1.0):
        with pytest.raises(UsageError, match="strictly between 0 and 1"):
            EvalConfig(theta=theta)

