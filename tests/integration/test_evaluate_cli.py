"""``cornermine evaluate`` end to end: scan generated videos, label them, evaluate."""

import json

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import corpus_columns, read_corpus, stored_meta

from ..conftest import private_copy

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
FPS = 25.0
EVENT = (30, 37)  # frames showing the inserted square, both included


def make_video(path, n=56, event=EVENT, seed=0):
    """A slowly panning noise texture; a bright square appears during ``event``."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (96, 400), dtype=np.uint8), (0, 0), 3)
    tex = cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (160, 96))
    for f in range(n):
        g = tex[:, 2 * f:2 * f + 160].copy()
        if event[0] <= f <= event[1]:
            x = 40 + 9 * ((f * 7) % 5)
            g[55:85, x:x + 30] = 255
        vw.write(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR))
    vw.release()


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    (root / "drives" / "seq").mkdir(parents=True)
    make_video(root / "drives" / "a.mp4", seed=1)
    make_video(root / "drives" / "b.mp4", seed=2, event=(40, 45))
    out = root / "out"
    r = runner.invoke(app, ["scan", str(root / "drives"), "--out", str(out), "--segmenter", "none",
                            "--size", "128x64", "--quiet"])
    assert r.exit_code == 0, r.output
    return root, out


@pytest.fixture
def scanned_copy(scanned, tmp_path):
    """``scanned`` with its OUT copied, for a test that renormalises it."""
    root, out = scanned
    return root, private_copy(out, tmp_path / "out")


def labels_file(root, text, name="labels.csv"):
    p = root / name
    p.write_text(text)
    return p


def evaluate(*args):
    return runner.invoke(app, ["evaluate", *map(str, args)])


def test_intervals_json_report(scanned):
    root, out = scanned
    lab = labels_file(root, f"path,start,end,unit\ndrives/a.mp4,{EVENT[0]},{EVENT[1] + 1},frames\n"
                            "b.mp4,1.6,1.84,seconds\n")
    r = evaluate(out, "--labels", lab, "--json", "--theta", "0.2", "--top", "2", "--min-gap", "0.5")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert {"auc", "ap", "n_frames", "n_positive", "normalize"} <= set(rep)
    # the defaults: eps' of the occlusion-aware prediction with the exposure change removed,
    # smoothed 0.12 s, robust per video
    assert rep["normalize"] == "robust" and rep["score"] == "eps_smooth" and rep["smooth_s"] == 0.12
    assert rep["eps_source"] == "eps_prime_splat" and len(rep["not_the_papers"]) == 3
    assert rep["n_frames"] == 2 * (56 - 8) and rep["n_excluded_null"] == 16
    assert rep["n_positive"] == 9 + 7  # frames 30..38 of a; 1.60..1.84 s = frames 40..46 of b
    assert rep["auc"] > 0.9 and 0 < rep["ap"] <= 1
    assert rep["n_events"] == 2 and rep["event_recall"] == 1.0
    assert rep["top"] == rep["event_top"] == 2 and rep["min_gap_s"] == 0.5
    assert rep["events_recalled"] == 2 and 0 < rep["event_precision"] <= 1
    assert rep["best_frame_videos"] == 2 and rep["best_frame_share"] == rep["best_frame_hits"] / 2
    assert 0 <= rep["far"] <= 1 and 0 <= rep["frr"] <= 1


def test_event_view_without_top_takes_k_from_the_labels(scanned):
    """Without --top the top-k events have k = the labelled events, spaced by --min-gap; the
    best frame of each labelled video is that of its stored eps' (per-video min-max keeps the
    order within a video), for the main score and its ablation row alike."""
    root, out = scanned
    lab = labels_file(root, f"path,start,end,unit\na.mp4,{EVENT[0]},{EVENT[1] + 1},frames\n"
                            "b.mp4,40,46,frames\n")
    flags = ["--labels", lab, "--normalize", "video", "--smooth", "0", "--eps-source", "eps_prime",
             "--min-gap", "0.5", "--ablate"]
    r = evaluate(out, *flags, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["top"] is None and rep["event_top"] == rep["n_events"] == 2 and rep["min_gap_s"] == 0.5
    df = read_corpus(out, columns=["path", "frame", "eps_prime"]).dropna()
    best = {p.split("/")[-1]: int(g.loc[g["eps_prime"].idxmax(), "frame"]) for p, g in df.groupby("path")}
    hits = int(EVENT[0] <= best["a.mp4"] <= EVENT[1] + 1) + int(40 <= best["b.mp4"] <= 46)
    assert (rep["best_frame_hits"], rep["best_frame_videos"]) == (hits, 2)
    row = next(a for a in rep["ablation"] if a["column"] == "eps_prime" and a["smooth_s"] == 0)
    assert (row["best_frame_hits"], row["best_frame_videos"]) == (hits, 2)
    assert (row["events_recalled"], row["event_precision"]) == (rep["events_recalled"], rep["event_precision"])
    assert all(a["best_frame_videos"] == 2 and a["event_recall"] is not None for a in rep["ablation"])
    # the same as --top 2 given
    given = json.loads(evaluate(out, *flags, "--top", "2", "--json").stdout)
    assert given["top"] == 2
    assert {k: given[k] for k in ("events_recalled", "event_precision", "best_frame_hits")} == \
           {k: rep[k] for k in ("events_recalled", "event_precision", "best_frame_hits")}
    text = evaluate(out, *flags).output
    assert "top 2 (k = labelled events), min gap 0.5 s: recall" in text
    assert f"best frame in an event: {hits} of 2 videos" in text
    assert "recall@2" in text and "prec@2" in text and f"{hits}/2" in text


def test_theta_matches_the_corpus_eps(scanned):
    """theta at the target FAR, applied to corpus eps with export's `score > theta`, gives
    the reported FAR: evaluate scores the frames exactly as export selects them."""
    root, out = scanned
    lab = labels_file(root, f"path,start,end,unit\na.mp4,{EVENT[0]},{EVENT[1] + 1},frames\n")
    rep = json.loads(evaluate(out, "--labels", lab, "--json", "--target-far", "0.1").output)
    score = rep["score"]  # eps_smooth by default, as export --score auto selects
    df = read_corpus(out, columns=["path", "frame", score]).dropna()
    pos = df["path"].str.endswith("a.mp4") & df["frame"].between(EVENT[0], EVENT[1] + 1)
    theta = rep["at_target_far"]["theta"]
    assert (df.loc[~pos, score] > theta).mean() == pytest.approx(rep["at_target_far"]["far"])
    assert rep["at_target_far"]["far"] <= 0.1
    assert (df.loc[pos, score] <= theta).mean() == pytest.approx(rep["at_target_far"]["frr"])


def test_per_frame_labels_ablate_smooth_video_and_plots(scanned):
    root, out = scanned
    rows = [("a.mp4", f, int(EVENT[0] <= f <= EVENT[1] + 1)) for f in range(56)]
    p = root / "frames.parquet"
    pd.DataFrame(rows, columns=["path", "frame", "label"]).to_parquet(p)
    r = evaluate(out, "--labels", p, "--ablate", "--normalize", "video", "--smooth", "0.2",
                 "--plot", root / "plots", "--only-labelled")
    assert r.exit_code == 0, r.output
    assert "normalize: video" in r.output and "score: eps_smooth" in r.output
    for name in ("D_MSE [mse]", "D_MSE, blurred [mse_blur]", "mask only [sse_rel]",
                 "mask + blur [sse_rel_blur]", "mask + row weight [eps_prime_noblur]",
                 "full eps (mask + row weight + blur) [eps_prime]",
                 "full eps, exposure change removed [eps_prime_exposure]", "full eps, smoothed 0.2 s"):
        assert name in r.output
    assert "48 evaluated in 1 video(s)" in r.output
    pngs = sorted(x.name for x in (root / "plots").glob("*.png"))
    assert (root / "plots/.cornermine").exists()  # a scan of root never mines the plots
    assert pngs[0] == "roc.png" and len(pngs) == 2 and pngs[1].startswith("timeline_00_")
    assert all(cv2.imread(str(root / "plots" / n)) is not None for n in pngs)


def test_normalize_smooth_adds_eps_smooth(scanned_copy):
    root, out = scanned_copy
    r = runner.invoke(app, ["normalize", str(out), "--smooth", "0.3"])
    assert r.exit_code == 0, r.output
    assert "eps_smooth over 0.3 s" in r.output
    t = read_corpus(out, columns=["eps", "eps_smooth"]).dropna()
    assert t["eps_smooth"].max() == pytest.approx(1.0) and t["eps_smooth"].min() == pytest.approx(0.0)
    assert not np.allclose(t["eps"], t["eps_smooth"])
    r = runner.invoke(app, ["normalize", str(out), "--smooth", "0"])
    assert r.exit_code == 0 and "eps_smooth" not in corpus_columns(out)


@pytest.mark.parametrize("text, message", [
    ("path,start,end,unit\nnope.mp4,1,2,frames\n", "not in the scan: 'nope.mp4'"),
    ("path,start,end,unit\na.mp4,9,3,frames\n", "row 1 ends before it starts"),
    ("path,start,end,unit\na.mp4,1,9,frames\na.mp4,5,12,frames\n", "rows 1 and 2 overlap"),
    ("path,start,end\na.mp4,1,9\n", "add a unit column or pass --unit"),
    ("path,start,end,unit\na.mp4,100,120,frames\n", "after the video's last frame"),
])
def test_malformed_labels_give_one_line_errors(scanned, text, message):
    root, out = scanned
    r = evaluate(out, "--labels", labels_file(root, text, "bad.csv"))
    assert r.exit_code == 2  # a label problem is a bad input value, like a bad flag
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cornermine: error: ") and message in lines[0]


def test_bad_flags_and_missing_scan(scanned, tmp_path):
    root, out = scanned
    lab = labels_file(root, "path,start,end,unit\na.mp4,30,38,frames\n")
    assert evaluate(out, "--labels", lab, "--target-far", "1.5").exit_code == 2
    assert evaluate(out, "--labels", lab, "--normalize", "frame").exit_code == 2
    assert evaluate(out, "--labels", tmp_path / "none.csv").exit_code == 2
    r = evaluate(tmp_path, "--labels", lab)
    assert r.exit_code == 2 and "run `cornermine scan` first" in r.output  # a bad path


def test_quantile_normalisation_in_normalize_export_and_evaluate(scanned_copy, tmp_path):
    root, out = scanned_copy
    r = runner.invoke(app, ["normalize", str(out), "--normalize", "quantile", "--clip", "90"])
    assert r.exit_code == 0, r.output
    assert "per quantile; " in r.output and "90th percentile -> 1" in r.output
    meta = stored_meta(out).to_dict()
    src = meta["eps_source"]  # the column eps normalises (eps_prime_q: its percentile)
    t = read_corpus(out, columns=[src, "eps"]).dropna()
    q = np.percentile(t[src], 90)
    assert meta["normalize"] == "quantile" and meta["clip"] == 90 and meta["eps_prime_q"] == pytest.approx(q)
    lo = t[src].min()
    assert np.allclose(t["eps"], np.clip((t[src] - lo) / (q - lo), 0, 1))
    assert (t["eps"] == 1.0).sum() == (t[src] >= q).sum() >= 9
    r = runner.invoke(app, ["export", str(out), "--top", "1", "--dest", str(tmp_path / "x"), "--dry-run"])
    assert r.exit_code == 0 and "normalised per quantile (90th percentile)" in r.output
    lab = labels_file(root, f"path,start,end,unit\na.mp4,{EVENT[0]},{EVENT[1]},frames\n")
    r = evaluate(out, "--labels", lab, "--json", "--normalize", "video-quantile", "--clip", "95")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["normalize"] == "video-quantile (95th percentile)"
    r = runner.invoke(app, ["normalize", str(out), "--normalize", "video-quantile"])
    assert r.exit_code == 0 and "90th percentile" in r.output  # --clip kept from last time
    videos = stored_meta(out).to_dict()["videos"]
    assert all("eps_prime_q" in v for v in videos)
    bad = runner.invoke(app, ["normalize", str(out), "--normalize", "corpus", "--clip", "90"])
    assert bad.exit_code == 2 and "--clip needs --normalize quantile" in bad.output
    assert runner.invoke(app, ["normalize", str(out), "--normalize", "corpus"]).exit_code == 0


def test_evaluate_reads_the_reports_review_csv(scanned):
    root, out = scanned
    meta = stored_meta(out).to_dict()
    vid = {v["rel_path"].split("/")[-1]: v["video_id"] for v in meta["videos"]}
    review = labels_file(root, "video_id,path,rank,peak_frame,start_frame,end_frame,start_s,end_s,"
                               "eps_peak,verdict,note\n"
                               f"{vid['a.mp4']},drives/a.mp4,1,33,{EVENT[0]},{EVENT[1]},1.2,1.48,1.0,accept,\n"
                               f"{vid['b.mp4']},drives/b.mp4,2,20,18,22,0.72,0.88,0.3,reject,\"flicker, no object\"\n",
                         "review.csv")
    r = evaluate(out, "--labels", review, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["labels"]["form"] == "intervals" and rep["n_positive"] == EVENT[1] - EVENT[0] + 1
    assert rep["auc"] > 0.5
