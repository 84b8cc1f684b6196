"""The event view of the synthetic bench's tables (bench/corner_tables.py), on hand-made arrays."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cornermine.corpus.events import Selection

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def ct():
    spec = importlib.util.spec_from_file_location("corner_tables", BENCH / "corner_tables.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)
    spec.loader.exec_module(mod)
    return mod


# Two clips of 8 frames at 1 fps. Clip a: a "fall" at 1..2 and a "relevant" at 5..6;
# clip b: a "relevant" at 3..4. Everything else is background or a negative kind.
VIDEO = np.array(["a"] * 8 + ["b"] * 8, dtype=object)
FRAMES = np.tile(np.arange(8), 2)
TIMES = FRAMES.astype(float)
KINDS = np.array(["background", "fall", "fall", "shake", "background", "relevant", "relevant", "background",
                  "background", "shake", "background", "relevant", "relevant", "background", "shadow", "shadow"],
                 dtype=object)
SCORES = np.array([np.nan, 0.6, 0.2, 0.5, 0.1, 0.4, 0.9, 0.0,     # a: best 6 (relevant); fall peaks 0.6 > 0.5
                   np.nan, 0.3, 0.1, 0.2, 0.25, 0.0, 0.7, 0.1])   # b: relevant peaks 0.25 < shake 0.3, shadow 0.7
POS_KINDS = ("relevant", "fall")


def test_positive_events_are_runs_of_one_kind_in_one_clip(ct):
    assert ct.positive_events(VIDEO, FRAMES, KINDS, POS_KINDS) == [
        ("a", 1, 2, "fall"), ("a", 5, 6, "relevant"), ("b", 3, 4, "relevant")]
    assert ct.positive_events(VIDEO, FRAMES, KINDS, ("relevant",)) == [("a", 5, 6, "relevant"), ("b", 3, 4, "relevant")]
    # two kinds back to back, a gap in the frames, and the clip boundary each end a run
    v = np.array(["x"] * 4 + ["y"] * 2, dtype=object)
    f = np.array([0, 1, 3, 4, 0, 1])
    k = np.array(["fall", "relevant", "relevant", "relevant", "relevant", "relevant"], dtype=object)
    assert ct.positive_events(v, f, k, POS_KINDS) == [
        ("x", 0, 0, "fall"), ("x", 1, 1, "relevant"), ("x", 3, 4, "relevant"), ("y", 0, 1, "relevant")]


def test_event_best_frame_leaves_the_clips_other_positives_out(ct):
    events = ct.positive_events(VIDEO, FRAMES, KINDS, POS_KINDS)
    positive = np.isin(KINDS, POS_KINDS)
    # a/fall: without the relevant frames 5..6, clip a's best is frame 1 (0.6 > shake 0.5): hit.
    # a/relevant: its 0.9 beats all of a: hit. b/relevant: 0.25 loses to the shadow's 0.7: miss.
    hits = ct.event_best_frame_hits(VIDEO, FRAMES, SCORES, positive, events)
    assert hits.tolist() == [True, True, False]
    # a tie with an earlier negative frame is a miss (export's top frame is the earliest)
    s = SCORES.copy()
    s[0] = 0.6  # background frame 0 of a ties with the fall's peak at frame 1
    assert ct.event_best_frame_hits(VIDEO, FRAMES, s, positive, events).tolist() == [False, True, False]


def test_event_figures_by_hand(ct):
    events = ct.positive_events(VIDEO, FRAMES, KINDS, POS_KINDS)
    fig = ct.event_figures(VIDEO, FRAMES, TIMES, SCORES, events, POS_KINDS, Selection(top=1, min_gap=1.0))
    # k = 3, min gap 1 s (no frame of 1 fps lies closer), extent 0.5: the peaks a6 0.9,
    # b6 0.7 (the shadow), a1 0.6 -> a6 in a's relevant, a1 in the fall, b6 in none
    pooled = fig["all"]
    assert pooled["n_events"] == 3 and pooled["top_k"] == 3 and pooled["n_peaks"] == 3
    assert (pooled["events_recalled"], pooled["peaks_in_event"]) == (2, 2)
    assert pooled["best_frame_hits"] == 2  # fall of a and relevant of a
    # per clip: a's best frame 6 lies in an event, b's 14 does not
    assert (pooled["clip_best_hits"], pooled["clip_best_clips"]) == (1, 2)
    assert pooled["min_gap_s"] == 1.0
    assert fig["fall"] == {"n_events": 1, "best_frame_hits": 1, "top_k": 3, "events_recalled": 1}
    assert fig["relevant"] == {"n_events": 2, "best_frame_hits": 1, "top_k": 3, "events_recalled": 1}
    # one positive kind: no per-kind figures
    rel = [e for e in events if e[3] == "relevant"]
    assert set(ct.event_figures(VIDEO, FRAMES, TIMES, SCORES, rel, ("relevant",))) == {"all"}


def _rec(seed, positive="all", negative="all", auc=0.8, **counts):
    return {"seed": seed, "normalize": "corpus", "column": "mse", "name": "D_MSE", "smooth_s": 0.0,
            "positive": positive, "negative": negative, "auc": auc, **counts}


def test_event_sums_pool_the_seeds_and_aggregate_keeps_to_pooled_positives(ct):
    counts = [{"n_events": 4, "best_frame_hits": 1, "clip_best_hits": 1, "clip_best_clips": 4, "top_k": 4,
               "events_recalled": 2, "peaks_in_event": 3, "n_peaks": 4, "min_gap_s": 0.1},
              {"n_events": 6, "best_frame_hits": 3, "clip_best_hits": 3, "clip_best_clips": 6, "top_k": 6,
               "events_recalled": 3, "peaks_in_event": 3, "n_peaks": 5, "min_gap_s": 0.1}]
    recs = [_rec(0, **counts[0]), _rec(1, **counts[1]), _rec(0, negative="shake", auc=0.6),
            _rec(0, positive="fall", auc=0.1, n_events=1, best_frame_hits=0, events_recalled=1, top_k=4),
            {k: v for k, v in _rec(2, auc=0.5).items() if k != "positive"}]  # an old record
    sums = ct.event_sums(recs)
    assert sums[("corpus", "mse", 0.0, "all")] == {"n_events": 10, "best_frame_hits": 4, "clip_best_hits": 4,
                                                   "clip_best_clips": 10, "events_recalled": 5,
                                                   "peaks_in_event": 6, "n_peaks": 9}
    shares = ct.event_shares(sums[("corpus", "mse", 0.0, "all")])
    assert shares == {"best": 0.4, "clip": 0.4, "recall": 0.5, "precision": pytest.approx(6 / 9)}
    fall = ct.event_shares(sums[("corpus", "mse", 0.0, "fall")])
    assert (fall["best"], fall["recall"]) == (0.0, 1.0) and math.isnan(fall["precision"])
    # the AUC tables see the pooled records only (the old record counts as pooled): 0.8, 0.8, 0.5
    agg = ct.aggregate(recs)
    assert agg[("corpus", "mse", 0.0, "all")][0] == pytest.approx(0.7) and agg[("corpus", "mse", 0.0, "all")][4] == 3
    assert ct.negative_kinds(recs) == ["shake"]
    text = ct.event_table(recs)
    assert "10 positive events" in text and "min gap 0.1 s" in text
    assert "0.40 / 0.40" in text and "0.50 / 0.67" in text  # best / clip; corpus recall / precision
    assert "fall: AUC / best / recall" in text and "0.100 / 0.00 / 1.00" in text
    assert "none in these records" in ct.event_table([_rec(0)])


def test_compare_settings_picks_the_fastest_within_a_hundredth(ct):
    spec = importlib.util.spec_from_file_location("compare_settings", BENCH / "compare_settings.py")
    cs = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCH))
    try:
        spec.loader.exec_module(cs)
    finally:
        sys.path.remove(str(BENCH))
    setting = ("robust", "eps", 0.0)

    def recs(seed, aucs):  # AUC per negative kind, pooled "all" last
        return [{"seed": seed, "normalize": "robust", "column": "eps", "name": "eps", "smooth_s": 0.0,
                 "positive": "all", "negative": k, "auc": a} for k, a in zip(("shake", "shadow", "all"), aucs)]

    row = cs.setting_row(recs(0, (0.8, 0.6, 0.7)) + recs(1, (0.9, 0.7, 0.8)), [0, 1], setting)
    assert row["kinds_mean"] == pytest.approx(0.75)  # (0.85 + 0.65) / 2
    assert row["kinds_sd"] == pytest.approx(np.std([0.7, 0.8], ddof=1))
    assert row["pooled"] == pytest.approx(0.75) and row["worst_kind"] == "shadow"
    assert row["worst"] == pytest.approx(0.65)
    rows = {"big": {"kinds_mean": 0.830}, "half": {"kinds_mean": 0.825}, "keyframes": {"kinds_mean": 0.815}}
    fps = {"big": 1.7, "half": 5.3, "keyframes": 7.0}
    assert cs.fastest_within(rows, fps) == "half"  # keyframes lose 0.015
    assert cs.fastest_within(rows, fps, tolerance=0.02) == "keyframes"
    assert cs.fastest_within(rows, {}) is None
