"""The predictive autoencoder: shapes, presets, checkpoints, config checks, schedules."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cornermine.config import ScanConfig
from cornermine.errors import ModelError, UsageError
from cornermine.models import checkpoint
from cornermine.predict import predae
from cornermine.training.run import paper_generator_lr
from cornermine.training.samples import shuffle_buffer

SIZE = (64, 32)  # (W, H)


# Small tensors: one thread avoids oversubscription stalls on a busy machine.
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _nets(preset: str = "tiny", history: int = 3, residual: bool = True, seed: int = 0):
    torch.manual_seed(seed)
    arch = predae.make_arch(preset, history, residual)
    return arch, predae.Generator(arch), predae.Discriminator(arch)


def _save(path, history: int = 3, size=SIZE, residual: bool = True):
    arch, gen, disc = _nets(history=history, residual=residual)
    with torch.no_grad():  # make the model differ from copy-last
        gen.decoder.head.weight.normal_(0, 0.01)
    prep = checkpoint.preprocess_dict(size, history, None, 10.0)
    predae.save_checkpoint(path, arch, prep, gen, disc, {"train": {"epoch": 1}})
    return gen


def test_paper_preset_has_the_papers_size_and_small_is_small():
    for preset, lo, hi in (("paper", 7.0e6, 7.4e6), ("small", 5e4, 2e5)):
        arch = predae.make_arch(preset, 8)
        assert lo < checkpoint.count_parameters(predae.Generator(arch)) < hi


@pytest.mark.parametrize("preset", sorted(predae.PRESETS))
@pytest.mark.parametrize("residual", [True, False])
def test_shapes_and_finite_outputs(preset, residual):
    _, gen, disc = _nets(preset, 3, residual)
    x = torch.rand(2, 3, 32, 64) * 255
    y = gen(x)
    assert y.shape == (2, 32, 64) and torch.isfinite(y).all()
    d = disc(y)
    assert d.shape == (2, 4, 8)  # one decision per 8 x 8 patch


def test_untrained_residual_model_copies_the_last_frame():
    _, gen, _ = _nets()
    x = torch.randint(0, 256, (2, 3, 32, 64)).float()
    assert torch.allclose(gen(x), x[:, -1], atol=1e-4)


def test_unknown_preset_and_bad_size_are_usage_errors():
    with pytest.raises(UsageError):
        predae.make_arch("huge", 8)
    with pytest.raises(UsageError):
        predae.check_size((60, 32))


def test_checkpoint_round_trip_gives_identical_predictions(tmp_path):
    path = tmp_path / "m.pt"
    gen = _save(path)
    cfg = ScanConfig(size=SIZE, history=3, predictor=f"ae:{path}", device="cpu", patch=8)
    pred = predae.load_predictor(path, cfg)
    windows = np.random.default_rng(0).integers(0, 256, (5, 3, 32, 64), dtype=np.uint8)
    got = pred.predict(windows)
    with torch.no_grad():
        want = gen(torch.from_numpy(windows).float()).clamp(0, 255).numpy()
    assert got.dtype == np.float32 and got.shape == (5, 32, 64)
    np.testing.assert_array_equal(got, want)
    assert pred.fingerprint == "ae-" + predae.file_sha256(path)[:16]


@pytest.mark.parametrize("change, flag", [({"history": 4}, "--history"),
                                          ({"size": (128, 64)}, "--size"),
                                          ({"fps": 5.0}, "--fps")])
def test_a_scan_with_other_settings_is_refused(tmp_path, change, flag):
    path = tmp_path / "m.pt"
    _save(path)
    cfg = ScanConfig(size=SIZE, history=3, device="cpu", patch=8).replace(**change)
    with pytest.raises(ModelError, match=flag):
        predae.load_predictor(path, cfg)


def test_missing_corrupt_and_foreign_files_are_model_errors(tmp_path):
    cfg = ScanConfig(size=SIZE, history=3, device="cpu", patch=8)
    with pytest.raises(ModelError, match="does not exist"):
        predae.load_predictor(tmp_path / "nope.pt", cfg)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match="not a readable"):
        predae.load_predictor(bad, cfg)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ModelError, match="not a cornermine predictor"):
        predae.load_predictor(foreign, cfg)
    truncated = tmp_path / "cut.pt"
    _save(truncated)
    truncated.write_bytes(truncated.read_bytes()[:500])
    with pytest.raises(ModelError):
        predae.load_predictor(truncated, cfg)


def test_weights_that_do_not_fit_the_architecture_are_model_errors(tmp_path):
    path = tmp_path / "m.pt"
    _save(path)
    blob = torch.load(path, weights_only=True)
    blob["arch"]["widths"] = [8, 8, 8]
    torch.save(blob, path)
    cfg = ScanConfig(size=SIZE, history=3, device="cpu", patch=8)
    with pytest.raises(ModelError, match="do not match"):
        predae.load_predictor(path, cfg)


def test_paper_learning_rate_cycle_by_hand():
    assert paper_generator_lr(0.0) == pytest.approx(1e-7)
    # the peak of the first cycle, after ten x0.85 decays of the amplitude 6e-7
    assert paper_generator_lr(10.0) == pytest.approx(1e-7 + 6e-7 * 0.85**10)
    assert paper_generator_lr(5.0) == pytest.approx(1e-7 + 6e-7 * 0.5 * 0.85**5)
    assert paper_generator_lr(20.0) == pytest.approx(1e-7)


def test_shuffle_buffer_is_a_bounded_permutation():
    held = []

    def items():
        for i in range(100):
            held.append(i)
            yield i

    out = []
    for v in shuffle_buffer(items(), 8, np.random.default_rng(0)):
        out.append(v)
        assert len(held) - len(out) <= 8  # never more than 8 waiting
    assert sorted(out) == list(range(100)) and out != list(range(100))
