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

from .test_export_cli import make_video

runner = CliRunner()
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# Appended to a copy of the page: records resource errors and whether every image decoded.
PROBE = """<script>
window.__errors = [];
window.addEventListener('error', e => window.__errors.push(String(e.message || (e.target && e.target.src))), true);
window.addEventListener('load', () => {
  const imgs = Array.from(document.images);
  const bad = imgs.filter(i => !(i.complete && i.naturalWidth > 0)).length;
  document.body.setAttribute('data-probe', 'images=' + imgs.length + ' bad=' + bad + ' errors=' + window.__errors.length);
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
    src = d / "videos"
    src.mkdir()
    make_video(src / 'odd <b>&"name".mp4', n=40, jump=25)
    make_video(src / "second.mp4", n=30, jump=12)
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
    # thumbnails link to clips that exist next to the page
    links = re.findall(r'href="([^"]+\.mp4)"', page)
    assert links and all((report.parent / html.unescape(unquote(link))).is_file() for link in links)
    assert page.count('class="event"') >= 2 and page.count('class="panel timeline"') == 2


def test_report_rejects_dest_in_scores(report):
    out = report.parent.parent / "out"
    res = runner.invoke(app, ["report", str(out), "--dest", str(out / "scores")])
    assert res.exit_code == 2 and "--dest must not" in res.output


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_report_renders_in_chromium(report, tmp_path):
    res = chromium("--dump-dom", report.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    console = [l for l in res.stderr.splitlines() if "CONSOLE" in l or "Failed to load" in l]
    assert console == [], console
    probed = report.with_name("probe.html")
    probed.write_text(report.read_text().replace("</body>", PROBE))
    res = chromium("--dump-dom", probed.as_uri())
    m = re.search(r'data-probe="images=(\d+) bad=(\d+) errors=(\d+)"', res.stdout)
    assert m, res.stdout[-1000:] + res.stderr[-1000:]
    images, bad, errors = map(int, m.groups())
    assert images >= 1 + 2 + 2  # distribution, timelines, thumbnails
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
    assert page.count('src="data:image/jpeg;base64,') == 2
    assert 'href="../exp/clips/' in page
    assert not (dest / "clips").exists()  # nothing exported by the report itself
