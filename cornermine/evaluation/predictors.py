"""How well do predictors predict? MSE, PSNR and SSIM per video (paper Table II).

``evaluate_predictors`` streams each video through the scan's preprocessing
and scores every predictor on the same (n previous frames, frame) pairs; the
training-free baselines ``last`` and ``flow`` are always included. With a
``leave_one_out`` training configuration it reproduces the paper's protocol:
for each video, train a model (an AE, a PredNet or both) on all the others,
test on it, and average.

Per video, each metric is the mean over its predicted frames (PSNR per frame,
capped at ``image_metrics.PSNR_CAP_DB`` for exact predictions); the summary is the
unweighted mean over videos, as the paper averages its three test videos.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cornermine.config import ScanConfig
from cornermine.errors import UsageError
from cornermine.predict.base import Predictor
from cornermine.predict.registry import build_predictor
from cornermine.video.discover import VideoRef, discover

log = logging.getLogger(__name__)

BASELINES = ("last", "flow")
METRICS = ("mse", "psnr", "ssim")


def evaluate_video(ref: VideoRef, predictors: dict[str, Predictor], cfg: ScanConfig) -> dict:
    """{name: {"mse", "psnr", "ssim", "frames"}} for one video; None where no frame was predicted.

    mse on the 0-255 scale, psnr in dB (max 255), ssim in [-1, 1].
    """
    # OpenCV here, not at import: `cornermine eval-predictor --help` reads BASELINES
    from cornermine.evaluation import image_metrics
    from cornermine.video.decode import iter_chunks, to_analysis_grey

    sums = {name: dict.fromkeys(METRICS, 0.0) for name in predictors}
    frames = 0
    streams = {name: pred.open_stream(cfg.history) for name, pred in predictors.items()}
    for chunk in iter_chunks(ref, batch=cfg.batch, fps=cfg.fps, image_fps=cfg.image_fps):
        grey = to_analysis_grey(chunk.rgb, cfg.size)
        for name, stream in streams.items():  # every stream scores the same frames
            pos, x_hat = stream.push(grey)
            if not len(pos):
                continue
            actual = grey[pos]
            m = image_metrics.mse(x_hat, actual)
            sums[name]["mse"] += float(m.sum())
            sums[name]["psnr"] += float(image_metrics.psnr_capped(m).sum())
            sums[name]["ssim"] += float(image_metrics.ssim(x_hat, actual).sum())
        frames += len(pos)  # the same for every stream
    out = {}
    for name, s in sums.items():
        out[name] = {k: (v / frames if frames else None) for k, v in s.items()}
        out[name]["frames"] = frames
    return out


def _mean(values: list) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def summarize(per_video: dict[str, dict[str, dict]], fingerprints: dict[str, str]) -> dict:
    """{video: {name: metrics}} -> {name: {mse, psnr, ssim, fingerprint, videos: {...}}}."""
    names: list[str] = []
    for res in per_video.values():
        names += [n for n in res if n not in names]
    report = {}
    for name in names:
        vids = {v: res[name] for v, res in per_video.items() if name in res}
        report[name] = {k: _mean([m[k] for m in vids.values()]) for k in METRICS}
        report[name]["fingerprint"] = fingerprints.get(name, name)
        report[name]["videos"] = vids
    return report


def _predictor_names(specs: Sequence[str], reserved: Sequence[str]) -> dict[str, str]:
    """spec -> display name: baselines by name, the only model of a kind by its kind
    (``ae``, ``prednet``) unless ``reserved``, other models by their spec."""
    kinds = [s.partition(":")[0] for s in specs if s not in BASELINES]
    names = {}
    for s in specs:
        kind = s.partition(":")[0]
        short = s in BASELINES or (kinds.count(kind) == 1 and kind not in reserved)
        names[s] = kind if short else s
    return names


def _build(specs: Sequence[str], cfg: ScanConfig,
           reserved: Sequence[str] = ()) -> dict[str, Predictor]:
    names = _predictor_names(specs, reserved)
    return {names[s]: build_predictor(cfg.replace(predictor=s)) for s in specs}


def evaluate_predictors(videos: Sequence[str | Path], specs: Sequence[str] = (),
                        cfg: ScanConfig | None = None, *, leave_one_out=None,
                        work_dir: str | Path | None = None, progress: bool = False) -> dict:
    """Score ``specs`` plus the baselines on ``videos``; see the module docstring.

    leave_one_out: a ``train.TrainConfig`` or a sequence of them, one per
    architecture (``arch`` "ae", "prednet"; size, history, fps, image_fps and
    device are taken from ``cfg``): per held-out video, one model of each is
    trained on the other videos, saved as ``loo_<arch>_<k>.pt`` in ``work_dir``
    (a temporary folder when None), and reported under its arch's name.
    Returns {"videos": [...], "leave_one_out": bool, "config": {...},
    "predictors": {name: {"mse", "psnr", "ssim", "fingerprint", "videos": {rel: ...}}}}.
    """
    cfg = cfg or ScanConfig()
    specs = list(dict.fromkeys([*BASELINES, *specs]))
    if cfg.history < 2:
        log.warning("--history %d < 2: the flow baseline is left out", cfg.history)
        specs.remove("flow")
    refs = discover(videos)
    if not refs:
        raise UsageError("no videos found in the given paths")
    loo = [leave_one_out] if dataclasses.is_dataclass(leave_one_out) else leave_one_out
    per_video: dict[str, dict] = {}
    fingerprints: dict[str, str] = {}
    if loo is None:
        predictors = _build(specs, cfg)
        fingerprints = {n: p.fingerprint for n, p in predictors.items()}
        for ref in refs:
            per_video[ref.rel_path] = evaluate_video(ref, predictors, cfg)
    else:
        if len(refs) < 2:
            raise UsageError("--leave-one-out needs at least two videos")
        archs = [t.arch for t in loo]
        with tempfile.TemporaryDirectory(prefix="cornermine-loo-") as tmp:
            folder = Path(work_dir or tmp)
            folder.mkdir(parents=True, exist_ok=True)
            for k, ref in enumerate(refs):
                predictors = _build(specs, cfg, reserved=archs)
                for tcfg in loo:
                    model = _train_fold(refs, k, tcfg, cfg, folder, progress)
                    pred = build_predictor(cfg.replace(predictor=f"{tcfg.arch}:{model}"))
                    predictors[tcfg.arch] = pred
                    fingerprints[f"{tcfg.arch}/{ref.rel_path}"] = pred.fingerprint
                per_video[ref.rel_path] = evaluate_video(ref, predictors, cfg)
        fingerprints.update({n: n for n in specs if n in BASELINES})
    report = summarize(per_video, fingerprints)
    for arch in ([] if loo is None else archs):
        report[arch]["fingerprint"] = {v: fingerprints[f"{arch}/{v}"] for v in per_video}
    return {"videos": [r.rel_path for r in refs], "leave_one_out": loo is not None,
            "config": {"size": list(cfg.size), "history": cfg.history, "fps": cfg.fps,
                       "image_fps": cfg.image_fps,
                       "train": None if loo is None else {t.arch: t.to_dict() for t in loo}},
            "predictors": report}


def _train_fold(refs: list[VideoRef], k: int, tcfg, cfg: ScanConfig, folder: Path,
                progress: bool) -> Path:
    """Train ``tcfg.arch`` on every video but ``refs[k]``; returns the checkpoint path."""
    from cornermine.training.run import (
        train,  # torch loads only when a model is trained
    )

    tcfg = dataclasses.replace(tcfg, size=cfg.size, history=cfg.history, fps=cfg.fps,
                               image_fps=cfg.image_fps, device=cfg.device)
    out = folder / f"loo_{tcfg.arch}_{k}.pt"
    others = [r.path for i, r in enumerate(refs) if i != k]
    log.info("leave-one-out %d/%d: training %s on %d video(s), testing on %s",
             k + 1, len(refs), tcfg.arch, len(others), refs[k].rel_path)
    train(others, out, tcfg, progress=progress)
    return out


def format_table(report: dict) -> str:
    """A fixed-width text table: one block per video, then the mean over videos."""
    preds = report["predictors"]
    rows = [f"{'video':<32} {'predictor':<12} {'frames':>6} {'MSE':>9} {'PSNR':>7} {'SSIM':>6}"]

    def fmt(v, spec):
        return format(v, spec) if v is not None else "-"

    for video in report["videos"]:
        for name, p in preds.items():
            m = p["videos"].get(video)
            if m is not None:
                rows.append(f"{video[-32:]:<32} {name[:12]:<12} {m['frames']:>6} "
                            f"{fmt(m['mse'], '9.2f'):>9} {fmt(m['psnr'], '7.2f'):>7} "
                            f"{fmt(m['ssim'], '6.3f'):>6}")
    label = "mean (leave-one-out)" if report["leave_one_out"] else "mean over videos"
    for name, p in preds.items():
        rows.append(f"{label:<32} {name[:12]:<12} {'':>6} {fmt(p['mse'], '9.2f'):>9} "
                    f"{fmt(p['psnr'], '7.2f'):>7} {fmt(p['ssim'], '6.3f'):>6}")
    return "\n".join(rows)
