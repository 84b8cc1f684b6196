"""Label files: both forms, path matching, and clear errors on malformed labels."""

import numpy as np
import pandas as pd
import pytest

from cornermine.errors import LabelError, UsageError
from cornermine.evaluation.labels import load_labels
from cornermine.evaluation.matching import Video, VideoMatcher
from cornermine.evaluation.truth import video_truth

VIDEOS = [
    Video("a" * 16, "/data/drives/2019/drive1.mp4", "drives/2019/drive1.mp4", "file", 10.0),
    Video("b" * 16, "/data/drives/2020/drive1.mp4", "drives/2020/drive1.mp4", "file", 10.0),
    Video("c" * 16, "/data/drives/seq_07", "drives/seq_07", "images", 10.0),
    Video("d" * 16, "/data/other/solo.mp4", "solo.mp4", "file", 25.0),
]


def write(tmp_path, text, name="labels.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("key, vid", [
    ("a" * 16, "a"),
    ("/data/drives/2019/drive1.mp4", "a"),
    ("2019/drive1.mp4", "a"),
    ("drives/2020/drive1.mp4", "b"),
    ("/mnt/old/drives/2020/drive1.mp4", "b"),  # the archive moved: rel_path ends the label
    ("seq_07", "c"),
    ("seq_07/", "c"),
    ("drives\\seq_07", "c"),
    ("solo.mp4", "d"),
    ("other/solo.mp4", "d"),
])
def test_matcher_finds_one_video(key, vid):
    video, _ = VideoMatcher(VIDEOS, []).match(key)
    assert video is not None and video.video_id == vid * 16


def test_matcher_ambiguous_and_unknown():
    video, cands = VideoMatcher(VIDEOS, []).match("drive1.mp4")
    assert video is None and len(cands) == 2
    assert VideoMatcher(VIDEOS, []).match("nope.mp4") == (None, [])


def test_matcher_relative_to_labels_folder(tmp_path):
    clip = tmp_path / "clips" / "x.mp4"
    clip.parent.mkdir()
    clip.write_bytes(b"")
    videos = [Video("e" * 16, str(clip), "clips/x.mp4", "file", 25.0),
              Video("f" * 16, "/elsewhere/clips/x.mp4", "elsewhere/clips/x.mp4", "file", 25.0)]
    video, _ = VideoMatcher(videos, [tmp_path]).match("./clips/x.mp4")
    assert video.video_id == "e" * 16


def test_intervals_in_frames_and_seconds(tmp_path):
    p = write(tmp_path, "path,start,end,unit\n2019/drive1.mp4,2,4,frames\n"
                        "2019/drive1.mp4,0.7,0.8,seconds\nsolo.mp4,1,1,frames\n")
    labels = load_labels(p, VIDEOS)
    assert labels.form == "intervals" and len(labels.table) == 3
    frames = np.arange(10)
    truth = video_truth(labels, "a" * 16, frames, frames / 10.0)
    assert truth.y.tolist() == [0, 0, 1, 1, 1, 0, 0, 1, 1, 0]
    assert truth.events == [(2, 4), (7, 8)]
    # A video without labels is all negative.
    assert not video_truth(labels, "b" * 16, frames, frames / 10.0).y.any()


def test_unit_flag_and_unit_column(tmp_path):
    p = write(tmp_path, "video_id,start,end\n" + "a" * 16 + ",0.2,0.3\n")
    with pytest.raises(LabelError, match="frames or seconds"):
        load_labels(p, VIDEOS)
    labels = load_labels(p, VIDEOS, unit="seconds")
    assert video_truth(labels, "a" * 16, np.arange(5), np.arange(5) / 10).y.tolist() == [0, 0, 1, 1, 0]
    with pytest.raises(UsageError, match="--unit"):
        load_labels(p, VIDEOS, unit="minutes")
    bad = write(tmp_path, "path,start,end,unit\nsolo.mp4,1,2,hours\n", "bad.csv")
    with pytest.raises(LabelError, match="row 1 has unit 'hours'"):
        load_labels(bad, VIDEOS)


def test_per_frame_form(tmp_path):
    p = write(tmp_path, "video_id,frame,label\n" + "".join(
        f"{'c' * 16},{f},{int(f in (3, 4, 7))}\n" for f in range(9)))
    labels = load_labels(p, VIDEOS)
    assert labels.form == "frames"
    truth = video_truth(labels, "c" * 16, np.arange(10), np.arange(10) / 10)
    assert truth.y.tolist() == [0, 0, 0, 1, 1, 0, 0, 1, 0, 0]
    assert truth.events == [(3, 4), (7, 7)]


def test_per_frame_parquet_with_paths_and_bools(tmp_path):
    p = tmp_path / "labels.parquet"
    pd.DataFrame({"path": ["seq_07"] * 3, "frame": [0, 1, 2], "label": [False, True, True]}).to_parquet(p)
    labels = load_labels(p, VIDEOS)
    assert video_truth(labels, "c" * 16, np.arange(3), np.arange(3) / 10).y.tolist() == [0, 1, 1]


def test_unknown_video_is_named(tmp_path):
    p = write(tmp_path, "path,start,end,unit\nsolo.mp4,0,1,frames\nmissing.mp4,0,1,frames\n")
    with pytest.raises(LabelError, match=r"not in the scan: 'missing.mp4' \(row 2\)"):
        load_labels(p, VIDEOS)


