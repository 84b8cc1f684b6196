"""PredNet: parameter counts, causality, streaming state, checkpoints, loss and schedule."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cornermine.config import ScanConfig
from cornermine.errors import ModelError, UsageError
from cornermine.models import checkpoint
from cornermine.predict import predae, prednet
from cornermine.predict.registry import build_predictor
from cornermine.training.prednet import prednet_lr, sequence_loss
from cornermine.training.run import TrainConfig

SIZE = (64, 32)  # (W, H)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(preset: str = "tiny", seed: int = 0) -> prednet.PredNet:
    torch.manual_seed(seed)
    return prednet.PredNet(prednet.make_arch(preset)).eval()


def test_greyscale_paper_preset_has_table_iis_6909818_parameters_and_rgb_does_not():
    assert checkpoint.count_parameters(prednet.PredNet(prednet.make_arch("paper"))) == 6_909_818
    rgb = prednet.PredNetArch("rgb", (3, 48, 96, 192), (3, 48, 96, 192))
    assert checkpoint.count_parameters(prednet.PredNet(rgb)) == 6_915_948


def test_one_conv_lstm_gate_set_counts_like_four_keras_convolutions():
    # layer 3 of the paper preset: input R 192 + E 2*192, 4 gates of 3x3 convs to 192
    cell = prednet.make_arch("paper")
    layer = prednet.PredNet(cell).layers[3]
    assert checkpoint.count_parameters(layer.cell) == 4 * (576 * 192 * 9 + 192)


@pytest.mark.parametrize("preset", sorted(prednet.PRESETS))
def test_shapes_range_and_causality(preset):
    model = _model(preset)
    frames = torch.rand(2, 4, 32, 64) * 255
    with torch.no_grad():
        preds, errors = model(frames)
        changed = frames.clone()
        changed[:, 2] = 255 - changed[:, 2]
        preds2, _ = model(changed)
    assert preds.shape == (2, 4, 32, 64) and errors.shape == (2, 4, model.arch.layers)
    assert torch.isfinite(preds).all() and preds.min() >= 0 and preds.max() <= 255
    # x_hat_t uses frames before t only: changing frame 2 leaves predictions 0..2 unchanged
    torch.testing.assert_close(preds2[:, :3], preds[:, :3], rtol=0, atol=0)
    assert not torch.equal(preds2[:, 3], preds[:, 3])


def test_odd_sizes_are_refused():
    with pytest.raises(UsageError, match="divisible by 4"):
        _model().initial_state(1, 30, 64)
    with pytest.raises(UsageError):
        TrainConfig(size=(60, 32), arch="prednet", preset="paper")


def _predictor(model) -> prednet.PredNetPredictor:
    return prednet.PredNetPredictor(model, "0" * 64, torch.device("cpu"))


def test_the_stream_does_not_depend_on_chunk_sizes_and_matches_the_sequence_model():
    model = _model()
    grey = np.random.default_rng(0).integers(0, 256, (11, 32, 64), dtype=np.uint8)
    results = []
    for chunk in (1, 3, 11):
        stream = _predictor(model).open_stream(2)
        parts = [stream.push(grey[s:s + chunk]) for s in range(0, 11, chunk)]
        pos = np.concatenate([p + s for (p, _), s in zip(parts, range(0, 11, chunk))])
        results.append((pos, np.concatenate([x for _, x in parts])))
    for pos, x_hat in results:
        np.testing.assert_array_equal(pos, np.arange(2, 11))  # the first n = 2 get none
        np.testing.assert_array_equal(x_hat, results[0][1])
    with torch.no_grad():
        whole, _ = model(torch.from_numpy(grey).float()[None])
    np.testing.assert_allclose(results[0][1], whole[0, 2:].numpy(), atol=1e-3)


def test_unwanted_frames_still_advance_the_state():
    model = _model()
    grey = np.random.default_rng(1).integers(0, 256, (6, 32, 64), dtype=np.uint8)
    full = _predictor(model).open_stream(2).push(grey)
    replay = _predictor(model).open_stream(2)
    pos, x_hat = replay.push(grey[:3], np.zeros(3, bool))  # committed frames: replayed only
    assert len(pos) == 0 and x_hat.shape == (0, 32, 64)
    pos, x_hat = replay.push(grey[3:])
    np.testing.assert_array_equal(pos + 3, full[0][1:])
    np.testing.assert_array_equal(x_hat, full[1][1:])


def _save(path, history=2, size=SIZE):
    model = _model()
    prep = checkpoint.preprocess_dict(size, history, None, 10.0)
    prednet.save_checkpoint(path, model.arch, prep, model, {"train": {"epoch": 1}})
    return model


def test_checkpoint_reloads_to_identical_outputs_with_weights_only(tmp_path):
    path = tmp_path / "p.pt"
    _save(path)
    blob = torch.load(path, weights_only=True)
    assert blob["format"] == prednet.CHECKPOINT_FORMAT and blob["preprocess"]["greyscale"]
    cfg = ScanConfig(size=SIZE, history=2, predictor=f"prednet:{path}", device="cpu", patch=8)
    grey = np.random.default_rng(2).integers(0, 256, (5, 32, 64), dtype=np.uint8)
    first, again = build_predictor(cfg), build_predictor(cfg)
    assert first.fingerprint == "prednet-" + predae.file_sha256(path)[:16]
    a, b = first.open_stream(2).push(grey), again.open_stream(2).push(grey)
    np.testing.assert_array_equal(a[1], b[1])


def test_mismatched_preprocessing_and_other_checkpoints_are_model_errors(tmp_path):
    path = tmp_path / "p.pt"
    _save(path)
    with pytest.raises(ModelError, match="--history 2"):
        build_predictor(ScanConfig(size=SIZE, history=3, predictor=f"prednet:{path}"))
    with pytest.raises(ModelError, match="--size 64x32"):
        build_predictor(ScanConfig(size=(128, 64), history=2, predictor=f"prednet:{path}"))
    arch = predae.make_arch("tiny", 2)
    predae.save_checkpoint(tmp_path / "ae.pt", arch, checkpoint.preprocess_dict(SIZE, 2, None, 10.0),
                           predae.Generator(arch), predae.Discriminator(arch), {})
    with pytest.raises(ModelError, match="holds a ae model; use --predictor ae:"):
        build_predictor(ScanConfig(size=SIZE, history=2, predictor=f"prednet:{tmp_path}/ae.pt"))
    with pytest.raises(ModelError, match="does not exist"):
        build_predictor(ScanConfig(predictor=f"prednet:{tmp_path}/none.pt"))


@pytest.mark.parametrize("spec", ["prednet", "prednet:", "last:x", "lstm:x"])
def test_malformed_predictor_specs_are_usage_errors(spec):
    with pytest.raises(UsageError, match="unknown --predictor"):
        build_predictor(ScanConfig(predictor=spec))


def test_sequence_loss_weights_layer_0_by_1_upper_layers_by_the_weight_and_drops_t0():
    errors = torch.tensor([[[9.0, 9.0], [1.0, 10.0], [3.0, 20.0]]])  # (B=1, T=3, L=2)
    assert sequence_loss(errors, 0.0).item() == pytest.approx((1 + 3) / 2)
    assert sequence_loss(errors, 0.1).item() == pytest.approx((2 + 5) / 2)


def test_learning_rate_is_1e3_then_1e4_for_the_second_half():
    cfg = TrainConfig(size=SIZE, arch="prednet", preset="tiny", epochs=4)
    assert [prednet_lr(cfg, e) for e in (0, 1.9, 2, 3.5)] == pytest.approx([1e-3, 1e-3, 1e-4, 1e-4])


def test_checkpointed_steps_give_the_gradients_of_the_plain_graph(monkeypatch):
    """Training checkpoints every time step (bounded memory); the gradients stay the same."""
    from cornermine.predict import prednet as module

    torch.manual_seed(0)
    model = _model("tiny").train()
    x = torch.rand(2, 5, 16, 32) * 255
    calls = []
    real = module.checkpoint
    monkeypatch.setattr(module, "checkpoint", lambda *a, **k: calls.append(1) or real(*a, **k))

    def grads():
        model.zero_grad()
        preds, errors = model(x)
        (errors[:, 1:, 0].mean() + preds.mean() / 255).backward()
        return [p.grad.clone() for p in model.parameters()]

    with_ckpt = grads()
    assert len(calls) == 5  # one checkpoint per time step
    monkeypatch.setattr(module, "checkpoint", lambda fn, *a, **k: fn(*a))  # the plain graph
    plain = grads()
    for a, b in zip(with_ckpt, plain):
        torch.testing.assert_close(a, b)
    calls.clear()
    monkeypatch.setattr(module, "checkpoint", lambda *a, **k: calls.append(1) or real(*a, **k))
    with torch.no_grad():
        model(x)
    model.eval()
    model(x)
    assert calls == []  # nothing to keep without gradients, or in eval mode


def test_auto_preset_is_small_on_a_cpu():
    cfg = TrainConfig(size=(64, 32), arch="prednet", device="cpu")
    assert cfg.preset == "small" and cfg.to_dict()["preset"] == "small"
    assert TrainConfig(size=(64, 32), arch="prednet", device="cpu", preset="paper").preset == "paper"
