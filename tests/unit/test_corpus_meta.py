"""The typed corpus metadata (corpus/meta.py) and the normalisation-mode registry
(corpus/registry.py): defaults for older files, unknown keys kept, invalid values named by
file and key, and one list of modes that the CLI, the report and the docs follow."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cornermine.corpus import registry
from cornermine.corpus.meta import META_VERSION, CorpusMeta, RebuildSettings, VideoRecord
from cornermine.corpus.table_meta import TableMeta
from cornermine.errors import MetadataError, StoreError

REPO = Path(__file__).resolve().parents[2]

VIDEO = {"video_id": "c123683a4106905b", "path": "/data/a.mp4", "rel_path": "data/a.mp4", "kind": "file",
         "source": {"fps": 25.0, "frame_count": 221, "height": 540, "width": 960},
         "eps_prime_median": 2.5, "eps_prime_sigma": 1.5}


def test_a_file_without_keys_reads_with_the_documented_defaults():
    meta = CorpusMeta.from_dict({}, "old/corpus.parquet")
    assert meta.meta_version == 1  # written before the metadata carried a version
    assert (meta.normalize, meta.eps_source, meta.smooth, meta.clip, meta.group_by) == (
        registry.LEGACY_NORMALIZE, "eps_prime", None, None, "video")
    assert meta.settings.smooth == 0.0 and meta.settings.n_groups is None
    assert (meta.videos, meta.table_cache, meta.groups) == ([], [], None)
    assert meta.rebuild_settings().normalize == "corpus"  # a rebuild keeps what it was
    assert RebuildSettings().mode == registry.DEFAULT_NORMALIZE  # a new corpus gets the default


def test_the_first_version_s_metadata_reads():
    # the keys cornermine's first corpus build wrote
    first = {"cornermine_version": "0.1.0", "normalize": "corpus", "config_hash": "4a9ef245610c68d5",
             "config": {"size": [512, 256], "patch": 32}, "patch_grid": [8, 16],
             "eps_prime_min": 0.5, "eps_prime_max": 9.0, "patch_eps_prime_min": 0.0, "patch_eps_prime_max": 3.0,
             "n_videos": 1, "n_frames": 221, "n_scored_frames": 213,
             "videos": [{k: VIDEO[k] for k in ("video_id", "path", "rel_path", "kind", "source")}]}
    meta = CorpusMeta.from_dict(first, "corpus.parquet")
    assert meta.patch_grid == (8, 16) and meta.scan_config().size == (512, 256)
    assert meta.videos[0].source.fps == 25.0 and meta.videos[0].eps_prime_median is None
    assert meta.settings.name == "corpus" and meta.settings.not_the_papers() == []


def test_round_trip_keeps_every_key_and_unknown_ones():
    stored = {"meta_version": META_VERSION, "normalize": "robust", "clip": None, "smooth": 0.12,
              "eps_source": "eps_prime_splat", "eps_source_asked": "eps_prime_splat", "group_by": "video",
              "config_hash": "ab", "config": {"size": [512, 256]}, "patch_grid": [8, 16],
              "eps_prime_min": -1.0, "eps_prime_max": 30.0, "patch_eps_prime_min": 0.0,
              "patch_eps_prime_max": 5.0, "eps_smooth_min": -1.5, "eps_smooth_max": 12.0,
              "n_videos": 1, "n_frames": 221, "n_scored_frames": 213, "inputs_digest": "d",
              "videos": [{**VIDEO, "lane": "left"}], "extremes_kind": "robust", "cornermine_version": "9.0",
              "table_cache": [{"table": "c1.parquet", "stat": [1, 2], "extremes": [0.0, 1.0],
                               "meta": {**{k: VIDEO[k] for k in ("video_id", "path", "rel_path", "kind",
                                                                   "source")},
                                        "config_hash": "ab", "fingerprint": {"content": "x"}}}],
              "added_by_a_newer_version": {"anything": [1, 2]}}
    meta = CorpusMeta.from_dict(stored, "corpus.parquet")
    assert meta.extra == {"added_by_a_newer_version": {"anything": [1, 2]}}
    assert meta.videos[0].extra == {"lane": "left"}
    assert meta.table_cache[0].meta == TableMeta.from_dict(stored["table_cache"][0]["meta"], "corpus.parquet")
    assert json.loads(json.dumps(meta.to_dict())) == stored


def test_the_storage_edge_round_trips_through_the_parquet_footer(tmp_path):
    from cornermine.store.tables import read_meta, with_meta

    path = tmp_path / "corpus.parquet"
    meta = CorpusMeta(normalize="video", smooth=0.0, videos=[VideoRecord.from_dict(VIDEO, str(path))])
    pq.write_table(pa.table({"frame": [0]}, schema=with_meta(pa.schema([("frame", pa.int64())]),
                                                              meta.to_dict())), path)
    assert CorpusMeta.from_dict(read_meta(path), path) == meta


@pytest.mark.parametrize("key, value", [
    ("normalize", "frame"), ("normalize", 3), ("smooth", "0.5"), ("n_videos", 1.5), ("n_frames", True),
    ("group_by", "depth:0"), ("patch_grid", [8]), ("videos", {"a": 1}), ("config", [1]),
])
def test_an_invalid_value_names_the_file_and_the_key(key, value):
    with pytest.raises(MetadataError) as err:
        CorpusMeta.from_dict({key: value}, "/data/out/corpus.parquet")
    assert "/data/out/corpus.parquet" in str(err.value) and repr(key) in str(err.value)
    assert isinstance(err.value, StoreError)  # read as a damaged corpus: exit code and rebuild as such


def test_an_invalid_value_inside_a_video_record_names_its_key():
    with pytest.raises(MetadataError, match=r"corpus.parquet: metadata key 'videos\[\]\.source\.fps'"):
        CorpusMeta.from_dict({"videos": [{**VIDEO, "source": {"fps": "fast"}}]}, "corpus.parquet")


def test_a_runs_log_line_without_a_mode_reads_as_the_legacy_mode():
    kept = RebuildSettings.from_dict({"normalize": None, "smooth": 0.2}, "runs.jsonl")
    assert (kept.normalize, kept.smooth, kept.group_by) == (registry.LEGACY_NORMALIZE, 0.2, None)
    with pytest.raises(MetadataError, match="runs.jsonl: metadata key 'normalize'"):
        RebuildSettings.from_dict({"normalize": "frame"}, "runs.jsonl")


def test_the_registry_imports_nothing_heavy():
    tree = ast.parse((REPO / "cornermine" / "corpus" / "registry.py").read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported <= {"__future__", "dataclasses"}


def test_the_registry_flags_give_the_mode_lists():
    modes = registry.MODES
    assert registry.NORMALIZE_MODES == ("corpus", "video", "quantile", "video-quantile", "robust", "robust-causal")
    assert registry.GROUPED_MODES == ("video", "video-quantile", "robust", "robust-causal")
    assert registry.ROBUST_MODES == ("robust", "robust-causal")
    assert registry.QUANTILE_MODES == ("quantile", "video-quantile")
    assert {registry.DEFAULT_NORMALIZE, registry.LEGACY_NORMALIZE, registry.PAPER_NORMALIZE} <= set(modes)


def test_the_cli_and_the_docs_name_every_registered_mode():
    from cornermine.cli.common import NormalizeMode

    assert [m.value for m in NormalizeMode] == list(registry.NORMALIZE_MODES)
    text = (REPO / "docs" / "method.md").read_text()
    section = text[text.index("## Normalisation"):]
    section = section[:section.index("\n## ", 1)]
    documented = re.findall(r"^- `([a-z-]+)`", section, flags=re.M)
    assert sorted(documented) == sorted(registry.NORMALIZE_MODES), "docs/method.md lists other modes"
    for name in registry.NORMALIZE_MODES:
        assert f"{name}: {registry.MODES[name].help}" in registry.modes_help()


def test_reading_it_as_the_dict_it_was_still_works_with_a_warning():
    meta = CorpusMeta(normalize="video", n_videos=2)
    with pytest.warns(DeprecationWarning, match="read its attributes"):
        assert meta["n_videos"] == 2 and meta.get("normalize") == "video" and "groups" not in meta
