"""Discovery, resampling, chunked decode and the history windows."""

import shutil

import cv2
import numpy as np
import pytest

from cornermine.errors import InputError, UsageError
from cornermine.predict.base import HistoryWindows
from cornermine.video.decode import iter_chunks, keep_frame, probe, to_analysis_grey
from cornermine.video.discover import discover, natural_key
from cornermine.video.identity import content_id, file_fingerprint, identify
from tests.conftest import textured_background, write_video


def _frames(n, h=48, w=64):
    return [np.full((h, w, 3), 10 * t % 256, np.uint8) for t in range(n)]


def _archive(root):
    (root / "day1" / "cam").mkdir(parents=True)
    write_video(root / "day1" / "b.MP4", _frames(3))
    write_video(root / "day1" / "cam" / "a.mov", _frames(3))
    (root / "notes.txt").write_text("not a video")
    seq = root / "seq"
    seq.mkdir()
    for i in (10, 2, 1):
        cv2.imwrite(str(seq / f"frame{i}.png"), np.zeros((8, 8, 3), np.uint8))
    single = root / "single"
    single.mkdir()
    cv2.imwrite(str(single / "only.jpg"), np.zeros((8, 8, 3), np.uint8))


def test_discover_finds_videos_and_image_folders_in_stable_order(tmp_path):
    root = tmp_path / "archive"
    _archive(root)
    (root / "day1" / "cam" / "loop").symlink_to(root, target_is_directory=True)
    refs = discover([root])
    assert [(r.rel_path, r.kind) for r in refs] == [
        ("archive/day1/b.MP4", "file"),
        ("archive/day1/cam/a.mov", "file"),
        ("archive/seq", "images"),
    ]
    assert discover([root]) == refs


def test_video_id_is_content_so_it_survives_moving_the_archive(tmp_path):
    a = tmp_path / "mnt1" / "archive"
    _archive(a)
    b = tmp_path / "mnt2" / "other-name"
    shutil.copytree(a, b)

    def ids(root):
        return [identify(r, file_fingerprint(r.path)).video_id for r in discover([root])]

    assert ids(a) == ids(b) and len(set(ids(a))) == 3
    first = discover([a])[0]
    assert first.video_id == ""  # discovery reads no content
    assert ids(a)[0] == content_id("file", file_fingerprint(first.path))


def test_content_id_hashes_kind_size_and_content_only():
    fp = {"size": 10, "mtime_ns": 1, "content": "ab"}
    assert content_id("file", fp) == content_id("file", {**fp, "mtime_ns": 2})
    assert len({content_id("file", fp), content_id("images", fp),
                content_id("file", {**fp, "size": 11}), content_id("file", {**fp, "content": "ac"})}) == 4
    import hashlib
    assert content_id("file", fp) == hashlib.sha256(b"file:10:ab").hexdigest()[:16]


def test_single_file_root_and_missing_root(tmp_path):
    v = write_video(tmp_path / "x.mp4", _frames(3))
    assert [r.rel_path for r in discover([v])] == ["x.mp4"]
    with pytest.raises(UsageError, match="no such file"):
        discover([tmp_path / "nope"])


def test_natural_sort():
    names = ["frame10.png", "frame2.png", "frame1.png"]
    assert sorted(names, key=natural_key) == ["frame1.png", "frame2.png", "frame10.png"]


def test_keep_frame_resamples_25_to_10_fps():
    kept = [i for i in range(25) if keep_frame(i, 25.0, 10.0)]
    assert kept == [0, 3, 5, 8, 10, 13, 15, 18, 20, 23]
    assert all(keep_frame(i, 25.0, None) for i in range(5))
    assert all(keep_frame(i, 25.0, 30.0) for i in range(5))


def test_iter_chunks_sizes_indices_and_times(tmp_path):
    v = write_video(tmp_path / "v.mp4", [textured_background(48, 64, s) for s in range(20)], fps=20)
    ref = discover([v])[0]
    chunks = list(iter_chunks(ref, batch=8))
    assert [len(c.frame) for c in chunks] == [8, 8, 4]
    frames = np.concatenate([c.frame for c in chunks])
    assert frames.tolist() == list(range(20))
    assert np.concatenate([c.time_s for c in chunks]) == pytest.approx(np.arange(20) / 20)
    assert chunks[0].rgb.shape == (8, 48, 64, 3) and chunks[0].rgb.dtype == np.uint8
    resampled = np.concatenate([c.frame for c in iter_chunks(ref, batch=8, fps=5)])
    assert resampled.tolist() == [0, 4, 8, 12, 16]


def test_image_sequence_decodes_in_natural_order(tmp_path):
    seq = tmp_path / "seq"
    seq.mkdir()
    for i in (1, 2, 10):
        cv2.imwrite(str(seq / f"f{i}.png"), np.full((8, 8, 3), i * 10, np.uint8))
    ref = discover([tmp_path])[0]
    info = probe(ref, image_fps=4.0)
    assert (info.fps, info.frame_count, info.width, info.height) == (4.0, 3, 8, 8)
    (chunk,) = list(iter_chunks(ref, batch=16, image_fps=4.0))
    assert chunk.rgb[:, 0, 0, 0].tolist() == [10, 20, 100]
    assert chunk.time_s.tolist() == [0.0, 0.25, 0.5]


def test_not_a_video_is_an_input_error(tmp_path):
    fake = tmp_path / "fake.mp4"
    fake.write_text("hello")
    with pytest.raises(InputError):
        probe(discover([fake])[0])
    empty = tmp_path / "empty.mp4"
    empty.touch()
    with pytest.raises(InputError, match="empty"):
        probe(discover([empty])[0])


def test_to_analysis_grey_shape_and_values():
    rgb = np.zeros((2, 40, 80, 3), np.uint8)
    rgb[..., 1] = 200
    g = to_analysis_grey(rgb, (16, 8))
    assert g.shape == (2, 8, 16) and g.dtype == np.uint8
    assert int(g[0, 0, 0]) == round(0.587 * 200)


def test_history_windows_span_chunk_boundaries():
    frames = (np.arange(7, dtype=np.uint8)[:, None, None] * np.ones((1, 2, 2), np.uint8))
    hist = HistoryWindows(3)
    w1, p1 = hist.push(frames[:2])
    w2, p2 = hist.push(frames[2:5])
    w3, p3 = hist.push(frames[5:])
    assert len(w1) == 0 and p1.tolist() == []
    assert p2.tolist() == [1, 2] and w2[:, :, 0, 0].tolist() == [[0, 1, 2], [1, 2, 3]]
    assert p3.tolist() == [0, 1] and w3[:, :, 0, 0].tolist() == [[2, 3, 4], [3, 4, 5]]
