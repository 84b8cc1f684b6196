"""eps normalised from another stored column (--eps-source), and how reports name
settings that are not the paper's."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cornermine.corpus.build import build_corpus
from cornermine.corpus.modes import DEFAULT_SOURCE, PAPER_SOURCE, not_the_papers
from cornermine.corpus.read import read_corpus
from cornermine.errors import UsageError
from cornermine.store.tables import video_tables

from .test_smooth import _table


def _set_column(out, name, column, values, drop=False):
    """Rewrite the table of video ``name`` with ``column`` replaced (or dropped)."""
    for p in video_tables(out):
        t = pq.read_table(p)
        if t["path"][0].as_py() != f"/v/{name}.mp4":
            continue
        i = t.schema.get_field_index(column)
        if drop:
            t = t.remove_column(i)
        else:
            arr = pa.array(np.asarray(values, float), mask=np.isnan(values))
            t = t.set_column(i, t.schema.field(i), arr)
        pq.write_table(t, p)


def test_eps_from_another_column(tmp_path):
    _table(tmp_path, "a", [np.nan, 1.0, 2.0, 3.0])
    _set_column(tmp_path, "a", "eps_prime_exposure", [np.nan, 4.0, 0.0, 2.0])
    meta = build_corpus(tmp_path, source="eps_prime_exposure")
    corpus = read_corpus(tmp_path)
    # min 0, max 4 -> 1, 0, 0.5; eps_prime itself stays as stored
    np.testing.assert_allclose(corpus["eps"], [np.nan, 1.0, 0.0, 0.5])
    np.testing.assert_allclose(corpus["eps_prime"], [np.nan, 1.0, 2.0, 3.0])
    assert meta.eps_source == "eps_prime_exposure"
    # a later build without --eps-source keeps it; the paper's is one flag away
    assert build_corpus(tmp_path, force=True).eps_source == "eps_prime_exposure"
    meta = build_corpus(tmp_path, source=PAPER_SOURCE)
    corpus = read_corpus(tmp_path)
    np.testing.assert_allclose(corpus["eps"], [np.nan, 0.0, 0.5, 1.0])
    with pytest.raises(UsageError):
        build_corpus(tmp_path, source="rel_frac")


def test_table_without_the_column_falls_back_to_the_paper(tmp_path, caplog):
    _table(tmp_path, "a", [np.nan, 1.0, 3.0])
    _table(tmp_path, "b", [np.nan, 2.0, 5.0])
    _set_column(tmp_path, "b", "eps_prime_exposure", None, drop=True)  # scanned before it existed
    meta = build_corpus(tmp_path, source="eps_prime_exposure", normalize="corpus")
    assert meta.eps_source == PAPER_SOURCE and meta.eps_source_asked == "eps_prime_exposure"
    assert "scanned before column eps_prime_exposure existed" in caplog.text
    corpus = read_corpus(tmp_path)
    np.testing.assert_allclose(np.sort(corpus["eps"].dropna()), [0.0, 0.25, 0.5, 1.0])


def test_default_source_falls_back_along_the_chain(tmp_path, caplog):
    # the default reads eps_prime_splat; a predictor without optical flow stores it as nulls,
    # and the corpus then takes eps_prime_exposure (quietly: expected), not the paper's eps'
    assert DEFAULT_SOURCE == "eps_prime_splat"
    _table(tmp_path, "a", [np.nan, 1.0, 3.0])
    _set_column(tmp_path, "a", "eps_prime_exposure", [np.nan, 2.0, 6.0])
    _set_column(tmp_path, "a", "eps_prime_splat", [np.nan, np.nan, np.nan])
    with caplog.at_level("DEBUG", logger="cornermine"):
        meta = build_corpus(tmp_path, normalize="corpus")
    assert meta.eps_source == "eps_prime_exposure" and meta.eps_source_asked == "eps_prime_splat"
    assert "its predictor does not compute it" in caplog.text
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    # a table scanned before both columns existed: on to the paper's, with a warning each step
    _table(tmp_path, "b", [np.nan, 2.0, 5.0])
    _set_column(tmp_path, "b", "eps_prime_splat", None, drop=True)
    _set_column(tmp_path, "b", "eps_prime_exposure", None, drop=True)
    caplog.clear()
    meta = build_corpus(tmp_path, force=True)
    assert meta.eps_source == PAPER_SOURCE and meta.eps_source_asked == "eps_prime_splat"
    assert "scanned before column eps_prime_exposure existed" in caplog.text
    corpus = read_corpus(tmp_path)
    np.testing.assert_allclose(np.sort(corpus["eps"].dropna()), [0.0, 0.25, 0.5, 1.0])


def test_not_the_papers_names_each_difference():
    assert not_the_papers("eps_prime", "corpus", 0.0) == []
    assert not_the_papers(None, None) == []
    assert not_the_papers("eps_prime_combined", "robust", 0.25) == [
        "eps from eps_prime_combined (the paper: eps_prime)",
        "normalize robust (the paper: corpus min-max)",
        "causal moving average over 0.25 s (the paper: none)"]
    assert not_the_papers("eps_prime", "quantile", clip=95)[0].startswith("normalize quantile (95th")


def test_auto_score_takes_eps_smooth_when_the_corpus_has_it():
    from cornermine.corpus.events import Selection, resolve_score

    assert resolve_score("auto", ["eps", "eps_smooth"]) == "eps_smooth"
    assert resolve_score("auto", ["eps"]) == "eps"
    assert resolve_score("eps", ["eps", "eps_smooth"]) == "eps"
    assert Selection(top=1).score == "auto"
    with pytest.raises(UsageError):
        Selection(top=1, score="eps_prime")


def test_corpus_settings_read_a_missing_key_as_what_an_older_corpus_did():
    from cornermine.corpus.meta import CorpusMeta, CorpusSettings

    old = CorpusMeta.from_dict({}, "corpus.parquet").settings  # written before any of these keys existed
    assert old == CorpusSettings(normalize="corpus", eps_source=PAPER_SOURCE, smooth=0.0, clip=None,
                                 group_by="video", n_groups=None)
    assert old.name == "corpus" and old.not_the_papers() == []
    new = CorpusMeta.from_dict({"normalize": "video-quantile", "clip": 95, "smooth": 0.12, "group_by": "folder",
                                "eps_source": DEFAULT_SOURCE, "groups": [{}, {}]}, "corpus.parquet").settings
    assert (new.clip, new.smooth, new.n_groups) == (95.0, 0.12, 2)
    assert new.name == "video-quantile (95th percentile), grouped by folder"
    assert len(new.not_the_papers()) == 3 and len(new.not_the_papers(smoothed=False)) == 2


def test_evaluate_of_an_older_corpus_ranks_by_the_column_that_corpus_normalised():
    import pandas as pd

    from cornermine.corpus.meta import CorpusMeta
    from cornermine.evaluation.ablations import main_source
    from cornermine.evaluation.config import EvalConfig

    df = pd.DataFrame({"eps_prime": [1.0, 2.0], DEFAULT_SOURCE: [1.0, 3.0]})
    older = CorpusMeta.from_dict({}, "corpus.parquet")
    assert main_source(df, EvalConfig(), older) == PAPER_SOURCE  # its eps came from eps'
    assert main_source(df, EvalConfig(), CorpusMeta(eps_source=DEFAULT_SOURCE)) == DEFAULT_SOURCE
    assert main_source(df, EvalConfig(eps_source=DEFAULT_SOURCE), older) == DEFAULT_SOURCE
