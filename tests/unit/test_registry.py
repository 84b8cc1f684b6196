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


def test_lookup_order_explicit_then_models_dir_then_package_then_cache(tmp_path, source):
    models, package, cache = tmp_path / "models", tmp_path / "package", tmp_path / "cache"
    for d in (models, package, cache):
        d.mkdir()
    (cache / "w.pth").write_bytes(PAYLOAD)
    kw = dict(models_dir=models, cache_dir=cache, allow_download=False, packaged_dir=package)
    assert registry.resolve_weights(CARD, **kw) == cache / "w.pth"
    (package / "w.pth").write_bytes(PAYLOAD)
    assert registry.resolve_weights(CARD, **kw) == package / "w.pth"
    (models / "w.pth").write_bytes(PAYLOAD)
    assert registry.resolve_weights(CARD, **kw) == models / "w.pth"
    assert registry.resolve_weights(CARD, explicit=source, **kw) == source
    with pytest.raises(ModelError, match="no such file"):
        registry.resolve_weights(CARD, explicit=tmp_path / "absent.pth", **kw)


@pytest.mark.parametrize("where", ["cache_dir", "packaged_dir"])
def test_corrupt_local_copy_is_an_error_not_skipped(tmp_path, where):
    (tmp_path / "w.pth").write_bytes(b"truncated")
    kw = {"cache_dir": tmp_path / "empty", where: tmp_path}
    with pytest.raises(ModelError, match="expected"):
        registry.resolve_weights(CARD, allow_download=False, **kw)


@pytest.mark.parametrize("make", [None, "file"])
def test_models_dir_that_does_not_exist_is_a_one_line_error_naming_it(tmp_path, make):
    missing = tmp_path / "no-such-models"
    if make == "file":
        missing.write_bytes(b"")
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "w.pth").write_bytes(PAYLOAD)  # never silently used instead
    with pytest.raises(ModelError) as info:
        registry.resolve_weights(CARD, models_dir=missing, cache_dir=tmp_path / "cache")
    msg = str(info.value)
    assert "\n" not in msg and f"CORNERMINE_MODELS={missing}" in msg
    assert ("is not a folder" if make else "does not exist") in msg
    with pytest.raises(ModelError, match="CORNERMINE_MODELS"):
        registry.list_models(ModelLocations(missing, tmp_path / "cache"))


def test_packaged_checkpoint_is_found_and_verified(tmp_path):
    card = MODELS["espnetv2_s2.city"]
    assert (registry.PACKAGED_DIR / "NOTICE").is_file()
    loc = registry.default_locations({"HOME": str(tmp_path), "CORNERMINE_OFFLINE": "1"})
    path, where = registry.find_weights(card, loc)
    assert where == "package" and path == registry.PACKAGED_DIR / card.filename
    assert registry.sha256_file(path) == card.sha256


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
    pkg = registry.PACKAGED_DIR
    loc = registry.default_locations({"CORNERMINE_MODELS": "/m", "XDG_CACHE_HOME": "/x"})
    assert loc == ModelLocations(Path("/m"), Path("/x/cornermine"), True, pkg)
    loc = registry.default_locations({"HOME": str(tmp_path), "CORNERMINE_OFFLINE": "1"})
    assert loc == ModelLocations(None, tmp_path / ".cache" / "cornermine", False, pkg)


def test_models_download_offline_never_touches_the_network(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from cornermine.cli.main import app

    hits = []

    class Counting(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            hits.append(self.path)
            self.send_response(200)
            self.end_headers()
            self.wfile.write(PAYLOAD)

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Counting)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/w.pth"
        monkeypatch.setitem(MODELS, CARD.name, dataclasses.replace(CARD, url=url))
        monkeypatch.setattr(registry, "PACKAGED_DIR", tmp_path / "no-package")
        env = {"XDG_CACHE_HOME": str(tmp_path / "xdg"), "CORNERMINE_MODELS": None}
        r = CliRunner().invoke(app, ["models", "download", CARD.name],
                               env={**env, "CORNERMINE_OFFLINE": "1"})
        assert r.exit_code == 5 and "downloads are off" in r.output and hits == []
        r = CliRunner().invoke(app, ["models", "download", CARD.name], env=env)
        assert r.exit_code == 0, r.output
        assert hits == ["/w.pth"] and (tmp_path / "xdg" / "cornermine" / "w.pth").is_file()
    finally:
        server.shutdown()
        server.server_close()
