"""The corpus as parts (cornermine.corpus.parts): the view by hand, what a build that adds a
video writes, the single file of older OUTs, and read_corpus' columns and filters."""

import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cornermine.corpus.build import build_corpus
from cornermine.corpus.parts import PartScale, view_table
from cornermine.corpus.read import (
    corpus_columns,
    frame_objects,
    frame_patches,
    read_corpus,
    stored_meta,
    top_frames,
)
from cornermine.cues.fuse import ego_score
from cornermine.errors import UsageError
from cornermine.store.tables import with_meta

from .test_smooth import _table

NAN = np.nan


def _scale(lo, hi, plo=0.0, phi=1.0):
    return PartScale("v", "part-v-k.parquet", "k", 4, lo, hi, plo, phi, NAN, NAN, NAN, NAN)


def test_the_view_by_hand():
    part = pa.table({"eps_level": [NAN, 2.0, 4.0, 10.0],
                     "patch_eps_prime": pa.array([None, [2.0, 6.0], [4.0], [10.0]], pa.list_(pa.float32()))})
    got = view_table(part, _scale(2.0, 6.0, 2.0, 10.0), False, ["eps", "patch_eps"], False)
    # (v - 2) / (6 - 2): 0, 0.5, 2; patches (v - 2) / 8
    np.testing.assert_array_equal(got["eps"].to_numpy(zero_copy_only=False), [NAN, 0.0, 0.5, 2.0])
    assert got["patch_eps"].to_pylist() == [None, [0.0, 0.5], [0.25], [1.0]]
    clipped = view_table(part, _scale(2.0, 6.0), True, ["eps"], False)  # quantile modes: clipped to [0, 1]
    np.testing.assert_array_equal(clipped["eps"].to_numpy(zero_copy_only=False), [NAN, 0.0, 0.5, 1.0])
    flat = view_table(part, _scale(3.0, 3.0), False, ["eps"], False)  # hi == lo: nothing stands out
    np.testing.assert_array_equal(flat["eps"].to_numpy(zero_copy_only=False), [NAN, 0.0, 0.0, 0.0])


def _parts(out):
    return {p.name: p.stat().st_mtime_ns for p in (out / "corpus.parquet").glob("part-*.parquet")}


@pytest.mark.parametrize("mode", ["robust", "corpus", "video", "quantile", "robust-causal"])
def test_a_new_video_writes_its_part_alone_and_reads_as_a_full_rebuild(tmp_path, mode):
    out = tmp_path / "out"
    _table(out, "a", [NAN, 2.0, 4.0, 6.0, 3.0])
    _table(out, "b", [NAN, 10.0, 0.0, 0.0, 1.0])
    build_corpus(out, smooth=0.2, normalize=mode)
    before = _parts(out)
    _table(out, "c", [NAN, 50.0, 1.0, 2.0, 1.5])  # a new corpus maximum
    meta = build_corpus(out)
    after = _parts(out)
    kept = set(before) & set(after)
    assert len(kept) == 2 and all(before[p] == after[p] for p in kept)  # untouched
    assert len(after) == 3 and meta.n_videos == 3
    incremental = read_corpus(out)
    shutil.copytree(out, tmp_path / "cold")
    build_corpus(tmp_path / "cold", force=True)  # every part written again
    pd.testing.assert_frame_equal(incremental, read_corpus(tmp_path / "cold"))
    assert np.nanmax(incremental["eps"]) == 1.0 and len(incremental) == 15


def test_grouped_robust_rewrites_the_changed_group_only(tmp_path):
    out = tmp_path / "out"
    _table(out, "a", [NAN, 2.0, 4.0, 6.0], rel_path="day1/a.mp4")
    _table(out, "b", [NAN, 10.0, 0.0, 1.0], rel_path="day2/b.mp4")
    build_corpus(out, smooth=0.0, normalize="robust-causal", group_by="folder")
    before = _parts(out)
    _table(out, "c", [NAN, 1.0, 3.0, 2.0], rel_path="day2/a0.mp4")  # first of day2: b's past changes
    build_corpus(out)
    after = _parts(out)
    assert len(set(before) & set(after)) == 1  # day1's part kept; both of day2 written
    shutil.copytree(out, tmp_path / "cold")
    build_corpus(tmp_path / "cold", force=True)
    pd.testing.assert_frame_equal(read_corpus(out), read_corpus(tmp_path / "cold"))


def test_an_unchanged_build_writes_nothing(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0])
    build_corpus(tmp_path)
    side = tmp_path / "corpus.parquet" / "_corpus.parquet"
    stamp = (side.stat().st_mtime_ns, _parts(tmp_path))
    build_corpus(tmp_path)
    assert (side.stat().st_mtime_ns, _parts(tmp_path)) == stamp


