"""Model registry: lookup order, verified atomic downloads, import, offline message."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import http.server
import threading
from pathlib import Path

import pytest

from cornermine.errors import ModelError
from cornermine.models import registry
from cornermine.models.registry import MODELS, ModelLocations

PAYLOAD = b"pretend weights " * 1000
CARD = dataclasses.replace(
    MODELS["espnetv2_s2.city"], sha256=hashlib.sha256(PAYLOAD).hexdigest(), filename="w.pth"
)


@pytest.fixture
def source(tmp_path) -> Path:
    src = tmp_path / "src" / "w.pth"
    src.parent.mkdir()
    src.write_bytes(PAYLOAD)
    return src


@pytest.fixture
def http_url(source):
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(source.parent))
    handler.log_message = lambda *a: None  # type: ignore[method-assign]
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/w.pth"
    server.shutdown()
    server.server_close()


def test_card_fields_are_complete():
    for name, card in MODELS.items():
        assert card.name == name
        assert len(card.sha256) == 64 and card.url.startswith("https://")
        assert len(card.classes) == len(card.class_map) == 20
        assert card.class_map[19] == 255
    assert registry.get_card("espnetv2") is MODELS["espnetv2_s2.city"]
    assert MODELS["espnetv2_s2.city"].url == (
        "https://raw.githubusercontent.com/sacmehta/EdgeNets/master/model/segmentation/"
        "model_zoo/espnetv2/espnetv2_s_2.0_city_1024x512.pth")
    with pytest.raises(ModelError, match="unknown model"):
        registry.get_card("nope")


def test_download_from_file_url_is_verified_and_atomic(tmp_path, source):
    cache = tmp_path / "cache"
    card = dataclasses.replace(CARD, url=source.as_uri())
    path = registry.resolve_weights(card, cache_dir=cache)
    assert path == cache / "w.pth" and path.read_bytes() == PAYLOAD
    assert sorted(p.name for p in cache.iterdir()) == ["w.pth"]  # no temporary left


def test_download_from_local_http_server(tmp_path, http_url):
    path = registry.download(CARD, tmp_path / "cache", url=http_url)
    assert path.read_bytes() == PAYLOAD


def test_sha256_mismatch_raises_and_leaves_nothing(tmp_path, http_url):
    cache = tmp_path / "cache"
    bad = dataclasses.replace(CARD, sha256="0" * 64, url=http_url)
    with pytest.raises(ModelError, match="sha256"):
        registry.resolve_weights(bad, cache_dir=cache)
    assert list(cache.iterdir()) == []


def test_lookup_order_explicit_then_models_dir_then_cache(tmp_path, source):
    models, cache = tmp_path / "models", tmp_path / "cache"
    models.mkdir()
    cache.mkdir()
    (cache / "w.pth").write_bytes(PAYLOAD)
    kw = dict(models_dir=models, cache_dir=cache, allow_download=False)
    assert registry.resolve_weights(CARD, **kw) == cache / "w.pth"
    (models / "w.pth").write_bytes(PAYLOAD)
    assert registry.resolve_weights(CARD, **kw) == models / "w.pth"
    assert registry.resolve_weights(CARD, explicit=source, **kw) == source
    with pytest.raises(ModelError, match="no such file"):
        registry.resolve_weights(CARD, explicit=tmp_path / "absent.pth", **kw)


def test_corrupt_local_copy_is_an_error_not_skipped(tmp_path):
    (tmp_path / "w.pth").write_bytes(b"truncated")
    with pytest.raises(ModelError, match="expected"):
        registry.resolve_weights(CARD, cache_dir=tmp_path, allow_download=False)


@pytest.mark.parametrize("offline", [True, False])
def test_missing_offline_is_one_line_naming_models_import(tmp_path, offline):
    card = dataclasses.replace(CARD, url=(tmp_path / "nowhere.pth").as_uri())
    with pytest.raises(ModelError) as info:
        registry.resolve_weights(card, cache_dir=tmp_path / "cache", allow_download=not offline)
    msg = str(info.value)
    assert "\n" not in msg and "cornermine models import" in msg
    assert not (tmp_path / "cache" / "w.pth").exists()


def test_import_verifies_and_copies(tmp_path, source, monkeypatch):
    monkeypatch.setitem(MODELS, CARD.name, CARD)
    card, dest = registry.import_weights(source, tmp_path / "cache")
    assert card is CARD and dest.read_bytes() == PAYLOAD
    other = tmp_path / "other.pth"
    other.write_bytes(b"something else")
    with pytest.raises(ModelError, match="matches no known model"):
        registry.import_weights(other, tmp_path / "cache")
    with pytest.raises(ModelError, match="needs"):
        registry.import_weights(other, tmp_path / "cache", name=CARD.name)


def test_list_models_reports_location(tmp_path, monkeypatch):
    monkeypatch.setitem(MODELS, CARD.name, CARD)
    loc = ModelLocations(None, tmp_path)
    assert registry.list_models(loc)[0]["location"] == "missing"
    (tmp_path / "w.pth").write_bytes(PAYLOAD)
    row = registry.list_models(loc)[0]
    assert row["location"] == str(tmp_path / "w.pth") and row["where"] == "cache"
    assert row["sha256"] == CARD.sha256 and "MIT" in row["licence"]


def test_default_locations_from_an_environment_mapping(tmp_path):
    loc = registry.default_locations({"CORNERMINE_MODELS": "/m", "XDG_CACHE_HOME": "/x"})
    assert loc == ModelLocations(Path("/m"), Path("/x/cornermine"), True)
    loc = registry.default_locations({"HOME": str(tmp_path), "CORNERMINE_OFFLINE": "1"})
    assert loc == ModelLocations(None, tmp_path / ".cache" / "cornermine", False)