def test_ambiguous_video_is_an_error(tmp_path):
    p = write(tmp_path, "path,start,end,unit\ndrive1.mp4,0,1,frames\n")
    with pytest.raises(LabelError, match="matches 2 videos"):
        load_labels(p, VIDEOS)


def test_end_before_start(tmp_path):
    p = write(tmp_path, "path,start,end,unit\nsolo.mp4,5,9,frames\nsolo.mp4,20,12,frames\n")
    with pytest.raises(LabelError, match="row 2 ends before it starts"):
        load_labels(p, VIDEOS)


@pytest.mark.parametrize("rows", [
    "solo.mp4,0,10,frames\nsolo.mp4,10,12,frames\n",    # share frame 10
    "solo.mp4,1.0,2.0,seconds\nsolo.mp4,1.5,3,seconds\n",
    "solo.mp4,0,30,frames\nsolo.mp4,1.0,2.0,seconds\n",  # frame 25 is at 1.0 s
])
def test_overlapping_intervals(tmp_path, rows):
    p = write(tmp_path, "path,start,end,unit\n" + rows)
    with pytest.raises(LabelError, match="overlap"):
        load_labels(p, VIDEOS)


def test_touching_intervals_are_fine(tmp_path):
    p = write(tmp_path, "path,start,end,unit\nsolo.mp4,0,9,frames\nsolo.mp4,10,12,frames\n"
                        "solo.mp4,1.0,2.0,seconds\nsolo.mp4,2.0,3.0,seconds\n")
    assert len(load_labels(p, VIDEOS).table) == 4


@pytest.mark.parametrize("text, match", [
    ("path,begin,stop\nsolo.mp4,0,1\n", "fit neither label form"),
    ("path,start,end,unit\n", "no rows"),
    ("path,start,end,unit\nsolo.mp4,x,3,frames\n", "row 1 has no number in column 'start'"),
    ("path,start,end,unit\nsolo.mp4,-1,3,frames\n", "starts before the video"),
    ("path,start,end,unit\nsolo.mp4,1.5,3,frames\n", "fractional frames"),
    ("path,start,end,unit\n,1,3,frames\n", "row 1 names no video"),
    ("video_id,frame,label\n" + "d" * 16 + ",1,maybe\n", "label 'maybe'"),
    ("video_id,frame,label\n" + "d" * 16 + ",1,1\n" + "d" * 16 + ",1,0\n", "labelled both 0 and 1"),
    ("video_id,frame,label\n" + "d" * 16 + ",-2,1\n", "0-based whole numbers"),
])
def test_malformed_labels(tmp_path, text, match):
    with pytest.raises(LabelError, match=match):
        load_labels(write(tmp_path, text), VIDEOS)


def test_labels_after_the_video_end(tmp_path):
    p = write(tmp_path, "path,start,end,unit\nsolo.mp4,50,60,frames\n")
    labels = load_labels(p, VIDEOS)
    with pytest.raises(LabelError, match="after the video's last frame"):
        video_truth(labels, "d" * 16, np.arange(20), np.arange(20) / 25)
    p = write(tmp_path, "video_id,frame,label\n" + "d" * 16 + ",30,1\n", "f.csv")
    with pytest.raises(LabelError, match="video ends at frame 19"):
        video_truth(load_labels(p, VIDEOS), "d" * 16, np.arange(20), np.arange(20) / 25)


def test_missing_or_unreadable_file(tmp_path):
    with pytest.raises(UsageError, match="no such labels file"):
        load_labels(tmp_path / "nope.csv", VIDEOS)
    bad = tmp_path / "labels.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(LabelError, match="cannot read labels"):
        load_labels(bad, VIDEOS)
    with pytest.raises(LabelError, match=".csv or .parquet"):
        load_labels(write(tmp_path, "x", "labels.json"), VIDEOS)


def test_review_csv_from_the_report_becomes_interval_labels(tmp_path):
    p = write(tmp_path, "video_id,path,rank,peak_frame,start_frame,end_frame,start_s,end_s,"
                        "eps_peak,verdict,note\n"
                        f"{'a' * 16},drives/2019/drive1.mp4,1,12,10,14,1.0,1.4,0.9,accept,car cuts in\n"
                        f"{'d' * 16},solo.mp4,2,50,48,52,1.92,2.08,0.5,reject,shadow\n"
                        f"{'b' * 16},drives/2020/drive1.mp4,3,5,5,5,0.5,0.5,0.4,,\n")
    lab = load_labels(p, VIDEOS)
    assert lab.form == "intervals" and lab.table["row"].tolist() == [1]
    assert lab.video_ids == {"a" * 16, "b" * 16, "d" * 16}  # --only-labelled keeps rejected ones
    t = video_truth(lab, "a" * 16, np.arange(20), np.arange(20) / 10)
    assert t.events == [(10, 14)] and t.y.sum() == 5
    assert video_truth(lab, "d" * 16, np.arange(60), np.arange(60) / 25).y.sum() == 0


def test_review_csv_with_a_bad_verdict(tmp_path):
    p = write(tmp_path, f"video_id,start_frame,end_frame,verdict\n{'a' * 16},1,2,maybe\n")
    with pytest.raises(LabelError, match="row 1 has verdict 'maybe'; use accept or reject"):
        load_labels(p, VIDEOS)