def test_a_part_deleted_by_hand_is_written_again_by_the_next_build(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0])
    _table(tmp_path, "b", [NAN, 1.0, 8.0])
    build_corpus(tmp_path)
    good = read_corpus(tmp_path)
    victim = sorted(_parts(tmp_path))[0]
    (tmp_path / "corpus.parquet" / victim).unlink()
    build_corpus(tmp_path)  # nothing else changed
    assert victim in _parts(tmp_path) and len(_parts(tmp_path)) == 2
    pd.testing.assert_frame_equal(read_corpus(tmp_path), good)


def test_a_single_corpus_file_reads_and_migrates_in_place(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [NAN, 10.0, 0.0, 0.0])
    build_corpus(tmp_path, normalize="corpus", smooth=0.0)
    parts = read_corpus(tmp_path)
    meta = stored_meta(tmp_path)
    # the layout of cornermine <= 0.2: one file, eps stored, the metadata in its footer
    legacy = pa.Table.from_pandas(parts, preserve_index=False)
    folder = tmp_path / "corpus.parquet"
    shutil.rmtree(folder)
    pq.write_table(legacy.replace_schema_metadata(with_meta(legacy.schema, meta.to_dict()).metadata), folder)
    pd.testing.assert_frame_equal(read_corpus(tmp_path), parts)
    assert top_frames(tmp_path, 1, score="eps")[0]["eps"] == 1.0
    build_corpus(tmp_path, force=True)  # the next build writes parts
    assert folder.is_dir() and len(_parts(tmp_path)) == 2
    pd.testing.assert_frame_equal(read_corpus(tmp_path), parts)


def test_a_build_killed_between_its_renames_finds_the_corpus_again(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0])
    build_corpus(tmp_path, normalize="video", smooth=0.0)
    (tmp_path / "corpus.parquet").rename(tmp_path / ".corpus.old")  # the old one aside, the new not in
    meta = build_corpus(tmp_path)
    assert meta.normalize == "video" and not (tmp_path / ".corpus.old").exists()
    assert read_corpus(tmp_path)["eps"].max() == 1.0


def test_columns_and_filters(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [NAN, 10.0, 0.0, 0.0])
    build_corpus(tmp_path, normalize="corpus", smooth=0.0)
    whole = read_corpus(tmp_path)
    assert list(whole.columns) == corpus_columns(tmp_path)
    assert "eps_level" not in whole and "eps_smooth" not in whole
    # eps_ego is computed when read, per video, from the scaled eps (no smoothing here) and ego_stop
    for _, g in whole.groupby("video_id"):
        np.testing.assert_array_equal(g["eps_ego"], ego_score(g["eps"].to_numpy(), g["ego_stop"].to_numpy()))
    hot = read_corpus(tmp_path, columns=["video_id", "frame", "eps"], filters=[("eps", ">=", 0.4)])
    expected = whole.loc[whole["eps"] >= 0.4, ["video_id", "frame", "eps"]].reset_index(drop=True)
    pd.testing.assert_frame_equal(hot, expected)
    one = whole["video_id"].iloc[-1]
    assert set(read_corpus(tmp_path, ["video_id"], [("video_id", "==", one)])["video_id"]) == {one}
    with pytest.raises(UsageError, match="no column nope"):
        read_corpus(tmp_path, ["nope"])


def test_the_frames_of_ranges_read_only_their_videos(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [NAN, 10.0, 0.0, 0.0])
    build_corpus(tmp_path, normalize="corpus", smooth=0.0)
    whole = read_corpus(tmp_path)
    b = whole["video_id"].iloc[-1]
    a = whole["video_id"].iloc[0]
    folder = tmp_path / "corpus.parquet"
    side = pq.read_table(folder / "_corpus.parquet").to_pandas()
    (folder / side.loc[side["video_id"] == a, "part"].item()).unlink()  # never read
    patches, scores = frame_patches(tmp_path, {b: [(1, 1), (3, 5)]}, "eps")
    assert scores == {(b, 1): 1.0, (b, 3): 0.0}  # patch eps' 10 and 0 over [0, 10]
    assert patches[(b, 1)].tolist() == [1.0] and patches[(b, 3)].tolist() == [0.0]
    assert frame_objects(tmp_path, {b: [(0, 3)]}) == {}  # no tracked objects stored


def test_top_frames_reads_the_parts_that_can_win(tmp_path):
    _table(tmp_path, "a", [NAN, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [NAN, 10.0, 0.0, 0.0])
    build_corpus(tmp_path, normalize="corpus", smooth=0.0)
    folder = tmp_path / "corpus.parquet"
    side = pq.read_table(folder / "_corpus.parquet").to_pandas()
    loser = side.loc[side["eps_level_max"].idxmin(), "part"]
    (folder / loser).unlink()  # a's part: its bound (6 -> 0.6) cannot beat b's peak (1.0)
    top = top_frames(tmp_path, 1, score="eps")
    assert top[0]["eps"] == 1.0 and top[0]["frame"] == 1
