"""CPU cost per frame of each pixel column that ``score_frames`` stores, one by one.

Usage: python bench/column_cost.py [VIDEO] [--frames 16] [--repeats 7] [--runtime auto]

``score_frames`` computes 17 columns from one chunk. Most of its work is shared: the float32
copies, the blurs of x_hat and x, the squared errors, the exposure fit. This bench times each
shared step once, then each column's own work on top of the steps it reads, on real frames at the
analysis size (the first ``--frames`` frames of VIDEO, default the shipped ``solidWhiteRight.mp4``;
16 is the scan's default ``--batch``). The class map comes from the scan's default segmenter; x_hat
is the previous frame carried by its DIS flow, and the splat prediction is the same warp with
nearest sampling. The costs do not depend on the pixel values, only on the sizes. Printed: the best
CPU time (``time.process_time``, all threads) of ``--repeats`` runs, per frame, for each step and
column, beside one whole ``score_frames`` call on the same arrays. The steps should add up to the
whole call; both sums are printed. CPU time is what a loaded machine disturbs least.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import best_cpu_ms, machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.relevance.keyframes import Keyframes  # noqa: E402
from cornermine.relevance.maps import warp_to_current  # noqa: E402
from cornermine.score import (  # noqa: E402
    RelevanceMaps,
    blur,
    exposure_corrected_error,
    exposure_eps,
    patch_sums,
    psnr,
    row_weights,
    score_frames,
    weighted_eps,
)
from cornermine.segment.base import relevant_mask, segment_with_features  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.video.decode import iter_chunks, to_analysis_grey  # noqa: E402
from cornermine.video.discover import discover  # noqa: E402

DEFAULT_VIDEO = Path(__file__).resolve().parents[1] / "examples" / "data" / "solidWhiteRight.mp4"


def chunk_inputs(video: Path, n: int, cfg: ScanConfig):
    """(x_hat, x, splat, relevant, maps) for ``n`` scored frames of ``video``, shaped as the scan
    hands them to ``score_frames``: (n, H, W) float32 predictions, uint8 frames, a bool mask."""
    ref = discover([video])[0]
    rgb, grey = [], []
    for c in iter_chunks(ref, 16, cfg.fps, cfg.image_fps):
        rgb.extend(c.rgb)
        grey.extend(to_analysis_grey(c.rgb, cfg.size))
        if len(rgb) > n:
            break
    rgb, grey = np.stack(rgb[:n + 1]), np.stack(grey[:n + 1])
    w, h = cfg.size
    labels, soft, _ = segment_with_features(build_segmenter(cfg, features=False), rgb[1:], (h, w),
                                            cfg.relevant_ids)
    mask = relevant_mask(labels, cfg.relevant_ids, labels.shape)
    kf = Keyframes(1)
    flows = [kf.flow_back(grey[i], grey[i - 1]) for i in range(1, n + 1)]
    pred = np.stack([warp_to_current(grey[i - 1].astype(np.float32), flows[i - 1], nearest=False)
                     for i in range(1, n + 1)])
    splat = np.stack([warp_to_current(grey[i - 1].astype(np.float32), flows[i - 1], nearest=True)
                      for i in range(1, n + 1)])
    carried = np.stack([mask[0]] + [warp_to_current(mask[i - 1], flows[i], nearest=True)
                                    for i in range(1, n)])
    consistent = mask & carried
    # As in a default scan: no --ignore-mask, the static-pixel estimate present (here: none found)
    # but left out of eps_prime_combined (no --auto-mask).
    maps = RelevanceMaps(soft=soft, consistent=consistent,
                         consistent_soft=np.minimum(soft, consistent.astype(np.float32)),
                         ignore_auto=np.zeros_like(mask), auto_in_combined=False)
    return pred, grey[1:], splat, mask, maps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=16, help="frames per score_frames call (the scan's --batch)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--runtime", default="auto", help="the segmenter's --runtime (default: the scan's)")
    args = ap.parse_args(argv)
    cfg = ScanConfig(runtime=args.runtime)
    pred, act_u8, splat, rel, maps = chunk_inputs(args.video, args.frames, cfg)
    n, h, _ = act_u8.shape
    k, p = cfg.blur, cfg.patch
    weights = row_weights(h)
    s: dict = {}  # the shared intermediates, filled by the steps in order

    def step_copies():
        s["pred"], s["act"] = np.asarray(pred, dtype=np.float32), np.asarray(act_u8, dtype=np.float32)

    def step_error():
        e = s["pred"] - s["act"]
        s["sq"] = e * e

    def step_blurs():
        s["pred_blur"], s["act_blur"] = blur(s["pred"], k), blur(s["act"], k)

    def step_error_blur():
        e = s["pred_blur"] - s["act_blur"]
        s["sq_blur"] = e * e

    def step_exposure():
        e = exposure_corrected_error(s["pred_blur"], s["act_blur"])
        s["sq_exposure"] = e * e

    def step_rows_blur():
        s["rel_sq_blur"] = s["sq_blur"] * rel
        s["rows_blur"] = s["rel_sq_blur"].sum(axis=2, dtype=np.float64)

    def step_rows_noblur():
        s["rows_noblur"] = (s["sq"] * rel).sum(axis=2, dtype=np.float64)

    steps = [
        ("float32 copies of x_hat and x", step_copies, "all"),
        ("e^2, unblurred", step_error, "mse, psnr, sse_rel, eps_prime_noblur"),
        ("blur x_hat and x (10x10 Gaussian)", step_blurs, "every blurred column"),
        ("e^2, blurred", step_error_blur, "eps_prime, its patches, mse_blur, soft, consistent, auto-ignore"),
        ("exposure fit, corrected e^2 (blurred)", step_exposure, "eps_prime_exposure, eps_prime_combined"),
        ("masked blurred e^2 and its row sums", step_rows_blur, "eps_prime, patches, sse_rel_blur"),
        ("masked unblurred e^2 row sums", step_rows_noblur, "sse_rel, eps_prime_noblur"),
    ]
    keep_auto = ~maps.ignore_auto

    def eps_prime():
        s["eps_prime"] = (s["rows_blur"] * weights).sum(axis=1)

    columns = [
        ("eps_prime", eps_prime),
        ("patch_eps_prime", lambda: patch_sums(s["rel_sq_blur"] * weights.astype(np.float32)[None, :, None], p)),
        ("mse", lambda: s["sq"].mean(axis=(1, 2), dtype=np.float64)),
        ("mse_blur", lambda: s["sq_blur"].mean(axis=(1, 2), dtype=np.float64)),
        ("psnr", lambda: psnr(s["sq"].mean(axis=(1, 2), dtype=np.float64))),
        ("rel_frac", lambda: rel.mean(axis=(1, 2), dtype=np.float64)),
        ("sse_rel", lambda: s["rows_noblur"].sum(axis=1)),
        ("sse_rel_blur", lambda: s["rows_blur"].sum(axis=1)),
        ("eps_prime_noblur", lambda: (s["rows_noblur"] * weights).sum(axis=1)),
        ("eps_prime_exposure", lambda: weighted_eps(s["sq_exposure"], rel, weights)),
        ("eps_prime_soft", lambda: weighted_eps(s["sq_blur"], maps.soft, weights)),
        ("eps_prime_consistent", lambda: weighted_eps(s["sq_blur"], maps.consistent, weights)),
        ("eps_prime_ignore (no --ignore-mask: a copy of eps_prime)", lambda: s["eps_prime"].copy()),
        ("eps_prime_auto_ignore", lambda: weighted_eps(s["sq_blur"], rel & keep_auto, weights)),
        ("eps_prime_combined", lambda: weighted_eps(s["sq_exposure"], maps.consistent_soft * True, weights)),
        ("ignore_frac", lambda: (~keep_auto).mean(axis=(1, 2), dtype=np.float64)),
        ("eps_prime_splat (own blur and exposure fit)",
         lambda: exposure_eps(blur(np.asarray(splat, dtype=np.float32), k), s["act_blur"], rel, weights)),
    ]
    step_ms = [(name, best_cpu_ms(fn, n, args.repeats, warm_up=True), used) for name, fn, used in steps]
    column_ms = [(name, best_cpu_ms(fn, n, args.repeats, warm_up=True)) for name, fn in columns]
    whole = best_cpu_ms(lambda: score_frames(pred, act_u8, rel, k, p, maps, splat), n, args.repeats, warm_up=True)
    shared, own = sum(ms for _, ms, _ in step_ms), sum(ms for _, ms in column_ms)
    print(machine_line())
    print(f"clip: frames 1-{n} of {args.video.name}; analysis {cfg.size[0]}x{cfg.size[1]}, blur {k}, "
          f"patch {p}, {100 * rel.mean():.1f} % relevant pixels; best of {args.repeats}, CPU ms per frame")
    print("shared steps (computed once per chunk):")
    for name, ms, used in step_ms:
        print(f"  {ms:7.2f}  {name:40s} read by: {used}")
    print("each column's own work, on top of the steps it reads:")
    for name, ms in column_ms:
        print(f"  {ms:7.2f}  {name}")
    print(f"sum: shared {shared:.2f} + columns {own:.2f} = {shared + own:.2f} ms; "
          f"one score_frames call on the same arrays: {whole:.2f} ms per frame")
    return 0


if __name__ == "__main__":
    sys.exit(main())
