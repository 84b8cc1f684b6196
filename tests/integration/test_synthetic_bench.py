"""The synthetic corner-case benchmark, end to end at a tiny size (no segmenter)."""

import csv
import importlib.util
import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cornermine.corpus.read import read_corpus

pytestmark = pytest.mark.slow  # every test here scans video end to end

REPO = Path(__file__).resolve().parents[2]


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def load_bench():
    spec = importlib.util.spec_from_file_location("synthetic_corner_cases",
                                                  REPO / "bench" / "synthetic_corner_cases.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One seed over four synthetic cameras (one with a hood) at 160x90, scored at 128x64."""
    bench = load_bench()
    work = tmp_path_factory.mktemp("bench")
    res = bench.run_benchmark([], work, seed=3, segmenter="none", synth_size=(160, 90),
                              size=(128, 64), seg_size=(128, 64), cutout=None,
                              cameras=bench.cs.CAMERAS[:4], windows=(0.0, 0.12))
    return bench, res, work


def test_table_has_every_kind_score_and_mode(tiny):
    bench, res, _work = tiny
    ct, cs = bench.ct, bench.cs
    recs = res.records
    assert {r["negative"] for r in recs} >= set(cs.NEGATIVE_KINDS) | {"background", "all", cs.CONTEXT_KIND}
    assert not {r["negative"] for r in recs} & set(cs.POSITIVE_KINDS)  # every positive kind is positive
    # every score evaluate --ablate knows is stored by a current scan, so every one is a row,
    # except the cues that need a segmenter (this tiny run has none)
    needs_segmenter = {"sem_js", "obj_max", "obj_sum", "feat_err"}
    assert {r["column"] for r in recs} == {c for _, c in ct.ABLATIONS} - needs_segmenter
    assert "mse" in {r["column"] for r in recs}
    assert {r["normalize"] for r in recs} == set(ct.NORMALIZE_MODES)
    assert {r["smooth_s"] for r in recs} == {0.0, 0.12}
    aucs = [r["auc"] for r in recs if r["auc"] == r["auc"]]
    assert aucs and all(0.0 <= a <= 1.0 for a in aucs)
    text = bench.format_results([res])
    for k in cs.NEGATIVE_KINDS:
        assert f"vs {k}" in text
    assert "D_MSE" in text and "machine:" in text and "normalize robust" in text


def test_labels_and_events(tiny):
    bench, _res, work = tiny
    inserted = read_csv(work / "inserted.csv")
    assert len({r["path"] for r in inserted}) == 4
    per_clip = {}
    for r in inserted:
        per_clip.setdefault(r["path"], []).append(r["kind"])
    assert all(sorted(k) == sorted(set(k)) and "relevant" in k for k in per_clip.values())
    assert "wiper" in per_clip["synth-hood.mp4"] and "wiper" not in per_clip["synth-clean-day.mp4"]
    labels = read_csv(work / "labels.csv")
    pos = [r for r in inserted if r["kind"] in bench.cs.POSITIVE_KINDS]
    assert {r["kind"] for r in pos} == set(bench.cs.POSITIVE_KINDS)
    assert all(r["label_start"] == r["label_end"] == "" for r in inserted if r not in pos)
    assert [(r["path"], int(r["start"]), int(r["end"])) for r in labels] == \
           [(r["path"], int(r["label_start"]), int(r["label_end"])) for r in pos]
    for r in pos:  # relevant: from its first frame to the one after; a behaviour: from its onset
        start, end, ls, le = (int(r[k]) for k in ("start", "end", "label_start", "label_end"))
        if r["kind"] == "relevant":
            assert (ls, le) == (start, end + 1)
        else:
            assert start < ls <= le <= end and le - ls + 1 > bench.cs.LABEL_AFTER
    # each behaviour kind goes to BEHAVIOUR_REPS of the cameras, at most once to each
    counts = {k: sum(r["kind"] == k for r in inserted) for k in bench.cs.BEHAVIOUR_KINDS}
    assert counts == dict.fromkeys(bench.cs.BEHAVIOUR_KINDS, bench.BEHAVIOUR_REPS)
    # events never overlap: the frame after each belongs to no other event
    for clip in per_clip:
        spans = sorted((int(r["start"]), int(r["end"])) for r in inserted if r["path"] == clip)
        assert all(b[0] > a[1] + 1 for a, b in itertools.pairwise(spans))
    a = bench.plan_clips([], 5, 8)
    assert a == bench.plan_clips([], 5, 8) != bench.plan_clips([], 6, 8)


def test_unpredictable_object_outscores_constant_velocity(tiny):
    """The erratic, suddenly appearing car carries more error than the car crossing
    at constant velocity, which the flow predictor predicts: within clips and pooled."""

    bench, res, work = tiny
    df = read_corpus(work / "out", columns=["path", "frame", "eps_prime"])
    df["clip"] = [Path(p).name for p in df["path"]]
    wins = 0
    for clip, g in df.groupby("clip"):
        g = g.set_index("frame")["eps_prime"]
        med = {e["kind"]: g.loc[e["start"]:e["end"] + 1].median() for e in res.events if e["clip"] == clip}
        wins += med["relevant"] > med["constvel"]
    assert wins >= 3
    # pooled (corpus normalisation is one min-max over all: the AUC of the raw scores); the
    # tables pool every positive kind, so the relevant frames are taken apart here
    from cornermine.evaluation.metrics import roc_auc

    events = [bench.Inserted(**e) for e in res.events]
    kinds = bench.frame_kinds(df["clip"].to_numpy(), df["frame"].to_numpy(), events)
    sel = np.isin(kinds, ["relevant", "constvel"]) & np.isfinite(df["eps_prime"].to_numpy())
    assert roc_auc(df["eps_prime"].to_numpy()[sel], kinds[sel] == "relevant") > 0.6


def test_behaviours_are_rendered_where_planned(tiny):
    """In the written clips, every frame of every behaviour event differs from the same
    frame without the event's objects inside their pixels, and hardly outside them."""
    import cv2

    bench, _res, work = tiny
    sprites = bench.load_sprites(None, [])
    specs = bench.plan_clips([], 3, 8, bench.cs.CAMERAS[:4])
    checked = set()
    for i, spec in enumerate(specs):
        frames, _, _wh, _, hood, plan, rng = bench.clip_plan(spec, sprites, (160, 90), 3, i)
        bare = bench.cs.FramePlan()
        cap = cv2.VideoCapture(str(work / "clips" / spec.name))
        for f, rgb in enumerate(frames):
            video = cv2.cvtColor(cap.read()[1], cv2.COLOR_BGR2RGB).astype(np.float32)
            without = bench.cs.compose(rgb, f, bare, plan.ahead[f], hood, 0.0, rng).astype(np.float32)
            for k, ev in enumerate(spec.events):
                if ev.kind not in bench.cs.BEHAVIOUR_KINDS or not ev.start <= f <= ev.end:
                    continue
                mask = bench.event_mask(plan, f, k, (90, 160), hood)
                if mask.sum() < 6:  # the far, fading-in cyclist of an overtake; or behind the hood
                    whole = bench.event_mask(plan, f, k, (90, 160))
                    assert (ev.kind == "overtake" and f < ev.start + 4) or whole.sum() > mask.sum(), (ev, f)
                    continue
                diff = np.abs(video - without).mean(axis=2)
                assert diff[mask].mean() > diff[~mask].mean() + 10, (spec.name, ev, f)
                checked.add(ev.kind)
    assert checked == set(bench.cs.BEHAVIOUR_KINDS)


def test_exposure_change_is_really_inserted(tiny):
    _bench, res, work = tiny
    import cv2

    ev = next(e for e in res.events if e["kind"] == "exposure" and e["clip"] == "synth-clean-day.mp4")
    cap = cv2.VideoCapture(str(work / "clips" / ev["clip"]))
    frames = [cap.read()[1].astype(float) for _ in range(ev["end"] + 2)]
    before, during, after = frames[ev["start"] - 1], frames[ev["end"]], frames[ev["end"] + 1]
    assert abs(during.mean() - before.mean()) > 10 > abs(after.mean() - before.mean())


def test_script_on_the_real_clips(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"),
                        "--segmenter", "none", "--size", "128x64", "--seeds", "0", "--cameras", "1",
                        "--clips-per-video", "1", "--synth-size", "160x90", "--windows", "0",
                        "--work", str(tmp_path / "w")],
                       capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr
    assert "D_MSE" in r.stdout and "segmenter none" in r.stdout and "2 real" in r.stdout
    assert (tmp_path / "w" / "seed0" / "labels.csv").exists()
    assert (tmp_path / "w" / "tables.txt").read_text().strip() == r.stdout.strip()
    again = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"), "--seeds", "0",
                            "--windows", "0", "--work", str(tmp_path / "w"), "--rescore"],
                           capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0, again.stderr
    assert again.stdout.split("machine:")[0] == r.stdout.split("machine:")[0]  # same scans, same tables
    missing = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"), "--seeds", "1",
                              "--work", str(tmp_path / "w"), "--rescore"], capture_output=True, text=True,
                             check=False)
    assert missing.returncode == 2 and "no earlier run of seed(s) [1]" in missing.stderr


