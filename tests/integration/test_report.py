"""`cornermine report` renders in headless Chromium: no console errors, every image loads,
no network resources, and file names are escaped."""

from __future__ import annotations

import html
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from urllib.parse import unquote

import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import stored_meta

from ..conftest import private_copy
from .test_export_cli import two_videos

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# Appended to a copy of the page: records resource errors and whether every image decoded.
PROBE = """<script>
window.__errors = [];
window.addEventListener('error', e => window.__errors.push(String(e.message || (e.target && e.target.src))), true);
window.addEventListener('load', () => {
  const imgs = Array.from(document.images);
  let bad = imgs.filter(i => !(i.complete && i.naturalWidth > 0)).length;
  const posters = Array.from(document.querySelectorAll('video[poster]')).map(v => new Promise(ok => {
    const i = new Image(); i.onload = () => ok(i.naturalWidth >= 480); i.onerror = () => ok(false);
    i.src = v.poster; }));
  Promise.all(posters).then(oks => {
    bad += oks.filter(x => !x).length;
    document.body.setAttribute('data-probe', 'images=' + (imgs.length + oks.length) + ' bad=' + bad +
                               ' errors=' + window.__errors.length);
  });
});
</script></body>"""


def chromium(*args: str) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
               "--virtual-time-budget=10000", *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rep")
    src = two_videos(d / "videos", 'odd <b>&"name".mp4', "second.mp4")
    out = d / "out"
    res = runner.invoke(app, ["scan", str(src), "--out", str(out), "--segmenter", "none",
                              "--size", "128x64", "--history", "2", "--quiet"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["report", str(out), "--dest", str(d / "report"), "--top", "4",
                              "--min-gap", "0.5"])
    assert res.exit_code == 0, res.output
    return d / "report" / "index.html"


def test_report_is_self_contained_and_escaped(report):
    page = report.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)
    assert "<link" not in page and "@import" not in page
    assert "<b>&" not in page and "odd &lt;b&gt;&amp;&quot;name&quot;.mp4" in page
    # players and links point to clips that exist next to the page
    links = re.findall(r'(?:href|src)="([^"]+\.mp4)"', page)
    assert links and all((report.parent / html.unescape(unquote(link))).is_file() for link in links)
    # the report's own export lands where the docs say: DEST/clips/<name>.mp4
    assert all(html.unescape(unquote(link)).startswith("clips/") and "/clips/" not in link
               for link in links)
    assert sorted(p.name for p in (report.parent / "clips").iterdir()) == \
        sorted(Path(html.unescape(unquote(link))).name for link in set(links))
    assert page.count("<video controls") == page.count('class="event"')
    assert page.count('class="event"') >= 2 and page.count('class="panel timeline"') == 2


def test_report_header_names_the_smoothing_and_range_it_used(report):
    page = html.unescape(report.read_text())
    meta = stored_meta(report.parent.parent / "out").to_dict()
    assert meta["config"]["smooth"] is None and meta["smooth"] == 0.12  # the scan left it to the corpus
    header = page.split('<div class="config">')[1].split("</div>")[0]
    assert ("ranked by eps_ego (eps, causal moving average over 0.12 s, plus the ego vehicle's "
            "sudden stop)") in header
    assert "smooth=0.0" not in header and "eps' range" not in header
    assert "eps_prime_splat standardised by its video's median/MAD range [" in header
    assert "causal moving average over 0.12 s" in page.split(header)[1]  # the caption agrees


