"""Per-group normalisation (--group-by): parsing, keys, and the arithmetic, by hand."""

import numpy as np
import pytest

from cornermine.corpus import extremes as group_corpus
from cornermine.corpus.build import build_corpus
from cornermine.corpus.groups import (
    GroupBy,
    causal_standardize_after,
    check_group_by,
    parse_group_by,
    streaming_center_scale,
)
from cornermine.corpus.modes import normalize_by_group, normalize_name, not_the_papers
from cornermine.corpus.read import read_corpus
from cornermine.errors import UsageError
from cornermine.score import causal_robust_standardize, robust_center_scale

from .test_smooth import _table

S = 1.4826  # MAD -> sigma


def test_spellings_round_trip():
    for text in ("video", "folder", "depth:2", "regex:^archive/([^/]+)/", "regex:cam\\d+"):
        assert str(parse_group_by(text)) == text
    assert parse_group_by(" Folder ") == GroupBy("folder")
    assert parse_group_by("regex:a:b").pattern == "a:b"  # only the first colon separates


@pytest.mark.parametrize("text, words", [
    ("depth:0", "N >= 1"), ("depth:x", "N >= 1"), ("depth:-1", "N >= 1"), ("depth", "must be one of"),
    ("regex:(", "not a valid Python regex"), ("regex:", "needs a pattern"), ("camera", "must be one of"),
    ("folder:2", "must be one of"), ("", "must be one of"),
])
def test_bad_spellings_are_one_line_usage_errors(text, words):
    with pytest.raises(UsageError, match="--group-by") as e:
        parse_group_by(text)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_group_needs_a_grouped_mode():
    assert check_group_by("folder", "robust-causal") == GroupBy("folder")
    assert check_group_by("video", "corpus") == GroupBy("video")
    with pytest.raises(UsageError, match="needs a per-group --normalize"):
        check_group_by("folder", "quantile")


def test_keys_from_rel_path():
    rel = "archive/car1/front/2024-05-01.mp4"
    assert GroupBy("video").key(rel, "id1") == "id1"
    assert GroupBy("folder").key(rel, "id1") == "archive/car1/front"
    assert GroupBy("depth", depth=2).key(rel, "id1") == "archive/car1"
    assert GroupBy("depth", depth=9).key(rel, "id1") == "archive/car1/front"  # fewer folders: all of them
    assert GroupBy("folder").key("clip.mp4", "id1") == "."  # a file given as a root has no folder
    assert parse_group_by("regex:/(front|rear)/").key(rel, "id1") == "front"  # first group
    assert parse_group_by("regex:car\\d").key(rel, "id1") == "car1"  # no group: the whole match
    fallback = parse_group_by("regex:^archive/car\\d/(rear)/|(.*)")  # the documented escape: own group
    assert fallback.key(rel, "id1") == rel
    assert fallback.key("archive/car2/rear/x.mp4", "id2") == "rear"
    with pytest.raises(UsageError, match="does not match video 'archive/car1/front/2024-05-01.mp4'"):
        parse_group_by("regex:/rear/").key(rel, "id1")


def test_robust_per_group_by_hand():
    # group A: 1 2 3 4 100 -> median 3, |dev| 2 1 0 1 97 -> MAD 1 -> sigma 1.4826
    # group B: 10 20 30 -> median 20, |dev| 10 0 10 -> MAD 10 -> sigma 14.826
    # z: A -2 -1 0 1 97, B -1 0 1 (in sigmas of 1.4826); min-max over all: (z + 2) / 99
    v = np.array([1, 2, 3, 10, np.nan, 20, 4, 100, 30], float)
    g = np.array(list("AAABBBAAB"))
    expected = np.array([0, 1, 2, 1, np.nan, 2, 3, 99, 3]) / 99
    np.testing.assert_allclose(normalize_by_group(v, g, "robust"), expected, rtol=1e-12)
    # per video (videos a1 = 1 2 3, a2 = 4 100, b = 10 20 30) ranks 3 above 4
    videos = np.array(["a1", "a1", "a1", "b", "b", "b", "a2", "a2", "b"])
    per_video = normalize_by_group(v, videos, "robust")
    assert per_video[2] > per_video[6] and expected[2] < expected[6]
    # MAD 0 falls back to 1.2533 x mean |dev| (5 5 5 9: 1.2533), all equal to 1 (7 7: z 0)
    z = normalize_by_group(np.array([5, 5, 5, 9, 7, 7.0]), np.array(list("CCCCDD")), "robust")
    np.testing.assert_allclose(z, np.array([0, 0, 0, 4 / 1.2533, 0, 0]) / (4 / 1.2533))


