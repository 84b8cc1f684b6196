"""Synthetic corner cases on real footage: does the scan find what it should, and ignore
what it should?

Takes real driving videos (default ``../shared/data/videos`` relative to the repo),
cuts clips out of them and inserts controlled events:

* **relevant**: an object (by default a car cut out of a real frame) suddenly
  appears in the lower, near part of the image and moves erratically; it
  vanishes as suddenly. Labelled positive, from the first frame that shows it
  to the first frame after it vanished.
* **sky**: the same object, same size and motion, high in the sky. Negative.
* **flash**: a sudden global brightness change over 2-3 frames. Negative.

It writes the clips and ``labels.csv`` (intervals, unit frames; relevant events
only) plus ``inserted.csv`` (every event), runs ``cornermine.api.scan`` and
``cornermine.evaluation.detection.evaluate --ablate``, asks the segmenter what it sees on the
inserted object, and prints the AUC table with the machine it ran on. Every
random choice comes from ``--seed``: the same seed writes the same clips and labels.

    python bench/synthetic_corner_cases.py                       # ESPNetv2 if found, else none
    python bench/synthetic_corner_cases.py --segmenter none --frames 40 --seed 3
    CORNERMINE_MODELS=/opt/models python bench/synthetic_corner_cases.py --videos my_drives/

Use it on your own recordings and models: if the full method does not beat D_MSE
here, where the answer is known, it will not on real incidents either.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig, parse_size
from cornermine.video import discover, iter_chunks, probe

REPO = Path(__file__).resolve().parent.parent
DEFAULT_VIDEOS = REPO.parent / "shared" / "data" / "videos"
# The dark sedan in frame 20 of the MIT clip vd_test_video.mp4 (1280x720), x0, y0, x1, y1.
# (ESPNetv2 at 512x256 calls 75-99 % of it "car" when pasted low in solidWhiteRight; the
# white car beside it, pasted there, is mostly "road": too little contrast with the asphalt.)
DEFAULT_CUTOUT = ("vd_test_video.mp4", 20, (805, 402, 948, 500))
KINDS = ("relevant", "sky", "flash")


@dataclass(frozen=True)
class Inserted:
    """One inserted event: frames ``start..end`` (clip frames, both included) show it."""

    clip: str
    kind: str
    start: int
    end: int


@dataclass
class BenchResult:
    """What a run produced; ``rows`` are the evaluate ablation rows as dicts."""

    work: str
    segmenter: str
    predictor: str
    seed: int
    n_clips: int
    n_frames: int
    events: list[dict]
    report: dict
    by_kind: list[dict]
    object_check: list[dict]
    seconds: dict = field(default_factory=dict)
    load: tuple[float, float] = (0.0, 0.0)  # 1-minute load average at the start and end


# --- the inserted object --------------------------------------------------------

def cutout_sprite(video: Path, frame: int, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (h, w, 3) uint8, alpha (h, w) float32) of the object in ``box`` of one frame.

    The object's outline comes from GrabCut initialised with the box (OpenCV's
    RNG seeded, so it is the same every time), softened by a 3-pixel blur.
    """
    ref = discover([video])[0]
    rgb = next(c.rgb[frame - c.frame[0]] for c in iter_chunks(ref, batch=32) if frame in c.frame)
    x0, y0, x1, y1 = box
    pad = 12
    X0, Y0 = max(0, x0 - pad), max(0, y0 - pad)
    crop = np.ascontiguousarray(rgb[Y0:y1 + pad, X0:x1 + pad])
    mask = np.zeros(crop.shape[:2], np.uint8)
    cv2.setRNGSeed(0)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(cv2.cvtColor(crop, cv2.COLOR_RGB2BGR), mask, (x0 - X0, y0 - Y0, x1 - x0, y1 - y0),
                bgd, fgd, 5, cv2.GC_INIT_WITH_RECT)
    alpha = np.isin(mask, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.float32)
    alpha = cv2.GaussianBlur(alpha, (0, 0), 1.0)
    ys, xs = np.nonzero(alpha > 0.5)
    sl = np.s_[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    return crop[sl], alpha[sl]


def drawn_sprite(width: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """A car-like shape seen from behind, drawn with OpenCV: body, rear window,
    tail lights, plate, tyres. Used when no cut-out source video is available."""
    h = int(width * 0.55)
    img = np.zeros((h, width, 3), np.uint8)
    a = np.zeros((h, width), np.uint8)
    body = np.array([[0.03, 0.45], [0.15, 0.08], [0.85, 0.08], [0.97, 0.45], [0.97, 0.88],
                     [0.03, 0.88]]) * [width, h]
    cv2.fillPoly(img, [body.astype(np.int32)], (150, 20, 25))
    cv2.fillPoly(a, [body.astype(np.int32)], 255)
    cv2.fillPoly(img, [(np.array([[0.2, 0.14], [0.8, 0.14], [0.88, 0.42], [0.12, 0.42]]) * [width, h]).astype(np.int32)],
                 (40, 45, 55))
    for x in (0.06, 0.78):
        cv2.rectangle(img, (int(x * width), int(0.5 * h)), (int((x + 0.16) * width), int(0.62 * h)), (230, 30, 20), -1)
    cv2.rectangle(img, (int(0.4 * width), int(0.62 * h)), (int(0.6 * width), int(0.74 * h)), (235, 235, 235), -1)
    for x in (0.06, 0.76):
        cv2.rectangle(img, (int(x * width), int(0.84 * h)), (int((x + 0.18) * width), h - 1), (20, 20, 20), -1)
        cv2.rectangle(a, (int(x * width), int(0.84 * h)), (int((x + 0.18) * width), h - 1), 255, -1)
    return img, a.astype(np.float32) / 255.0


def paste(frame: np.ndarray, sprite: np.ndarray, alpha: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """Alpha-blend ``sprite`` centred at (cx, cy) pixels into a copy of ``frame`` (clipped)."""
    out = frame.astype(np.float32)
    h, w = alpha.shape
    x0, y0 = int(round(cx - w / 2)), int(round(cy - h / 2))
    fx0, fy0 = max(0, x0), max(0, y0)
    fx1, fy1 = min(frame.shape[1], x0 + w), min(frame.shape[0], y0 + h)
    if fx1 <= fx0 or fy1 <= fy0:
        return frame
    a = alpha[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0, None]
    s = sprite[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0].astype(np.float32)
    out[fy0:fy1, fx0:fx1] = a * s + (1 - a) * out[fy0:fy1, fx0:fx1]
    return out.round().astype(np.uint8)


# --- where and when events happen -------------------------------------------------

def plan_events(clip: str, n_frames: int, history: int, rng: np.random.Generator) -> list[Inserted]:
    """One event of each kind, in random order, in three equal slots after the history.

    Each event is followed by at least two event-free frames, so the frame after
    it vanished belongs to no other event.
    """
    lo, hi = history + 2, n_frames - 2
    slot = (hi - lo) // 3
    if slot < 5:
        raise SystemExit(f"{clip}: {n_frames} frames are too few for three events after a "
                         f"history of {history}; use --frames {history + 2 + 15 + 2} or more")
    events = []
    for i, kind in enumerate(rng.permutation(KINDS)):
        dur = int(rng.integers(2, 4)) if kind == "flash" else min(int(rng.integers(6, 11)), slot - 3)
        start = lo + i * slot + int(rng.integers(0, max(1, slot - dur - 2)))
        events.append(Inserted(clip, str(kind), start, start + dur - 1))
    return events


def trajectory(kind: str, n: int, frame_wh: tuple[int, int], sprite_wh: tuple[int, int],
               rng: np.random.Generator) -> np.ndarray:
    """(n, 2) sprite centres in pixels: a random start in the kind's band, then
    erratic steps (about 5 % of the width per frame), kept inside the band.

    relevant: the sprite's bottom edge in the lowest 22 % of the frame;
    sky: its top edge in the top 8 %, horizontally in the middle third.
    """
    W, H = frame_wh
    w, h = sprite_wh
    if kind == "relevant":
        xlo, xhi, ylo, yhi = 0.22 * W, 0.78 * W, 0.78 * H - h / 2, 0.98 * H - h / 2
    else:
        xlo, xhi, ylo, yhi = 0.3 * W + w / 2, 0.7 * W - w / 2, 0.02 * H + h / 2, 0.08 * H + h / 2
    xlo, xhi = min(xlo, xhi), max(xlo, xhi)
    pts = np.empty((n, 2))
    pts[0] = rng.uniform(xlo, xhi), rng.uniform(ylo, yhi)
    for i in range(1, n):
        step = rng.normal(0.0, [0.05 * W, 0.015 * H])
        pts[i] = np.clip(pts[i - 1] + step, [xlo, ylo], [xhi, yhi])
    return pts


def scaled_sprite(sprite, alpha, frame_w: int, rng: np.random.Generator):
    """The sprite resized to 20-28 % of the frame width (aspect kept)."""
    w = int(round(frame_w * rng.uniform(0.20, 0.28)))
    h = max(2, int(round(w * alpha.shape[0] / alpha.shape[1])))
    return (cv2.resize(sprite, (w, h), interpolation=cv2.INTER_AREA),
            cv2.resize(alpha, (w, h), interpolation=cv2.INTER_AREA))


# --- rendering clips --------------------------------------------------------------

@dataclass
class _Plan:
    """How one clip's frames are altered: per clip frame, what to paste or brighten."""

    pastes: dict = field(default_factory=dict)  # frame -> (sprite, alpha, cx, cy, event index)
    gains: dict = field(default_factory=dict)  # frame -> (gain, offset)


def clip_plan(events: list[Inserted], frame_wh, sprite, alpha, rng) -> _Plan:
    plan = _Plan()
    for k, ev in enumerate(events):
        n = ev.end - ev.start + 1
        if ev.kind == "flash":
            gain, offset = rng.uniform(1.4, 1.7), rng.uniform(15, 35)
            plan.gains.update({f: (gain, offset) for f in range(ev.start, ev.end + 1)})
            continue
        spr, alp = scaled_sprite(sprite, alpha, frame_wh[0], rng)
        pts = trajectory(ev.kind, n, frame_wh, alp.shape[::-1], rng)
        for i, f in enumerate(range(ev.start, ev.end + 1)):
            plan.pastes[f] = (spr, alp, pts[i][0], pts[i][1], k)
    return plan


def render_clip(src: Path, first: int, n_frames: int, dest: Path, plan: _Plan,
                check_frames: dict[int, int]) -> tuple[int, dict]:
    """Write source frames first..first+n_frames-1, altered by ``plan``, as MP4 (mp4v).

    Returns (frames written, {event index: (composite rgb, object mask)}) for the
    frames listed in ``check_frames`` (clip frame -> event index).
    """
    ref = discover([src])[0]
    fps = cv2.VideoCapture(str(src)).get(cv2.CAP_PROP_FPS)
    writer, written, checks = None, 0, {}
    tmp = dest.with_name(f".{dest.stem}.tmp.mp4")
    for chunk in iter_chunks(ref, batch=16):
        for f_src, rgb in zip(chunk.frame.tolist(), chunk.rgb):
            f = f_src - first
            if f < 0:
                continue
            if f >= n_frames:
                break
            if writer is None:
                h, w = rgb.shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            if f in plan.gains:
                g, o = plan.gains[f]
                rgb = np.clip(rgb.astype(np.float32) * g + o, 0, 255).astype(np.uint8)
            if f in plan.pastes:
                spr, alp, cx, cy, k = plan.pastes[f]
                if f in check_frames:
                    mask = paste(np.zeros(rgb.shape[:2] + (3,), np.uint8), np.full_like(spr, 255), alp, cx, cy)
                    checks[k] = (None, mask[..., 0] > 127)
                rgb = paste(rgb, spr, alp, cx, cy)
                if f in check_frames:
                    checks[k] = (rgb.copy(), checks[k][1])
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            written += 1
        if written >= n_frames:
            break
    writer.release()
    os.replace(tmp, dest)
    return written, checks


def load_sprite(cutout: tuple[str, int, tuple[int, int, int, int]] | None, videos: list[Path]):
    """The cut-out object when its source video is among ``videos``, else the drawn car."""
    if cutout is not None:
        name, frame, box = cutout
        src = next((v for v in videos if v.name == name), None)
        if src is not None:
            return (*cutout_sprite(src, frame, box), f"cut-out from {name} frame {frame}")
    return (*drawn_sprite(), "drawn car")


def make_clips(videos: list[Path], clips_dir: Path, seed: int, frames: int, clips_per_video: int,
               history: int, cutout=DEFAULT_CUTOUT):
    """Write the clips; returns (events, object checks {clip: {event index: (rgb, mask)}}, sprite name)."""
    rng = np.random.default_rng(seed)
    sprite, alpha, sprite_name = load_sprite(cutout, videos)
    clips_dir.mkdir(parents=True, exist_ok=True)
    events, checks = [], {}
    for src in videos:
        ref = discover([src])[0]
        info = probe(ref)
        n_src = info.frame_count or sum(len(c.frame) for c in iter_chunks(ref, batch=64))
        n = min(frames, n_src)
        for c in range(clips_per_video):
            first = int(rng.integers(0, n_src - n + 1))
            name = f"{src.stem}_c{c}.mp4"
            evs = plan_events(name, n, history, rng)
            plan = clip_plan(evs, (info.width, info.height), sprite, alpha, rng)
            mid = {(e.start + e.end) // 2: k for k, e in enumerate(evs) if e.kind != "flash"}
            _, checks[name] = render_clip(src, first, n, clips_dir / name, plan, mid)
            events += evs
    return events, checks, sprite_name


def write_labels(events: list[Inserted], work: Path) -> Path:
    """labels.csv: relevant events, first visible frame .. first frame after they vanished;
    inserted.csv: every event as inserted (frames showing it)."""
    with open(work / "inserted.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["path", "kind", "start", "end", "unit"])
        w.writerows([e.clip, e.kind, e.start, e.end, "frames"] for e in events)
    path = work / "labels.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["path", "start", "end", "unit"])
        w.writerows([e.clip, e.start, e.end + 1, "frames"] for e in events if e.kind == "relevant")
    return path


def check_objects(checks: dict, events: list[Inserted], cfg: ScanConfig) -> list[dict]:
    """What the segmenter calls the inserted object's pixels, on the middle frame of each
    relevant and sky event: the fraction labelled a relevant class, and the commonest class."""
    from cornermine.config import CITYSCAPES_CLASSES
    from cornermine.segment import build_segmenter

    if cfg.segmenter == "none":
        return []
    seg = build_segmenter(cfg)
    w, h = cfg.size
    rows = []
    for clip, per in sorted(checks.items()):
        evs = [e for e in events if e.clip == clip]
        for k, (rgb, mask) in sorted(per.items()):
            small = cv2.resize(mask.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0.5
            labels = seg.segment(rgb[None], (h, w))[0][small]  # at the analysis size, as the scan
            rel = np.isin(labels, cfg.relevant_ids).mean()
            ids, counts = np.unique(labels, return_counts=True)
            top = int(ids[np.argmax(counts)])
            rows.append({"clip": clip, "kind": evs[k].kind, "relevant_frac": float(rel),
                         "commonest": CITYSCAPES_CLASSES[top] if top < 19 else "void"})
    return rows


# --- scan, evaluate, and the table --------------------------------------------------

def frame_kinds(clips: np.ndarray, frames: np.ndarray, events: list[Inserted]) -> np.ndarray:
    """(N,) kind of each frame (clip file name, frame index): the event it belongs to
    (first visible frame .. first frame after it vanished), else ``background``."""
    kinds = np.full(len(frames), "background", dtype=object)
    for e in events:
        kinds[(clips == e.clip) & (frames >= e.start) & (frames <= e.end + 1)] = e.kind
    return kinds


def auc_by_kind(out: Path, events: list[Inserted], cfg) -> list[dict]:
    """Per score row: AUC of relevant frames against background, sky and flash frames alone."""
    import pyarrow.parquet as pq

    from cornermine.evaluation.detection import load_frames, roc_auc, score_rows

    df, meta = load_frames(out)
    paths = pq.read_table(out / "corpus.parquet", columns=["video_id", "path"]).to_pandas()
    clip_of = {v: Path(p).name for v, p in zip(paths["video_id"], paths["path"])}
    kinds = frame_kinds(df["video_id"].map(clip_of).to_numpy(), df["frame"].to_numpy(), events)
    rows = score_rows(df, cfg, meta)
    out_rows = []
    for r in rows[1:] or rows:
        ok = np.isfinite(r.values)
        d = {"name": r.name}
        for neg in ("background", "sky", "flash"):
            sel = ok & np.isin(kinds, ["relevant", neg])
            d[neg] = roc_auc(r.values[sel], kinds[sel] == "relevant")
        out_rows.append(d)
    return out_rows


def run_benchmark(videos: list[Path], work: Path, *, seed: int = 0, segmenter: str = "auto",
                  predictor: str = "flow", frames: int = 64, clips_per_video: int = 2,
                  size: tuple[int, int] = (512, 256), seg_size: tuple[int, int] = (512, 256),
                  smooth: float = 0.2, top: int | None = None, min_gap: float = 0.4,
                  cutout=DEFAULT_CUTOUT, progress: bool = False, seg_every: int = 1,
                  runtime: str = "auto") -> BenchResult:
    """Make the clips and labels in ``work``, scan them, evaluate; returns the numbers."""
    from cornermine.api import scan
    from cornermine.evaluation.detection import EvalConfig, evaluate
    from cornermine.events import Selection

    work = Path(work)
    segmenter = pick_segmenter(segmenter)
    cfg = ScanConfig(predictor=predictor, segmenter=segmenter, size=size, seg_size=seg_size,
                     smooth=smooth, seg_every=seg_every, runtime=runtime)
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    events, checks, sprite_name = make_clips(videos, work / "clips", seed, frames, clips_per_video,
                                             cfg.history, cutout)
    labels = write_labels(events, work)
    t1 = time.perf_counter()
    summary = scan([work / "clips"], work / "out", cfg, progress=progress)
    if summary.failures:
        raise SystemExit(f"scan failed for {len(summary.failures)} clip(s): {summary.failures[0]}")
    t2 = time.perf_counter()
    n_rel = sum(e.kind == "relevant" for e in events)
    ecfg = EvalConfig(unit="frames", ablate=True,
                      selection=Selection(top=top or n_rel, min_gap=min_gap))
    report = evaluate(work / "out", labels, ecfg, plot_dir=work / "plots").to_dict()
    by_kind = auc_by_kind(work / "out", events, ecfg)
    t3 = time.perf_counter()
    check = check_objects(checks, events, cfg)
    t4 = time.perf_counter()
    result = BenchResult(
        work=str(work), segmenter=segmenter, predictor=predictor, seed=seed,
        n_clips=len({e.clip for e in events}), n_frames=summary.frames_scanned,
        events=[asdict(e) for e in events], report=report, by_kind=by_kind, object_check=check,
        seconds={"make_clips": t1 - t0, "scan": t2 - t1, "evaluate": t3 - t2,
                 "object_check": t4 - t3, "total": t4 - t0},
        load=(load_start, os.getloadavg()[0]))
    result.report["sprite"] = sprite_name
    (work / "result.json").write_text(json.dumps(asdict(result), indent=2, default=str))
    return result


def pick_segmenter(spec: str) -> str:
    """``auto``: ESPNetv2 when its weights are on this machine (no download), else ``none``."""
    if spec != "auto":
        return spec
    from cornermine.models import registry

    loc = registry.default_locations()
    try:
        found = registry.find_weights(registry.get_card("espnetv2"), loc)
    except Exception:  # noqa: BLE001 - a corrupt file counts as absent here
        found = None
    return "espnetv2" if found else "none"


def machine() -> str:
    import sklearn

    return machine_line().removeprefix("machine: ") + (
        f"; numpy {np.__version__}, scikit-learn {sklearn.__version__}")


def _f(x) -> str:
    return "  n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3f}"


def format_result(r: BenchResult) -> str:
    rep = r.report
    n_ev = {k: sum(e["kind"] == k for e in r.events) for k in KINDS}
    lines = [
        f"synthetic corner cases: {r.n_clips} clips, {r.n_frames} frames, seed {r.seed}; "
        f"inserted {n_ev['relevant']} relevant, {n_ev['sky']} sky, {n_ev['flash']} flash events "
        f"({rep.get('sprite')})",
        f"predictor {r.predictor}, segmenter {r.segmenter}; normalize {rep['normalize']}; "
        f"{rep['n_frames']} frames evaluated ({rep['n_positive']} positive), "
        f"{rep['n_excluded_null']} without a score excluded",
        "",
        f"{'score':<38} {'AUC':>6} {'AP':>6} {'recall@' + str(rep['top']):>9}   "
        f"AUC vs: {'backgr.':>7} {'sky':>6} {'flash':>6}",
    ]
    kinds = {d["name"]: d for d in r.by_kind}
    for a in rep["ablation"]:
        k = kinds.get(a["name"], {})
        lines.append(f"{a['name']:<38} {_f(a['auc']):>6} {_f(a['ap']):>6} {_f(a['event_recall']):>9}   "
                     f"        {_f(k.get('background')):>7} {_f(k.get('sky')):>6} {_f(k.get('flash')):>6}")
    for c in r.object_check:
        lines.append(f"segmenter on the inserted object ({c['clip']}, {c['kind']}): "
                     f"{100 * c['relevant_frac']:.0f} % relevant, mostly {c['commonest']}")
    if r.object_check:
        for kind in ("relevant", "sky"):
            v = [c["relevant_frac"] for c in r.object_check if c["kind"] == kind]
            if v:
                lines.append(f"  mean relevant fraction of the object, {kind} events: {100 * np.mean(v):.0f} %")
    sec = r.seconds
    lines += ["", f"time: {sec['total']:.1f} s (clips {sec['make_clips']:.1f}, scan {sec['scan']:.1f}, "
                  f"evaluate {sec['evaluate']:.1f}, object check {sec['object_check']:.1f}); peak RSS "
                  f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB",
              f"machine: {machine()}; load average {r.load[0]:.1f} at the start, "
              f"{r.load[1]:.1f} at the end", f"files: {r.work}"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS, help="folder or file(s) of real driving video")
    ap.add_argument("--work", type=Path, default=None, help="output folder (default: a new temp folder)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--segmenter", default="auto", help="auto | espnetv2 | none | torchscript:PATH ...")
    ap.add_argument("--predictor", default="flow", help="last | flow | ae:PATH")
    ap.add_argument("--frames", type=int, default=64, help="frames per clip (fewer if the source is shorter)")
    ap.add_argument("--clips-per-video", type=int, default=2)
    ap.add_argument("--size", default="512x256", help="analysis size WxH")
    ap.add_argument("--seg-size", default="512x256", help="segmentation input size WxH")
    ap.add_argument("--smooth", type=float, default=0.2, help="seconds of the smoothed-eps row")
    ap.add_argument("--top", type=int, default=None, help="event budget (default: number of relevant events)")
    ap.add_argument("--min-gap", type=float, default=0.4, help="seconds between selected events")
    ap.add_argument("--drawn", action="store_true", help="insert the drawn car instead of the cut-out")
    ap.add_argument("--seg-every", type=int, default=1, help="keyframe segmentation every K frames")
    ap.add_argument("--runtime", default="auto", help="segmenter runtime (auto | torch | openvino ...)")
    args = ap.parse_args(argv)
    import tempfile

    videos = sorted(args.videos.glob("*")) if args.videos.is_dir() else [args.videos]
    videos = [v for v in videos if v.suffix.lower() in (".mp4", ".mov", ".avi", ".mkv")]
    if not videos:
        print(f"no videos in {args.videos}", file=sys.stderr)
        return 2
    work = args.work or Path(tempfile.mkdtemp(prefix="cornermine-synth-"))
    res = run_benchmark(videos, work, seed=args.seed, segmenter=args.segmenter, predictor=args.predictor,
                        frames=args.frames, clips_per_video=args.clips_per_video,
                        size=parse_size(args.size), seg_size=parse_size(args.seg_size),
                        smooth=args.smooth, top=args.top, min_gap=args.min_gap,
                        cutout=None if args.drawn else DEFAULT_CUTOUT, seg_every=args.seg_every,
                        runtime=args.runtime)
    print(format_result(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
