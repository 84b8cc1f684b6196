"""The flow-residual predictor: it starts as the flow predictor, its inputs, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cornermine.config import ScanConfig
from cornermine.errors import ModelError, UsageError
from cornermine.models import checkpoint
from cornermine.predict import flowres, predae
from cornermine.predict.flow import FlowPredictor
from cornermine.predict.registry import build_predictor
from cornermine.training.flowres import crop, mirror

pytestmark = pytest.mark.usefixtures("one_torch_thread")

H, W, N = 32, 64, 3


def panning_windows(batch: int = 2, n: int = N, step: int = 2, seed: int = 0) -> np.ndarray:
    """(batch, n, H, W) uint8: a smooth texture moving ``step`` px right per frame."""
    rng = np.random.default_rng(seed)
    import cv2

    base = cv2.GaussianBlur(rng.integers(0, 255, (H, W + 64), dtype=np.uint8), (7, 7), 0)
    frames = [base[:, 64 - step * t - 16:64 - step * t - 16 + W] for t in range(n + batch)]
    return np.stack([np.stack(frames[b:b + n]) for b in range(batch)])


def _generator(preset: str = "tiny", n: int = N, seed: int = 0) -> flowres.FlowResGenerator:
    torch.manual_seed(seed)
    return flowres.FlowResGenerator(flowres.make_arch(preset, n))


def test_the_untrained_model_is_exactly_the_flow_predictor():
    windows = panning_windows()
    pred = flowres.FlowResPredictor(_generator(), "0" * 64, torch.device("cpu"))
    np.testing.assert_array_equal(pred.predict(windows), FlowPredictor().predict(windows))
    assert pred.flows.shape == (2, H, W, 2)  # --seg-every reuses them, as with flow


def test_the_output_is_the_warped_frame_plus_the_residual():
    gen = _generator()
    with torch.no_grad():
        gen.head.bias.fill_(10 / 255)  # r = 10 grey levels everywhere, by hand
    packed = torch.from_numpy(flowres.flow_inputs(panning_windows(), FlowPredictor()))
    with torch.no_grad():
        out = gen(packed)
    torch.testing.assert_close(out, packed[:, N] + 10.0, rtol=0, atol=1e-4)


def test_flow_inputs_of_a_static_scene_are_the_frame_with_zero_flow_and_error():
    frame = panning_windows(batch=1, n=1)[0, 0]
    windows = np.stack([np.stack([frame] * N)] * 2)
    packed = flowres.flow_inputs(windows, FlowPredictor())
    assert packed.shape == (2, N + 4, H, W) and packed.dtype == np.float32
    np.testing.assert_array_equal(packed[:, :N], windows)
    np.testing.assert_array_equal(packed[:, N], np.broadcast_to(frame, (2, H, W)))
    assert not packed[:, N + 1:].any()  # flow x, flow y and its error are 0


def test_flow_inputs_hold_the_flow_and_its_error_on_the_last_step():
    windows = panning_windows(step=2)
    fp = FlowPredictor()
    packed = flowres.flow_inputs(windows, fp)
    np.testing.assert_array_equal(packed[:, N + 1], fp.flows[..., 0])
    np.testing.assert_array_equal(packed[:, N + 2], fp.flows[..., 1])
    # the texture moves right, so x_{t-1}(q) came from q - 2 in x_{t-2}: flow x ~ -2
    assert np.median(packed[:, N + 1, 4:-4, 8:-8]) == pytest.approx(-2.0, abs=0.25)
    rebuilt = np.stack([fp.warp(w[-2], f) for w, f in zip(windows, fp.flows)])
    np.testing.assert_array_equal(packed[:, N + 3], np.abs(windows[:, -1] - rebuilt.astype(np.float32)))


@pytest.mark.parametrize("preset", sorted(predae.PRESETS))
def test_shapes_and_sizes_of_the_presets(preset):
    gen = _generator(preset, 8)
    if preset == "small":
        assert 5e4 < checkpoint.count_parameters(gen) < 2e5
    packed = torch.rand(1, 8 + 4, 32, 64) * 255
    assert gen(packed).shape == (1, 32, 64)


def test_history_below_two_and_unknown_presets_are_usage_errors():
    with pytest.raises(UsageError, match="--history >= 2"):
        flowres.make_arch("small", 1)
    with pytest.raises(UsageError, match="--preset"):
        flowres.make_arch("huge", 8)


def test_mirror_flips_the_drawn_samples_and_crop_keeps_multiples_of_8():
    x = torch.arange(4 * 2 * 32 * 64, dtype=torch.float32).reshape(4, 2, 32, 64)
    y = x[:, -1].clone()
    rng = np.random.default_rng(1)
    flips = np.random.default_rng(1).random(4) < 0.5
    mx, my = mirror(x, y, rng)
    for k in range(4):
        want = x[k].flip(-1) if flips[k] else x[k]
        torch.testing.assert_close(mx[k], want)
        torch.testing.assert_close(my[k], want[-1])
    for seed in range(5):
        cx, cy = crop(x, y, np.random.default_rng(seed))
        assert cx.shape == (4, 2, 16, 32) and cy.shape == (4, 16, 32)
        top, left = divmod(int(cy[0, 0, 0].item()) % (32 * 64), 64)  # x's values are positions
        assert top % 8 == 0 and left % 8 == 0 and top + 16 <= 32 and left + 32 <= 64


def _save(path, n: int = N, size=(W, H)) -> flowres.FlowResGenerator:
    arch = flowres.make_arch("tiny", n)
    gen, disc = flowres.FlowResGenerator(arch), predae.Discriminator(arch)
    with torch.no_grad():
        gen.head.weight.normal_(0, 0.01)  # differ from the flow predictor
    prep = checkpoint.preprocess_dict(size, n, None, 10.0)
    flowres.save_checkpoint(path, arch, prep, gen, disc, {"train": {"epoch": 1}})
    return gen


def test_checkpoint_round_trip_through_build_predictor(tmp_path):
    path = tmp_path / "m.pt"
    gen = _save(path)
    cfg = ScanConfig(size=(W, H), history=N, predictor=f"flowres:{path}", device="cpu", patch=8)
    pred = build_predictor(cfg)
    windows = panning_windows(3)
    packed = torch.from_numpy(flowres.flow_inputs(windows, FlowPredictor()))
    with torch.no_grad():
        want = gen(packed).clamp(0, 255).numpy()
    np.testing.assert_array_equal(pred.predict(windows), want)
    assert pred.fingerprint == "flowres-" + predae.file_sha256(path)[:16]


def test_other_settings_other_kinds_and_another_flow_are_refused(tmp_path):
    path = tmp_path / "m.pt"
    _save(path)
    cfg = ScanConfig(size=(W, H), history=N, device="cpu", patch=8)
    with pytest.raises(ModelError, match="--history"):
        flowres.load_predictor(path, cfg.replace(history=4))
    with pytest.raises(ModelError, match="--predictor flowres:"):
        predae.load_predictor(path, cfg)  # an ae:PATH given a flowres model names the kind
    blob = torch.load(path, weights_only=True)
    blob["flow"] = "flow-dis-fast-v0"
    torch.save(blob, path)
    with pytest.raises(ModelError, match="trained on flow"):
        flowres.load_predictor(path, cfg)
