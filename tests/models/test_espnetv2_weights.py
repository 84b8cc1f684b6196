"""The four EdgeNets ESPNetv2 Cityscapes weights, each a ``--segmenter`` name: the packaged
copies are the published files (full sha256), the NOTICE names each, and every card builds its
width and segments a real frame from the package alone."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.config import ScanConfig
from cornermine.models import espnetv2, registry
from cornermine.models.registry import MODELS, PACKAGED_DIR, ModelLocations, sha256_file
from cornermine.segment import registry as segmenters
from cornermine.segment.build import build_segmenter

# --segmenter name -> (card, width s, training size); published sha256s of EdgeNets' files
FOUR = {
    "espnetv2-s2-1024": ("espnetv2_s2.city", 2.0, (1024, 512)),
    "espnetv2-s2-512": ("espnetv2_s2.city_512x256", 2.0, (512, 256)),
    "espnetv2-s1.5-512": ("espnetv2_s1_5.city_512x256", 1.5, (512, 256)),
    "espnetv2-s1-512": ("espnetv2_s1.city_512x256", 1.0, (512, 256)),
}
SHA256 = {
    "espnetv2_s_2.0_city_1024x512.pth": "a72d59699801c7ce8e8b89a53af9097eaaa60dc12180ecde86fd700ba1222fe8",
    "espnetv2_s_2.0_city_512x256.pth": "6b6f26b567c82bb4d6624387f24ed505613edafad19222e1707993fbe0d1d8f6",
    "espnetv2_s_1.5_city_512x256.pth": "711c76f0f814642953a68f485d64c5584772ca98db3d2d5f68d154749d75be2f",
    "espnetv2_s_1.0_city_512x256.pth": "002121eee40c31c8b74186153878452e02ef834d35f3e4a8801b3a84fdc3ec7d",
}


def test_each_weight_is_a_segmenter_name_and_espnetv2_stays_the_default():
    assert ScanConfig().segmenter == "espnetv2"
    assert registry.get_card("espnetv2") is MODELS["espnetv2_s2.city"]
    for name, (card, width, trained) in FOUR.items():
        assert segmenters.SEGMENTERS[name].card == card == registry.get_card(name).name
        got = MODELS[card]
        assert got.input_size == trained and got.build().width == width
        assert got.filename == f"espnetv2_s_{width:.1f}_city_{trained[0]}x{trained[1]}.pth"
        assert got.sha256 == SHA256[got.filename] and got.url.endswith("/" + got.filename)


def test_the_packaged_copies_are_the_published_files_with_their_notice():
    notice = (PACKAGED_DIR / "NOTICE").read_text()
    assert "MIT License" in notice
    for filename, sha in SHA256.items():
        path = PACKAGED_DIR / filename
        assert path.stat().st_size < 4 * 2**20 and sha256_file(path) == sha
        assert filename in notice and sha in notice


def test_models_list_names_the_segmenter_of_each_card(tmp_path):
    rows = registry.list_models(ModelLocations(None, tmp_path, False, PACKAGED_DIR))
    by_card = {r["name"]: r for r in rows}
    assert by_card["espnetv2_s2.city"]["segmenter"] == "espnetv2, espnetv2-s2-1024"
    assert by_card["espnetv2_s1_5.city_512x256"]["segmenter"] == "espnetv2-s1.5-512"
    assert all(r["where"] == "package" for r in rows)


@pytest.mark.parametrize("name", ["espnetv2-s2-512", "espnetv2-s1.5-512", "espnetv2-s1-512"])
def test_a_512x256_weight_segments_a_real_frame_from_the_package(name, monkeypatch, videos_dir):
    from cornermine.video.decode import iter_chunks
    from cornermine.video.discover import discover

    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)  # the packaged weights
    cfg = ScanConfig(segmenter=name, size=(256, 128), seg_size=(256, 128), runtime="torch")
    seg = build_segmenter(cfg, locations=ModelLocations(None, PACKAGED_DIR, False, PACKAGED_DIR))
    assert seg.fingerprint.startswith(f"{FOUR[name][0]}@{SHA256[MODELS[FOUR[name][0]].filename][:16]}")
    assert seg.feature_level == espnetv2.FEATURE_LEVEL
    rgb = next(iter_chunks(discover([videos_dir / "solidWhiteRight.mp4"])[0], 1)).rgb
    labels = seg.segment(rgb, (128, 256))[0]
    road, sky = 0, 10  # Cityscapes trainIds; a road-and-sky frame at every width
    assert (labels == road).mean() > 0.2 and (labels == sky).mean() > 0.1
    assert np.isin(labels, list(range(19)) + [255]).all()