def test_video_modes_per_group_by_hand():
    v = np.array([1, 3, 10, 30, 5.0])
    g = np.array(list("AABBA"))
    np.testing.assert_allclose(normalize_by_group(v, g, "video"), [0, 0.5, 0, 1, 1])


def test_causal_per_group_continues_over_the_group_in_order():
    # group of two videos a = nan 1 2, b = nan 3 10, in that order: b's frames see a's past
    # b[1] = 3: past 1 2 -> median 1.5, MAD 0.5 -> (3 - 1.5) / 0.7413
    # b[2] = 10: past 1 2 3 -> median 2, MAD 1 -> 8 / 1.4826; alone, b would give 0 0
    a, b = np.array([np.nan, 1, 2.0]), np.array([np.nan, 3, 10.0])
    za, past = causal_standardize_after(np.empty(0), a)
    zb, past = causal_standardize_after(past, b)
    np.testing.assert_allclose(za, [np.nan, 0, 0])
    np.testing.assert_allclose(zb, [np.nan, 1.5 / (0.5 * S), 8 / S], rtol=1e-12)
    np.testing.assert_allclose(causal_robust_standardize(b), [np.nan, 0, 0])
    out = normalize_by_group(np.concatenate([a, b]), np.array(list("gggggg")), "robust-causal")
    np.testing.assert_allclose(out, np.concatenate([za, zb]) / (8 / S), rtol=1e-12)
    # the carried past is at most one window long
    assert len(causal_standardize_after(np.arange(10.0), np.arange(5.0), window=4)[1]) == 4


@pytest.mark.parametrize("values", [
    np.arange(1, 10.0), np.arange(1, 11.0), np.array([5, 5, 5, 9, 5.0]), np.full(7, 3.0),
    np.random.default_rng(0).lognormal(size=999),
])
def test_streaming_center_scale_is_exact(values):
    chunks = [values[:3], np.array([np.nan]), values[3:]]
    got = streaming_center_scale(lambda: iter(chunks), max_exact=4)  # forces histogram passes
    np.testing.assert_allclose(got, robust_center_scale(values), rtol=1e-12)
    assert np.isnan(streaming_center_scale(lambda: iter([np.array([np.nan])]))[0])


def test_names_say_the_grouping():
    assert normalize_name("robust", None, "folder") == "robust, grouped by folder"
    assert normalize_name("robust", None, "video") == "robust"
    assert normalize_name("corpus", None, "folder") == "corpus"  # a kept grouping that does not apply
    assert not_the_papers("eps_prime", "robust-causal", 0.0, None, "depth:2") == [
        "normalize robust-causal, grouped by depth:2 (the paper: corpus min-max)"]


def _two_cameras(tmp_path):
    """cam1/a = nan 1 2 3, cam1/b = nan 4 100, cam2/c = nan 10 20 30 (10 fps)."""
    _table(tmp_path, "a", [np.nan, 1.0, 2.0, 3.0], rel_path="arch/cam1/a.mp4")
    _table(tmp_path, "b", [np.nan, 4.0, 100.0], rel_path="arch/cam1/b.mp4")
    _table(tmp_path, "c", [np.nan, 10.0, 20.0, 30.0], rel_path="arch/cam2/c.mp4")