def test_report_rejects_dest_in_scores(report):
    out = report.parent.parent / "out"
    res = runner.invoke(app, ["report", str(out), "--dest", str(out / "scores")])
    assert res.exit_code == 2 and "--dest must not" in res.output


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_report_renders_in_chromium(report, tmp_path):
    report = private_copy(report.parent, tmp_path / "report") / report.name  # the probe page goes beside it
    res = chromium("--dump-dom", report.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    console = [line for line in res.stderr.splitlines() if "CONSOLE" in line or "Failed to load" in line]
    assert console == [], console
    probed = report.with_name("probe.html")
    probed.write_text(report.read_text().replace("</body>", PROBE))
    res = chromium("--dump-dom", probed.as_uri())
    m = re.search(r'data-probe="images=(\d+) bad=(\d+) errors=(\d+)"', res.stdout)
    assert m, res.stdout[-1000:] + res.stderr[-1000:]
    images, bad, errors = map(int, m.groups())
    assert images >= 1 + 2 + 2  # distribution, timelines, thumbnails (video posters >= 480 px)
    assert bad == 0 and errors == 0
    shot = tmp_path / "shot.png"
    res = chromium(f"--screenshot={shot}", "--window-size=1280,1600", report.as_uri())
    assert shot.stat().st_size > 20_000


def test_report_from_an_existing_export_renders_its_own_thumbnails(report, tmp_path):
    out = report.parent.parent / "out"
    exp = tmp_path / "exp"
    assert runner.invoke(app, ["export", str(out), "--top", "2", "--min-gap", "0.5",
                               "--dest", str(exp)]).exit_code == 0
    dest = tmp_path / "rep"
    res = runner.invoke(app, ["report", str(out), "--dest", str(dest), "--export", str(exp)])
    assert res.exit_code == 0, res.output
    page = (dest / "index.html").read_text()
    assert len(list((dest / "thumbs").glob("*.jpg"))) == 2
    assert page.count('poster="data:image/jpeg;base64,') == 2
    assert 'href="../exp/clips/' in page
    assert not (dest / "clips").exists()  # nothing exported by the report itself


def _playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright not installed (pip install -e '.[test]')")
    return sync_playwright


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_review_round_trip_in_chromium(report, tmp_path):
    """Click accept on one event and reject on another, save, and evaluate reads the file."""
    sync_playwright = _playwright()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(accept_downloads=True)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(report.as_uri())
            cards = page.locator("#cm-grid .event")
            n = cards.count()
            assert n >= 2
            # thumbnails: posters of at least 480 px, captions in page text
            width = page.evaluate("""() => new Promise(ok => { const i = new Image();
                i.onload = () => ok(i.naturalWidth); i.onerror = () => ok(0);
                i.src = document.querySelector('video').poster; })""")
            assert width >= 480
            assert page.locator("video").first.bounding_box()["width"] >= 480
            assert "peak frame" in cards.first.locator(".caption").inner_text()
            # sort by video and filter to one video
            page.select_option("#cm-sort", "video")
            names = [c.locator(".name").inner_text() for c in cards.all()]
            assert names == sorted(names)
            vid = page.locator("#cm-video option").nth(1).get_attribute("value")
            page.select_option("#cm-video", vid)
            visible = [c for c in cards.all() if c.is_visible()]
            assert 0 < len(visible) < n
            page.select_option("#cm-video", "")
            page.select_option("#cm-sort", "score")
            cards.nth(0).locator("button.accept").click()
            cards.nth(0).locator("input.note").fill('car, "cut in"')
            cards.nth(1).locator("button.reject").click()
            assert "1 accepted, 1 rejected" in page.inner_text("#cm-count")
            with page.expect_download() as dl:
                page.click("#cm-save")
            saved = tmp_path / dl.value.suggested_filename
            dl.value.save_as(saved)
            assert errors == []
        finally:
            browser.close()
    import pandas as pd

    assert saved.name == "review.csv"
    review = pd.read_csv(saved)
    assert list(review.columns) == ["video_id", "path", "rank", "peak_frame", "start_frame",
                                    "end_frame", "start_s", "end_s", "eps_peak", "verdict", "note"]
    assert review["verdict"].tolist() == ["accept", "reject"]
    assert review["note"].iloc[0] == 'car, "cut in"'
    manifest = pd.read_parquet(report.parent / "manifest.parquet")
    first = manifest.iloc[0]
    assert (review["video_id"].iloc[0], review["peak_frame"].iloc[0]) == (first.video_id, first.peak_frame)
    assert review["start_frame"].iloc[0] == first.start_frame
    out = report.parent.parent / "out"
    res = runner.invoke(app, ["evaluate", str(out), "--labels", str(saved), "--json"])
    assert res.exit_code == 0, res.output
    assert f'"n_positive": {first.end_frame - first.start_frame + 1}' in res.output


def test_quantile_report_shows_both_histograms(report, tmp_path):
    from cornermine.corpus.read import corpus_meta
    from cornermine.report.build import corpus_stats, minmax_histogram

    out = private_copy(report.parent.parent / "out", tmp_path / "out")  # renormalised below
    assert minmax_histogram(out, corpus_meta(out), "eps") is None  # min-max: nothing to compare
    try:
        assert runner.invoke(app, ["normalize", str(out), "--normalize", "quantile",
                                   "--clip", "90"]).exit_code == 0
        meta = corpus_meta(out)
        ref, stats = minmax_histogram(out, meta, "eps"), corpus_stats(out, "eps")
        assert ref.sum() == stats["hist"].sum() == stats["scored"]
        # the top 10 % of frames pile up at 1 under the quantile, not under min-max
        assert stats["hist"][-1] >= 0.1 * stats["scored"] - 1 and ref[-1] < stats["hist"][-1]
        res = runner.invoke(app, ["report", str(out), "--dest", str(tmp_path / "q"), "--top", "2",
                                  "--min-gap", "0.5"])
        assert res.exit_code == 0, res.output
        assert "corpus-wide, 90th percentile -&gt; 1, clipped above" in (tmp_path / "q" / "index.html").read_text()
    finally:
        assert runner.invoke(app, ["normalize", str(out), "--normalize", "corpus"]).exit_code == 0
