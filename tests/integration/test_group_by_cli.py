"""``--group-by`` end to end: two camera folders with very different baselines.

camA holds two calm videos and one that is noisy from its first frame to its last (a
whole clip unusual *for this camera*); camB is a noisy camera whose every video is
like that. Per video, each clip is normal for itself, so camA's odd clip does not
stand out; per folder, it does, and camB's noise stays camB's baseline.
"""

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import read_corpus, stored_meta

from ..conftest import private_copy

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
N_FRAMES = 24
NOISE = {"camA/a1.mp4": 3, "camA/a2.mp4": 3, "camA/a3.mp4": 14, "camB/b1.mp4": 30, "camB/b2.mp4": 30}


def make_video(path, sigma, seed):
    """A still texture with fresh Gaussian sensor noise of ``sigma`` grey levels in every frame."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (64, 128), dtype=np.uint8), (0, 0), 2).astype(np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (128, 64))
    for _ in range(N_FRAMES):
        frame = np.clip(tex + rng.normal(0, sigma, tex.shape), 0, 255).astype(np.uint8)
        vw.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    vw.release()


def cli(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    root = tmp_path_factory.mktemp("groups")
    for i, (rel, sigma) in enumerate(NOISE.items()):
        make_video(root / "arch" / rel, sigma, seed=i)
    out = root / "out"
    r = cli("scan", root / "arch", "--out", out, "--segmenter", "none", "--predictor", "last",
            "--size", "128x64", "--smooth", "0", "--quiet")
    assert r.exit_code == 0, r.output
    (root / "labels.csv").write_text(f"path,start,end,unit\ncamA/a3.mp4,0,{N_FRAMES - 1},frames\n")
    return root, out


@pytest.fixture
def scanned_copy(scanned, tmp_path):
    """``scanned`` with its OUT copied, for a test that renormalises or rescans it."""
    root, out = scanned
    return root, private_copy(out, tmp_path / "out")


def corpus(out):
    t = read_corpus(out)
    t["rel"] = t["path"].str.split("/arch/").str[1]
    return t


def by_hand(t, source, group_of):
    """(v - median) / (1.4826 MAD) per group, then min-max over the corpus, in numpy."""
    z = np.full(len(t), np.nan)
    groups = t["rel"].map(group_of).to_numpy()
    v = t[source].to_numpy(np.float64)
    for g in set(groups):
        sel = (groups == g) & np.isfinite(v)
        med = np.median(v[sel])
        z[sel] = (v[sel] - med) / (1.4826 * np.median(np.abs(v[sel] - med)))
    return (z - np.nanmin(z)) / (np.nanmax(z) - np.nanmin(z))


def top_share(t, column, k):
    """Fraction of the k highest-scored frames that are camA/a3's."""
    top = t.dropna(subset=[column]).sort_values(column, ascending=False).head(k)
    return float((top["rel"] == "camA/a3.mp4").mean())


