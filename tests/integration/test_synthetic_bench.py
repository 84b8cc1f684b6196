"""The synthetic corner-case benchmark, end to end at a tiny size (no segmenter)."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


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
    bench, res, work = tiny
    ct, cs = bench.ct, bench.cs
    recs = res.records
    assert {r["negative"] for r in recs} >= set(cs.NEGATIVE_KINDS) | {"background", "all"}
    # every score evaluate --ablate knows is stored by a current scan, so every one is a row
    assert {r["column"] for r in recs} == {c for _, c in ct.ABLATIONS}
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
    bench, res, work = tiny
    inserted = list(csv.DictReader(open(work / "inserted.csv")))
    assert len({r["path"] for r in inserted}) == 4
    per_clip = {}
    for r in inserted:
        per_clip.setdefault(r["path"], []).append(r["kind"])
    assert all(sorted(k) == sorted(set(k)) and "relevant" in k for k in per_clip.values())
    assert "wiper" in per_clip["synth-hood.mp4"] and "wiper" not in per_clip["synth-clean-day.mp4"]
    labels = list(csv.DictReader(open(work / "labels.csv")))
    rel = [r for r in inserted if r["kind"] == "relevant"]
    assert [(r["path"], int(r["start"]), int(r["end"])) for r in labels] == \
           [(r["path"], int(r["start"]), int(r["end"]) + 1) for r in rel]
    # events never overlap: the frame after each belongs to no other event
    for clip in per_clip:
        spans = sorted((int(r["start"]), int(r["end"])) for r in inserted if r["path"] == clip)
        assert all(b[0] > a[1] + 1 for a, b in zip(spans, spans[1:]))
    a = bench.plan_clips([], 5, 8)
    assert a == bench.plan_clips([], 5, 8) != bench.plan_clips([], 6, 8)


def test_unpredictable_object_outscores_constant_velocity(tiny):
    """The erratic, suddenly appearing car carries more error than the car crossing
    at constant velocity, which the flow predictor predicts: within clips and pooled."""
    import pandas as pd

    bench, res, work = tiny
    df = pd.read_parquet(work / "out" / "corpus.parquet", columns=["path", "frame", "eps_prime"])
    df["clip"] = [Path(p).name for p in df["path"]]
    wins = 0
    for clip, g in df.groupby("clip"):
        g = g.set_index("frame")["eps_prime"]
        med = {e["kind"]: g.loc[e["start"]:e["end"] + 1].median() for e in res.events if e["clip"] == clip}
        wins += med["relevant"] > med["constvel"]
    assert wins >= 3
    by = {(r["normalize"], r["column"], r["smooth_s"], r["negative"]): r["auc"] for r in res.records}
    assert by[("corpus", "eps_prime", 0.0, "constvel")] > 0.6


def test_exposure_change_is_really_inserted(tiny):
    bench, res, work = tiny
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
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "D_MSE" in r.stdout and "segmenter none" in r.stdout and "2 real" in r.stdout
    assert (tmp_path / "w" / "seed0" / "labels.csv").exists()
    assert (tmp_path / "w" / "tables.txt").read_text().strip() == r.stdout.strip()
    again = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"), "--seeds", "0",
                            "--windows", "0", "--work", str(tmp_path / "w"), "--rescore"],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert again.stdout.split("machine:")[0] == r.stdout.split("machine:")[0]  # same scans, same tables
    missing = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"), "--seeds", "1",
                              "--work", str(tmp_path / "w"), "--rescore"], capture_output=True, text=True)
    assert missing.returncode == 2 and "no earlier run of seed(s) [1]" in missing.stderr


def test_robust_per_source_groups_the_stretches_of_a_real_video(tiny):
    bench, res, work = tiny
    ct = bench.ct
    assert ct.clip_source("solidWhiteRight_c1.mp4") == "solidWhiteRight"
    assert ct.clip_source("synth-hood.mp4") == "synth-hood"
    # here every source is one synthetic camera, one clip: per source is per clip
    by = {(r["normalize"], r["column"], r["smooth_s"], r["negative"]): r["auc"] for r in res.records}
    pairs = [(a, by[(ct.SOURCE_MODE, *k[1:])]) for k, a in by.items() if k[0] == "robust"]
    assert pairs and all(a == b or (a != a and b != b) for a, b in pairs)


def test_event_view_beside_the_auc_and_several_positive_kinds(tiny):
    bench, res, work = tiny
    ct = bench.ct
    n_rel = sum(e["kind"] == "relevant" for e in res.events)
    pooled = [r for r in res.records if r["negative"] == "all" and r["positive"] == "all"]
    assert pooled and all(r["n_events"] == r["top_k"] == n_rel == 4 for r in pooled)
    assert all(0 <= r["best_frame_hits"] <= 4 and r["clip_best_clips"] == 4 and r["n_peaks"] == 4
               for r in pooled)
    # one positive event per clip: the event's best frame is its clip's
    assert all(r["best_frame_hits"] == r["clip_best_hits"] for r in pooled)
    assert "event view (4 positive events" in ct.event_table(res.records)
    # the crossings at constant velocity counted as a second positive kind
    events = [bench.Inserted(**e) for e in res.events]
    n_cv = sum(e.kind == "constvel" for e in events)
    recs = ct.auc_records(work / "out", lambda c, f: bench.frame_kinds(c, f, events), 3, modes=("video",),
                          windows=(0.0,), positive_kinds=("relevant", "constvel"))
    assert {r["positive"] for r in recs} == {"all", "relevant", "constvel"}
    assert "constvel" not in {r["negative"] for r in recs}
    by = {(r["column"], r["positive"], r["negative"]): r for r in recs}
    for col in {r["column"] for r in recs}:
        both, rel, cv = (by[(col, k, "all")] for k in ("all", "relevant", "constvel"))
        assert both["n_events"] == both["top_k"] == rel["n_events"] + cv["n_events"] == n_rel + n_cv
        for count in ("best_frame_hits", "events_recalled"):
            assert both[count] == rel[count] + cv[count]
        assert 0 <= rel["auc"] <= 1 and 0 <= cv["auc"] <= 1
    text = ct.event_table(recs, markdown=True)
    assert "constvel: AUC / best / recall" in text and "| video: recall / precision |" in text