def _eps(out):
    t = read_corpus(out)
    return {p.rsplit("/", 1)[1]: g["eps"].to_numpy() for p, g in t.groupby("path")}


def test_corpus_grouped_by_folder_by_hand(tmp_path):
    _two_cameras(tmp_path)
    meta = build_corpus(tmp_path, normalize="robust", smooth=0.0, group_by="folder")
    # cam1 = 1 2 3 4 100 and cam2 = 10 20 30: the groups of test_robust_per_group_by_hand
    eps = _eps(tmp_path)
    np.testing.assert_allclose(eps["a.mp4"], np.array([np.nan, 0, 1, 2]) / 99, rtol=1e-12)
    np.testing.assert_allclose(eps["b.mp4"], np.array([np.nan, 3, 99]) / 99, rtol=1e-12)
    np.testing.assert_allclose(eps["c.mp4"], np.array([np.nan, 1, 2, 3]) / 99, rtol=1e-12)
    assert meta.group_by == "folder" and meta.normalize == "robust"
    assert [(g.group, g.n_videos, g.eps_prime_median, g.eps_prime_sigma) for g in meta.groups] == [
        ("arch/cam1", 2, 3.0, pytest.approx(S)), ("arch/cam2", 1, 20.0, pytest.approx(10 * S))]
    assert {v.rel_path: v.group for v in meta.videos}["arch/cam1/b.mp4"] == "arch/cam1"
    assert {v.rel_path: v.eps_prime_median for v in meta.videos}["arch/cam1/b.mp4"] == 3.0
    # the setting is kept by a rebuild that does not name it, and survives another mode
    assert build_corpus(tmp_path, force=True).group_by == "folder"
    corpus = build_corpus(tmp_path, normalize="corpus")
    assert corpus.group_by == "folder" and corpus.groups is None
    np.testing.assert_allclose(_eps(tmp_path)["b.mp4"], [np.nan, 3 / 99, 1.0])  # plain min-max 1..100
    build_corpus(tmp_path, normalize="robust")
    np.testing.assert_allclose(_eps(tmp_path)["b.mp4"], np.array([np.nan, 3, 99]) / 99, rtol=1e-12)
    # back to per video: no grouped (raw) extremes are reused as per-video standardised ones
    per_video = build_corpus(tmp_path, group_by="video")
    assert per_video.group_by == "video" and per_video.groups is None
    # per video every z is -1, 0 or +1 sigma (b = 4 100: median 52, MAD 48): range [-1, 1] / S
    np.testing.assert_allclose(_eps(tmp_path)["a.mp4"][1:], [0, 0.5, 1])
    np.testing.assert_allclose(_eps(tmp_path)["b.mp4"][1:], [0, 1])


def test_grouped_video_quantile_and_causal(tmp_path):
    _two_cameras(tmp_path)
    meta = build_corpus(tmp_path, normalize="video", smooth=0.0, group_by="depth:2")
    np.testing.assert_allclose(_eps(tmp_path)["a.mp4"][1:], np.array([0, 1, 2]) / 99)
    assert meta.groups[0].eps_prime_max == 100.0
    meta = build_corpus(tmp_path, normalize="video-quantile", clip=50)
    g1 = meta.groups[0]
    assert g1.group == "arch/cam1" and g1.eps_prime_max == 100.0 and g1.eps_prime_q == 3.0
    np.testing.assert_allclose(_eps(tmp_path)["b.mp4"][1:], [1.0, 1.0])  # 4 and 100 above the median 3
    build_corpus(tmp_path, normalize="robust-causal", smooth=0.2)
    # cam1 in corpus order: a then b -> nan 1 2 3 nan 4 100; b[1] = 4 sees 1 2 3
    z = causal_robust_standardize(np.array([np.nan, 1, 2, 3, np.nan, 4, 100.0]))
    zc = causal_robust_standardize(np.array([np.nan, 10, 20, 30.0]))
    lo, hi = min(np.nanmin(z), np.nanmin(zc)), max(np.nanmax(z), np.nanmax(zc))
    np.testing.assert_allclose(_eps(tmp_path)["b.mp4"], (z[4:] - lo) / (hi - lo), rtol=1e-12)
    assert z[5] == pytest.approx((4 - 2) / S)


