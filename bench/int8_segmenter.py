"""INT8 segmentation by NNCF post-training quantisation for OpenVINO: its speed and its class-map
agreement with float32, on frames of the shipped clips.

Usage: pip install nncf && python bench/int8_segmenter.py [--sizes 512x256,1024x512]

The ESPNetv2 weights are exported to OpenVINO as a scan exports them, then quantised
(``nncf.quantize``, mixed preset) with 32 calibration frames (every 7th of solidWhiteRight, every
3rd of vd_test_video); up to 40 other frames (29 of the shipped clips) measure float32 and INT8 in this
process: CPU ms per frame (both threads) and the share of identical labels. cornermine would
turn INT8 on only at >= 99.5 % agreement and a faster network.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from cornermine.config import parse_size  # noqa: E402
from cornermine.models import loading  # noqa: E402
from cornermine.models.registry import default_locations, get_card, resolve_weights  # noqa: E402
from cornermine.segment.base import preprocess  # noqa: E402
from cornermine.video.decode import iter_chunks  # noqa: E402
from cornermine.video.discover import discover  # noqa: E402

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "data"


def frames(path: Path, step: int, n: int, skip: int = 0) -> list[np.ndarray]:
    """Every ``step``-th frame of ``path`` from frame ``skip`` on, at most ``n``, RGB."""
    out = []
    for chunk in iter_chunks(discover([path])[0], batch=8):
        out += [f for i, f in zip(chunk.frame, chunk.rgb) if i >= skip and (i - skip) % step == 0]
        if len(out) >= n:
            break
    return out[:n]


def main() -> None:
    import nncf
    import openvino as ov

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="512x256,1024x512")
    args = ap.parse_args()
    print(machine_line())
    card = get_card("espnetv2")
    loc = default_locations()
    weights = resolve_weights(card, models_dir=loc.models_dir, cache_dir=loc.cache_dir,
                              allow_download=loc.allow_download, packaged_dir=loc.packaged_dir)
    model = loading.fuse_conv_bn(loading.load_strict(card.build(), weights)).eval()
    swr, vd = CLIPS / "solidWhiteRight.mp4", CLIPS / "vd_test_video.mp4"
    calib = frames(swr, 7, 24) + frames(vd, 3, 8)
    test = frames(swr, 10, 20, skip=5) + frames(vd, 4, 20, skip=2)
    core = ov.Core()
    for size in args.sizes.split(","):
        w, h = parse_size(size)
        cal = [preprocess(f[None], (w, h), card.mean, card.std).numpy() for f in calib]
        xs = [preprocess(f[None], (w, h), card.mean, card.std).numpy() for f in test]
        fp32 = ov.convert_model(model, example_input=torch.zeros(1, 3, h, w))
        t0 = time.perf_counter()
        int8 = nncf.quantize(fp32, nncf.Dataset(cal), subset_size=len(cal),
                             preset=nncf.QuantizationPreset.MIXED)
        quantise_s = time.perf_counter() - t0
        got = {}
        for name, m in (("fp32", fp32), ("int8", int8)):
            request = core.compile_model(m, "CPU", {"INFERENCE_NUM_THREADS": 2,
                                                    "PERFORMANCE_HINT": "LATENCY"}).create_infer_request()
            request.infer({0: xs[0]})  # warm-up
            c0 = time.process_time()
            labels = np.concatenate([np.array(request.infer({0: x})[0]).argmax(1) for x in xs])
            got[name] = (labels, 1000 * (time.process_time() - c0) / len(xs))
        agree = 100 * (got["fp32"][0] == got["int8"][0]).mean()
        print(f"{w}x{h}: quantisation {quantise_s:.0f} s; fp32 {got['fp32'][1]:.0f} ms CPU per frame, "
              f"int8 {got['int8'][1]:.0f} ms ({got['fp32'][1] / got['int8'][1]:.2f}x); labels "
              f"identical {agree:.2f} % of {len(xs)} frames", flush=True)


if __name__ == "__main__":
    main()