def test_robust_per_source_groups_the_stretches_of_a_real_video(tiny):
    bench, res, _work = tiny
    ct = bench.ct
    assert ct.clip_source("solidWhiteRight_c1.mp4") == "solidWhiteRight"
    assert ct.clip_source("synth-hood.mp4") == "synth-hood"
    # here every source is one synthetic camera, one clip: per source is per clip
    by = {(r["normalize"], r["column"], r["smooth_s"], r["negative"]): r["auc"] for r in res.records}
    pairs = [(a, by[(ct.SOURCE_MODE, *k[1:])]) for k, a in by.items() if k[0] == "robust"]
    assert pairs and all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in pairs)


def test_event_view_beside_the_auc_and_several_positive_kinds(tiny):
    bench, res, work = tiny
    ct, cs = bench.ct, bench.cs
    positives = [e for e in res.events if e["kind"] in cs.POSITIVE_KINDS]
    n_clips = len({e["clip"] for e in positives})
    pooled = [r for r in res.records if r["negative"] == "all" and r["positive"] == "all"]
    assert pooled and all(r["n_events"] == r["top_k"] == len(positives) for r in pooled)
    assert all(0 <= r["best_frame_hits"] <= len(positives) and r["clip_best_clips"] == n_clips
               for r in pooled)
    assert f"event view ({len(positives)} positive events" in ct.event_table(res.records)
    # per positive kind: its own AUC against all negatives, and counts that add up to the pool
    kinds = {e["kind"] for e in positives}
    assert len(kinds) > 1
    by = {(r["normalize"], r["column"], r["smooth_s"], r["positive"], r["negative"]): r
          for r in res.records}
    for (mode, col, smooth, pos, neg), both in by.items():
        if pos != "all" or neg != "all":
            continue
        per = [by[(mode, col, smooth, k, "all")] for k in kinds]
        assert both["n_events"] == sum(r["n_events"] for r in per)
        for count in ("best_frame_hits", "events_recalled"):
            assert both[count] == sum(r[count] for r in per)
        assert all(0 <= r["auc"] <= 1 for r in per)
    text = ct.event_table(res.records, markdown=True)
    assert "| video: recall / precision |" in text
    assert any(f"{k}: AUC / best / recall" in text for k in kinds)