def test_bad_grouping_leaves_the_corpus_as_it_was(tmp_path):
    _two_cameras(tmp_path)
    build_corpus(tmp_path)
    before = (tmp_path / "corpus.parquet" / "_corpus.parquet").read_bytes()
    with pytest.raises(UsageError, match="does not match video 'arch/cam2/c.mp4'"):
        build_corpus(tmp_path, group_by="regex:cam1")
    with pytest.raises(UsageError, match="needs a per-group --normalize"):
        build_corpus(tmp_path, normalize="corpus", group_by="folder")
    with pytest.raises(UsageError, match="N >= 1"):
        build_corpus(tmp_path, group_by="depth:0")
    assert (tmp_path / "corpus.parquet" / "_corpus.parquet").read_bytes() == before
    meta = build_corpus(tmp_path, group_by="regex:(cam\\d)")
    assert [g.group for g in meta.groups] == ["cam1", "cam2"]


def test_a_new_video_recomputes_its_group_only(tmp_path, monkeypatch):
    _two_cameras(tmp_path)
    build_corpus(tmp_path, group_by="folder")
    seen = []
    real = group_corpus.one_group

    def counting(mode, paths, *args):
        seen.append(sorted(p.name for p in paths))
        return real(mode, paths, *args)

    monkeypatch.setattr(group_corpus, "one_group", counting)
    build_corpus(tmp_path, force=True)
    assert seen == []  # nothing changed: every group from the cache
    _table(tmp_path, "d", [np.nan, 11.0, 12.0], rel_path="arch/cam2/d.mp4")
    meta = build_corpus(tmp_path)
    assert len(seen) == 1 and len(seen[0]) == 2  # cam2 only, now with two tables
    assert [g.n_videos for g in meta.groups] == [2, 2]


def test_report_label_names_the_grouping():
    from cornermine.corpus.meta import CorpusMeta
    from cornermine.report.html import normalization_label

    meta = CorpusMeta(normalize="video-quantile", clip=95, group_by="folder", eps_source="eps_prime")
    label = normalization_label(meta)
    assert label.startswith("per group, 95th percentile -> 1, clipped above, grouped by folder")
    assert "video-quantile (95th percentile), grouped by folder" in label
    assert normalization_label(CorpusMeta(normalize="corpus")) == "min-max over the corpus"


def test_large_groups_are_streamed_with_the_same_result(tmp_path, monkeypatch):
    _two_cameras(tmp_path)
    small = build_corpus(tmp_path, group_by="folder", smooth=0.2)
    eps = _eps(tmp_path)
    monkeypatch.setattr(group_corpus, "IN_MEMORY_FRAMES", 0)  # every group streamed
    big = build_corpus(tmp_path, group_by="folder", smooth=0.2, force=True, normalize="robust-causal")
    big = build_corpus(tmp_path, group_by="folder", smooth=0.2, normalize="robust")
    assert big.groups == small.groups
    for name, v in _eps(tmp_path).items():
        np.testing.assert_allclose(v, eps[name], rtol=1e-12)


def test_causal_context_values_are_only_past():
    x = np.random.default_rng(1).normal(size=40)
    x[[0, 7]] = np.nan
    for k in (0, 1, 9, 40):
        np.testing.assert_array_equal(causal_robust_standardize(x, window=6, block=5, context=k),
                                      causal_robust_standardize(x, window=6)[k:])