def test_group_by_folder_ranks_the_odd_clip_of_a_camera_first(scanned_copy):
    root, out = scanned_copy
    t = corpus(out)
    meta = stored_meta(out).to_dict()  # the scan's corpus: per video
    assert meta["group_by"] == "video" and meta["normalize"] == "robust"
    source = meta["eps_source"]
    levels = t.groupby("rel")[source].median()
    assert levels["camB/b1.mp4"] > levels["camA/a3.mp4"] > 2 * levels["camA/a1.mp4"]  # the baselines
    t = corpus(out)
    np.testing.assert_allclose(t["eps"], by_hand(t, source, lambda rel: rel), rtol=1e-9, atol=1e-12)
    k = int(t.loc[t["rel"] == "camA/a3.mp4", "eps"].notna().sum())  # a3's scored frames (after --history)
    per_video_share = top_share(t, "eps", k)
    assert per_video_share < 0.5

    r = cli("normalize", out, "--group-by", "folder")  # no rescan
    assert r.exit_code == 0, r.output
    assert "per robust, grouped by folder (2 groups)" in r.output and "not the paper's method" in r.output
    t = corpus(out)
    np.testing.assert_allclose(t["eps"], by_hand(t, source, lambda rel: rel.split("/")[0]), rtol=1e-9, atol=1e-12)
    assert top_share(t, "eps", k) == 1.0  # every top frame is the odd clip's
    st = cli("status", out)
    assert "corpus normalised robust, grouped by folder (2 groups)" in st.output, st.output
    assert json.loads(cli("status", out, "--json").output)["normalization"]["group_by"] == "folder"

    grouped = json.loads(cli("evaluate", out, "--labels", root / "labels.csv", "--smooth", "0", "--json").output)
    per_video = json.loads(cli("evaluate", out, "--labels", root / "labels.csv", "--smooth", "0",
                               "--group-by", "video", "--json").output)
    assert grouped["normalize"] == "robust, grouped by folder" and grouped["group_by"] == "folder"
    assert any("grouped by folder" in x for x in grouped["not_the_papers"])
    assert grouped["auc"] == 1.0 and per_video["auc"] < 0.8
    text = cli("evaluate", out, "--labels", root / "labels.csv", "--smooth", "0").output
    assert "normalize: robust, grouped by folder" in text


def test_bad_group_by_is_one_line_and_keeps_the_corpus(scanned_copy):
    root, out = scanned_copy
    assert cli("normalize", out, "--group-by", "folder").exit_code == 0
    before = (out / "corpus.parquet" / "_corpus.parquet").read_bytes()
    for args, words in [(["--group-by", "depth:0"], "N >= 1"),
                        (["--group-by", "regex:("], "not a valid Python regex"),
                        # the first video of the corpus it misses: the corpus is in video_id
                        # (content) order, which the encoder's bytes decide (b1 or b2)
                        (["--group-by", "regex:^arch/camA/"], "does not match video 'arch/camB/b"),
                        (["--group-by", "camera"], "must be one of video, folder, depth:N, regex:PATTERN"),
                        (["--normalize", "corpus", "--group-by", "folder"], "needs a per-group --normalize")]:
        r = cli("normalize", out, *args)
        assert r.exit_code == 2, (args, r.output)
        assert words in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert (out / "corpus.parquet" / "_corpus.parquet").read_bytes() == before
    # a scan refuses a regex that misses a found video before it scans anything
    r = cli("scan", root / "arch", "--out", out, "--segmenter", "none", "--predictor", "last",
            "--size", "128x64", "--group-by", "regex:camA/(a\\d)")
    assert r.exit_code == 2 and "does not match video 'arch/camB/b1.mp4'" in r.output
    assert (out / "corpus.parquet" / "_corpus.parquet").read_bytes() == before


def test_scan_and_config_file_set_the_grouping(scanned_copy):
    root, out = scanned_copy
    scan = ["scan", root / "arch", "--out", out, "--segmenter", "none", "--predictor", "last",
            "--size", "128x64", "--json", "--quiet"]
    s = json.loads(cli(*scan, "--group-by", "depth:2").output)  # arch/camA, arch/camB
    assert s["videos_scanned"] == 0 and s["corpus"]["group_by"] == "depth:2"
    assert [g["group"] for g in s["corpus"]["groups"]] == ["arch/camA", "arch/camB"]
    assert json.loads(cli(*scan).output)["corpus"]["group_by"] == "depth:2"  # kept by a plain scan
    (out / "cornermine.toml").write_text('[scan]\ngroup_by = "regex:^arch/(cam[AB])/|(.*)"\n')
    s = json.loads(cli(*scan).output)
    assert s["corpus"]["group_by"] == "regex:^arch/(cam[AB])/|(.*)"
    assert [g["group"] for g in s["corpus"]["groups"]] == ["camA", "camB"]
    (out / "cornermine.toml").write_text('[scan]\ngroup_by = "depth:zero"\n')
    r = cli(*scan)
    assert r.exit_code == 2 and "cornermine.toml" in r.output and "depth:N" in r.output
    (out / "cornermine.toml").unlink()
