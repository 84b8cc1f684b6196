"""An OUT written by cornermine 0.2.0 before its metadata carried a version
(tests/data/out_0.2.0: two generated 20-frame clips scanned with ``--segmenter none
--predictor last --size 128x64``, then ``normalize --normalize video --smooth 0.2``) reads
with today's status, normalize, export and evaluate, and re-scans into a consistent OUT."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.meta import META_VERSION
from cornermine.corpus.read import corpus_meta, read_corpus
from cornermine.scanning.status import status
from cornermine.store.runs import read_runs
from cornermine.store.tables import read_meta

OLD = Path(__file__).resolve().parents[1] / "data" / "out_0.2.0"
SCAN = ["--segmenter", "none", "--predictor", "last", "--size", "128x64"]
SCORES = ["video_id", "frame", "eps_prime", "eps_prime_exposure", "eps", "eps_smooth", "patch_eps"]
runner = CliRunner()


@pytest.fixture
def old(tmp_path) -> tuple[Path, Path]:
    """(videos, out): a copy of the old OUT and of the clips it was scanned from."""
    shutil.copytree(OLD, tmp_path / "old")
    return tmp_path / "old" / "videos", tmp_path / "old" / "out"


def _frames(out: Path):
    return read_corpus(out, columns=SCORES)


def test_the_old_out_is_what_it_claims_to_be():
    raw = read_meta(OLD / "out" / "corpus.parquet")  # the single file of 0.2.0, its footer as written
    assert raw["cornermine_version"] == "0.2.0" and "meta_version" not in raw
    assert (raw["normalize"], raw["smooth"], raw["n_videos"]) == ("video", 0.2, 2)


def test_status_and_metadata_read_it(old):
    _, out = old
    meta = corpus_meta(out)
    assert meta.meta_version == 1 and meta.normalize == "video" and meta.settings.smooth == 0.2
    assert [v.rel_path for v in meta.videos] == ["videos/a.mp4", "videos/b.mp4"]
    assert all(v.source.fps == 10.0 and v.source.frame_count == 20 for v in meta.videos)
    st = status(out)
    assert (st["scanned"], st["failed"], st["frames"]) == (2, 0, 40)
    assert st["normalization"]["name"] == "video" and st["normalization"]["eps_source"] == "eps_prime_exposure"
    assert st["warnings"] == []
    res = runner.invoke(app, ["status", str(out)])
    assert res.exit_code == 0, res.output
    assert "corpus normalised video, eps from eps_prime_exposure, eps_smooth over 0.2 s" in res.output


def test_normalize_keeps_its_settings_and_its_scores(old):
    _, out = old
    before = _frames(out)
    res = runner.invoke(app, ["normalize", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    after = _frames(out)
    assert all(before[c].equals(after[c]) for c in SCORES)  # the same settings, the same bytes
    meta = corpus_meta(out)
    assert meta.meta_version == META_VERSION and (meta.normalize, meta.smooth) == ("video", 0.2)
    res = runner.invoke(app, ["normalize", str(out), "--normalize", "corpus", "--quiet"])
    assert res.exit_code == 0, res.output
    assert corpus_meta(out).settings.name == "corpus"


def test_export_and_evaluate_read_it(old, tmp_path):
    _, out = old
    res = runner.invoke(app, ["export", str(out), "--dest", str(tmp_path / "clips"), "--top", "2",
                              "--min-gap", "0.5", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "a_46fa67d2a209bbe4_f000013" in res.output and "b_9c5fadfd88fe8021_f000008" in res.output
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\na.mp4,11,13,frames\n")
    res = runner.invoke(app, ["evaluate", str(out), "--labels", str(labels), "--normalize", "video",
                              "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    assert rep["n_videos"] == 2 and rep["n_positive"] > 0 and rep["eps_source"] == "eps_prime_exposure"


@pytest.mark.slow
def test_a_rescan_moves_its_tables_runs_no_model_and_keeps_the_scores(old, tmp_path):
    videos, out = old
    before = _frames(out)
    res = runner.invoke(app, ["scan", str(videos), "--out", str(out), *SCAN, "--quiet"])
    assert res.exit_code == 0, res.output
    end = [r for r in read_runs(out) if r.get("event") == "end"][-1]
    assert (end["status"], end["videos_moved"], end["frames_scanned"]) == ("ok", 2, 0)
    meta = corpus_meta(out)
    assert [v.path for v in meta.videos] == [str(videos / "a.mp4"), str(videos / "b.mp4")]
    assert meta.meta_version == META_VERSION and (meta.normalize, meta.smooth) == ("video", 0.2)
    after = _frames(out)
    assert all(before[c].equals(after[c]) for c in SCORES)
    st = status(out)
    assert (st["scanned"], st["pending"], st["warnings"]) == (2, 0, [])
    # the sources are where the corpus says: a real export cuts both clips
    res = runner.invoke(app, ["export", str(out), "--dest", str(tmp_path / "clips"), "--top", "2",
                              "--min-gap", "0.5", "--quiet"])
    assert res.exit_code == 0, res.output
    assert len(list((tmp_path / "clips" / "clips").iterdir())) == 2


def test_an_invalid_value_is_named_and_the_corpus_rebuilt_as_recorded(old, tmp_path):
    _, out = old
    path = out / "corpus.parquet"
    table = pq.read_table(path)
    raw = read_meta(path)
    raw["smooth"] = "0.2 s"  # a hand edit, or a foreign writer
    pq.write_table(table.replace_schema_metadata({b"cornermine": json.dumps(raw).encode()}), path)
    res = runner.invoke(app, ["export", str(out), "--dest", str(tmp_path / "clips"), "--top", "1", "--dry-run"])
    assert res.exit_code != 0
    assert f"{path}: metadata key 'smooth' is '0.2 s', not a number" in res.output
    assert any(f"{path}: metadata key 'smooth'" in w for w in status(out)["warnings"])
    res = runner.invoke(app, ["normalize", str(out), "--quiet"])  # rebuilt with the runs log's settings
    assert res.exit_code == 0, res.output
    assert (corpus_meta(out).normalize, corpus_meta(out).smooth) == ("video", 0.2)
