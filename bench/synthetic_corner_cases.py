"""Synthetic corner cases on mixed footage: does the scan find what it should, and
ignore the distractors that real dashcam video has?

Clips are cut from real driving videos (default ``examples/data``, the shipped clips) and
rendered from five procedural road cameras of different brightness, texture,
sensor noise and speed (``corner_scenes.CAMERAS``), so their baseline error
differs a lot, as in a mixed archive. One real clip and one synthetic camera
are seen past a hood with a wiper. Every clip has a car ahead for its whole
length, one inserted event of each of the original kinds, in random order, and a
share of the object-behaviour kinds (``corner_scenes.BEHAVIOUR_KINDS``, each dealt to one
real stretch and ``BEHAVIOUR_REPS`` synthetic cameras per seed, so the scan stays short):

* positives: ``relevant`` (a car cut out of a real frame appears suddenly low in
  the image, moves erratically and vanishes), ``fall`` (a pedestrian or cyclist
  falls over within 1-2 frames), ``stop`` (a crossing car or pedestrian stops dead),
  ``touch`` (two road users converge and touch, one jolts away), ``cutin`` (a near car
  cuts in within 2-3 frames);
* negatives: ``constvel`` (a car entering and crossing at constant velocity),
  ``occlusion`` (a large vehicle passing close at constant speed), ``shake``
  (camera jitter over 3-5 frames), ``shadow`` (a vehicle-shaped shadow
  flickering on the road, no vehicle in view), ``exposure`` (brightness ramping over 2-4 frames,
  with the car ahead in view), ``wiper`` (hood clips: the wiper sweeps), ``dense``
  (3-5 road users crossing at once at constant velocities), ``overtake`` (a cyclist at the
  roadside overtaken at a normal speed), ``turn`` (the car ahead changes lane smoothly);
  and ``context``: the normal motion of a behaviour's object before and after its label.

Per seed it writes the clips, ``labels.csv`` (every positive event, from its first
abnormal frame) and ``inserted.csv`` (every event: the frames showing it and, for a
positive, its label), scans them (``cornermine.api.scan``), and
computes the AUC of every stored ablation score, raw and causally smoothed,
under corpus, per-video and robust normalisation, against each negative kind
alone (``corner_tables``). Over several seeds it prints mean±sd and the machine.

    python bench/synthetic_corner_cases.py --seeds 0,1,2          # ESPNetv2 at 512x256
    python bench/synthetic_corner_cases.py --segmenter none --seeds 0 --synth-size 320x180
    python bench/synthetic_corner_cases.py --seeds 0,1,2 --seg-size 1024x512 --seg-every 2
    python bench/synthetic_corner_cases.py --work DIR --rescore   # new tables, same scans

Use it on your own recordings and models (``--videos``): if a score does not
beat D_MSE here, where the answer is known, it will not on real incidents.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import corner_scenes as cs  # noqa: E402
import corner_tables as ct  # noqa: E402
from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig, ScanOptions, parse_size
from cornermine.video.decode import probe
from cornermine.video.discover import discover

REPO = Path(__file__).resolve().parent.parent
DEFAULT_VIDEOS = REPO / "examples" / "data"  # the two shipped real clips
# The dark sedan in frame 20 of the MIT clip vd_test_video.mp4 (1280x720), x0, y0, x1, y1.
# (ESPNetv2 at 512x256 calls 75-99 % of it "car" when pasted low in solidWhiteRight.)
DEFAULT_CUTOUT = ("vd_test_video.mp4", 20, (805, 402, 948, 500))
# A road user to cut out by its segmentation (video, frame, box x0, y0, x1, y1, classes):
# none by default, because neither shipped clip holds one. Both are highways; ESPNetv2 at
# 1024x512 calls a few hundred pixels "person" or "bicycle" in many frames (e.g.
# solidWhiteRight frame 120, (813, 175, 888, 271); vd_test_video frame 16, (42, 405, 80, 457)),
# but every such box, looked at, is a roadside tree, fence or the guard rail. So the rider
# and the pedestrian are drawn (corner_scenes.drawn_cyclist / drawn_person) unless
# ``--rider-cutout`` names one in your own footage.
DEFAULT_RIDER_CUTOUT = None
RIDER_CLASSES = ("person", "rider", "motorcycle", "bicycle")
FPS = 25.0  # of the synthetic cameras
REAL_HORIZON = 0.5  # horizon row / height of the real clips (solidWhiteRight ~0.47, vd_test ~0.6)
BEHAVIOUR_REPS = 2  # synthetic cameras per seed that get each object-behaviour kind (and one real stretch)
CHECKED_KINDS = ("relevant", "fall", "stop", "touch", "cutin", "constvel", "occlusion", "shadow",
                 "dense", "overtake", "turn")
Inserted = cs.Inserted
plan_events = cs.plan_events


@dataclass(frozen=True)
class ClipSpec:
    """One clip to render: from a real video (frames first .. first+n-1) or a camera."""

    name: str
    group: str  # "real" or "synthetic"
    video: Path | None
    camera: cs.Camera | None
    first: int
    n_frames: int
    hood: bool
    events: tuple[Inserted, ...]


@dataclass
class BenchResult:
    """One seed's run: the clips, events, AUC records (``corner_tables``) and timings."""

    work: str
    segmenter: str
    predictor: str
    seed: int
    clips: list[dict]
    n_frames: int
    events: list[dict]
    records: list[dict]
    object_check: list[dict]
    sprite: str
    seg_size: tuple[int, int]
    seconds: dict = field(default_factory=dict)
    load: tuple[float, float] = (0.0, 0.0)  # 1-minute load average at the start and end
    seg_every: int = 1  # K: the segmenter runs on every K-th frame (--seg-every)


def fit_kinds(name: str, kinds: list[str], available: int, history: int, rng) -> tuple[list[Inserted], int]:
    """Plan every kind; while the clip would need more than ``available`` frames, drop a
    random kind, never the last positive one."""
    kinds = list(kinds)
    while True:
        events, need = plan_events(name, kinds, history, rng)
        n_pos = sum(k in cs.POSITIVE_KINDS for k in kinds)
        droppable = [i for i, k in enumerate(kinds) if k not in cs.POSITIVE_KINDS or n_pos > 1]
        if need <= available or not droppable:
            return events, need
        kinds.pop(droppable[int(rng.integers(0, len(droppable)))])


def deal_kinds(n_clips: int, kinds, reps: int, rng) -> list[list[str]]:
    """``reps`` copies of each of ``kinds`` dealt over ``n_clips`` clips: each in turn (in a
    random order per copy) to a clip without it that has fewest so far (ties at random)."""
    hands: list[list[str]] = [[] for _ in range(n_clips)]
    for _ in range(reps):
        for kind in rng.permutation(list(kinds)):
            free = [i for i in range(n_clips) if kind not in hands[i]]
            if not free:
                continue
            fewest = min(len(hands[i]) for i in free)
            pick = [i for i in free if len(hands[i]) == fewest]
            hands[pick[int(rng.integers(0, len(pick)))]].append(str(kind))
    return hands


def plan_clips(videos: list[Path], seed: int, history: int, cameras=cs.CAMERAS,
               real_clips_per_video: int = 2, behaviour_reps: int = BEHAVIOUR_REPS) -> list[ClipSpec]:
    """The clips of one seed: ``real_clips_per_video`` stretches of each real video (the
    second of each seen past a hood) and one clip per camera. Each holds the original
    kinds (``relevant`` and the first negatives) and its share of the behaviour kinds
    (``deal_kinds``: each once over the real stretches, ``behaviour_reps`` times over the
    cameras); a real stretch too short for all drops kinds at random (``fit_kinds``)."""
    rng = np.random.default_rng(seed)
    base = ["relevant", "constvel", "occlusion", "shake", "shadow", "exposure"]
    slots = []  # (name, video, camera, lo, hi, hood)
    for v in videos:
        n_src = probe(discover([v])[0]).frame_count or 0
        k = max(1, min(real_clips_per_video, n_src // 70))
        for c in range(k):
            slots.append((f"{v.stem}_c{c}.mp4", v, None, c * n_src // k, (c + 1) * n_src // k, c % 2 == 1))
    # the real stretches, short, often drop some of theirs: the cameras get every copy
    hands = deal_kinds(len(slots), cs.BEHAVIOUR_KINDS, 1, rng)
    hands += deal_kinds(len(cameras), cs.BEHAVIOUR_KINDS, behaviour_reps, rng)
    slots += [(f"{cam.name}.mp4", None, cam, 0, None, cam.hood) for cam in cameras]
    specs = []
    for (name, v, cam, lo, hi, hood), extra in zip(slots, hands):
        kinds = base + (["wiper"] if hood else []) + extra
        if v is None:
            events, need = plan_events(name, kinds, history, rng)
            specs.append(ClipSpec(name, "synthetic", None, cam, 0, need, hood, tuple(events)))
            continue
        events, need = fit_kinds(name, kinds, hi - lo, history, rng)
        if need > hi - lo:
            continue  # too short even for one positive alone
        first = lo + int(rng.integers(0, hi - lo - need + 1))
        specs.append(ClipSpec(name, "real", v, None, first, need, hood, tuple(events)))
    return specs


def clip_plan(spec: ClipSpec, sprites: cs.Sprites, synth_wh: tuple[int, int], seed: int, index: int):
    """(background frames (an iterator of RGB frames), fps, (W, H), sensor noise sigma, hood
    or None, FramePlan with the car ahead, noise generator) of one clip."""
    rng = np.random.default_rng([seed, index, 1])
    noise_rng = np.random.default_rng([seed, index, 2])
    if spec.video is not None:
        frames = cs.real_frames(spec.video, spec.first, spec.n_frames)
        fps = cv2.VideoCapture(str(spec.video)).get(cv2.CAP_PROP_FPS) or FPS
        info = probe(discover([spec.video])[0])
        wh, noise, horizon = (info.width, info.height), 0.0, REAL_HORIZON
    else:
        scene = cs.RoadScene(spec.camera, rng, *synth_wh)
        frames = (scene.frame(t, noise_rng) for t in range(spec.n_frames))
        fps, wh, noise, horizon = FPS, synth_wh, spec.camera.noise, scene.horizon / synth_wh[1]
    hood = cs.hood_overlay(*wh, rng) if spec.hood else None
    floor = (hood[2] / wh[1] - 0.02) if hood else 0.98
    ahead = cs.traffic(spec.n_frames, wh, *sprites.car, rng)
    plan = cs.plan_frames(list(spec.events), wh, sprites, floor, rng, ahead=ahead, horizon=horizon)
    return frames, fps, wh, noise, hood, plan, noise_rng


def event_mask(plan: cs.FramePlan, f: int, k: int, hw: tuple[int, int], hood=None) -> np.ndarray:
    """(H, W) bool: the pixels of event ``k``'s objects (alpha > 0.5) and shadows in frame
    ``f``, less those behind the ``hood`` (``corner_scenes.hood_overlay``) if any."""
    mask = np.zeros(hw, bool)
    for kk, _sprite, alp, cx, cy in plan.pastes.get(f, []):
        if kk == k:
            mask |= cs.paste_alpha(np.zeros(hw, np.float32), alp, cx, cy) > 0.5
    for kk, m, _ in plan.shadows.get(f, []):
        if kk == k:
            mask |= m > 0.5
    return mask if hood is None else mask & (hood[1] < 0.5)


def render_clip(spec: ClipSpec, dest: Path, sprites: cs.Sprites, synth_wh: tuple[int, int], seed: int,
                index: int) -> dict:
    """Write one clip as MP4 (mp4v). Returns {event index: (composite rgb, object mask)}
    for the checked frame of each checked event (``FramePlan.checks``)."""
    frames, fps, wh, noise, hood, plan, noise_rng = clip_plan(spec, sprites, synth_wh, seed, index)
    tmp = dest.with_name(f".{dest.stem}.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, wh)
    checks = {}
    for f, rgb in enumerate(frames):
        out = cs.compose(rgb, f, plan, plan.ahead[f], hood, noise, noise_rng)
        if f in plan.checks and plan.checks[f][1] in CHECKED_KINDS:
            k = plan.checks[f][0]
            checks[k] = (out, event_mask(plan, f, k, out.shape[:2], hood))
        writer.write(cv2.cvtColor(out, cv2.COLOR_RGB2BGR))
    writer.release()
    os.replace(tmp, dest)
    return checks


def load_sprite(cutout, videos: list[Path]):
    """The cut-out object when its source video is among ``videos``, else the drawn car."""
    if cutout is not None:
        name, frame, box = cutout
        src = next((v for v in videos if v.name == name), None)
        if src is not None:
            return (*cs.cutout_sprite(src, frame, box), f"cut-out from {name} frame {frame}")
    return (*cs.drawn_sprite(), "drawn car")


def load_sprites(cutout, videos: list[Path], rider_cutout=DEFAULT_RIDER_CUTOUT,
                 cfg: ScanConfig | None = None) -> cs.Sprites:
    """The car (``load_sprite``), the rider (segmented out of ``rider_cutout`` = (video name,
    frame, box, class names) when that video is among ``videos`` and ``cfg`` names a
    segmenter, else drawn) and the drawn pedestrian."""
    rgb, alpha, car_name = load_sprite(cutout, videos)
    rider, rider_name = cs.drawn_cyclist(), "drawn cyclist"
    if rider_cutout is not None and cfg is not None and cfg.segmenter != "none":
        from cornermine.config import CITYSCAPES_CLASSES
        from cornermine.segment.build import build_segmenter

        name, frame, box, classes = rider_cutout
        src = next((v for v in videos if v.name == name), None)
        if src is not None:
            ids = tuple(CITYSCAPES_CLASSES.index(c) for c in classes)
            rider = cs.segmented_sprite(src, frame, box, ids, build_segmenter(cfg), cfg.seg_size[::-1])
            rider_name = f"rider segmented from {name} frame {frame}"
    return cs.Sprites((rgb, alpha), rider, cs.drawn_person(), f"{car_name}, {rider_name}, drawn pedestrian")


def write_labels(events: list[Inserted], work: Path) -> Path:
    """labels.csv: every positive event, from its first abnormal frame to its label's end
    (``relevant``: first visible frame .. first frame after it vanished); inserted.csv: every
    event as inserted (frames showing it, and a positive's label frames)."""
    with open(work / "inserted.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["path", "kind", "start", "end", "label_start", "label_end", "unit"])
        for e in events:
            span = cs.label_span(e) or ("", "")
            w.writerow([e.clip, e.kind, e.start, e.end, *span, "frames"])
    path = work / "labels.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["path", "start", "end", "unit"])
        w.writerows([e.clip, *cs.label_span(e), "frames"] for e in events if cs.label_span(e))
    return path


def frame_kinds(clips: np.ndarray, frames: np.ndarray, events: list[Inserted]) -> np.ndarray:
    """(N,) kind of each frame (clip file name, frame index): the event it belongs to
    (first visible frame .. the frame after it), else ``background``. A positive event's
    frames outside its label (``corner_scenes.label_span``) are ``context``."""
    kinds = np.full(len(frames), "background", dtype=object)
    for e in events:
        clip = clips == e.clip
        span = cs.label_span(e)
        if span is None:
            kinds[clip & (frames >= e.start) & (frames <= e.end + 1)] = e.kind
            continue
        kinds[clip & (frames >= e.start) & (frames <= max(e.end + 1, span[1]))] = cs.CONTEXT_KIND
        kinds[clip & (frames >= span[0]) & (frames <= span[1])] = e.kind
    return kinds


def check_objects(checks: dict, events: list[Inserted], cfg: ScanConfig) -> list[dict]:
    """What the segmenter calls the inserted object's pixels on the middle frame of each
    checked event: the fraction labelled a relevant class, and the commonest class."""
    from cornermine.config import CITYSCAPES_CLASSES
    from cornermine.segment.build import build_segmenter

    if cfg.segmenter == "none":
        return []
    seg = build_segmenter(cfg)
    w, h = cfg.size
    rows = []
    for clip, per in sorted(checks.items()):
        evs = [e for e in events if e.clip == clip]
        for k, (rgb, mask) in sorted(per.items()):
            small = cv2.resize(mask.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0.5
            if not small.any():
                continue
            labels = seg.segment(rgb[None], (h, w))[0][small]  # at the analysis size, as the scan
            ids, counts = np.unique(labels, return_counts=True)
            top = int(ids[np.argmax(counts)])
            rows.append({"clip": clip, "kind": evs[k].kind,
                         "relevant_frac": float(np.isin(labels, cfg.relevant_ids).mean()),
                         "commonest": CITYSCAPES_CLASSES[top] if top < 19 else "void"})
    return rows


def run_benchmark(videos: list[Path], work: Path, *, seed: int = 0, segmenter: str = "auto",
                  predictor: str = "flow", cameras=cs.CAMERAS, real_clips_per_video: int = 2,
                  synth_size: tuple[int, int] = (640, 360), size: tuple[int, int] = (512, 256),
                  seg_size: tuple[int, int] = (512, 256), cutout=DEFAULT_CUTOUT,
                  rider_cutout=DEFAULT_RIDER_CUTOUT, windows=ct.SMOOTH_WINDOWS, modes=ct.NORMALIZE_MODES,
                  runtime: str = "auto", seg_every: int = 1, progress: bool = False) -> BenchResult:
    """One seed: make the clips and labels in ``work``, scan them, compute the AUC records."""
    from cornermine.api import scan

    work = Path(work)
    segmenter = pick_segmenter(segmenter)
    cfg = ScanConfig(predictor=predictor, segmenter=segmenter, size=size, seg_size=seg_size,
                     runtime=runtime, seg_every=seg_every)
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    sprites = load_sprites(cutout, videos, rider_cutout, cfg)
    specs = plan_clips(videos, seed, cfg.history, cameras, real_clips_per_video)
    (work / "clips").mkdir(parents=True, exist_ok=True)
    checks = {s.name: render_clip(s, work / "clips" / s.name, sprites, synth_size, seed, i)
              for i, s in enumerate(specs)}
    events = [e for s in specs for e in s.events]
    write_labels(events, work)
    t1 = time.perf_counter()
    summary = scan([work / "clips"], work / "out", cfg, ScanOptions(progress=progress))
    if summary.failures:
        raise SystemExit(f"scan failed for {len(summary.failures)} clip(s): {summary.failures[0]}")
    t2 = time.perf_counter()
    records = seed_records(work, events, {s.name: s.group for s in specs}, seed, modes, windows)
    t3 = time.perf_counter()
    check = check_objects(checks, events, cfg)
    t4 = time.perf_counter()
    result = BenchResult(
        work=str(work), segmenter=segmenter, predictor=predictor, seed=seed,
        clips=[{"name": s.name, "group": s.group, "hood": s.hood, "frames": s.n_frames,
                "source": s.video.name if s.video else s.camera.name} for s in specs],
        n_frames=summary.frames_scanned, events=[asdict(e) for e in events], records=records,
        object_check=check, sprite=sprites.name, seg_size=seg_size, seg_every=seg_every,
        seconds={"make_clips": t1 - t0, "scan": t2 - t1, "evaluate": t3 - t2,
                 "object_check": t4 - t3, "total": t4 - t0},
        load=(load_start, os.getloadavg()[0]))
    (work / "result.json").write_text(json.dumps(asdict(result), indent=2, default=str))
    return result


def seed_records(work: Path, events: list[Inserted], group: dict[str, str], seed: int, modes,
                 windows) -> list[dict]:
    """The AUC records of one seed's scan in ``work/out``; group: clip name -> source group.
    Every kind of ``corner_scenes.POSITIVE_KINDS`` is positive."""
    def groups_of(c):
        return np.array([group[x] for x in c], dtype=object)

    return ct.auc_records(work / "out", lambda c, f: frame_kinds(c, f, events), seed, modes, windows,
                          groups_of=groups_of, positive_kinds=cs.POSITIVE_KINDS)


def rescore_benchmark(work: Path, windows=ct.SMOOTH_WINDOWS, modes=ct.NORMALIZE_MODES) -> BenchResult:
    """One seed's result recomputed from a kept ``work`` folder (``result.json`` and the scan
    in ``out``) with the current tables code: no clip is rendered and no model runs, so a new
    normalisation or a score derived from stored columns is measured on the very same scan.
    The timings and the segmenter check are those of the original run."""
    work = Path(work)
    data = json.loads((work / "result.json").read_text())
    events = [Inserted(**e) for e in data["events"]]
    data["records"] = seed_records(work, events, {c["name"]: c["group"] for c in data["clips"]},
                                   data["seed"], modes, windows)
    data["seg_size"], data["load"] = tuple(data["seg_size"]), tuple(data["load"])
    result = BenchResult(**data)
    (work / "result.json").write_text(json.dumps(asdict(result), indent=2, default=str))
    return result


def pick_segmenter(spec: str) -> str:
    """``auto``: ESPNetv2 when its weights are on this machine (no download), else ``none``."""
    if spec != "auto":
        return spec
    from cornermine.models import registry

    try:
        found = registry.find_weights(registry.get_card("espnetv2"), registry.default_locations())
    except Exception:  # noqa: BLE001 - a corrupt file counts as absent here
        found = None
    return "espnetv2" if found else "none"


def format_results(results: list[BenchResult], markdown: bool = False) -> str:
    """The tables over all seeds, the chosen setting, the segmenter check and the machine."""
    r0 = results[0]
    records = [rec for r in results for rec in r.records]
    agg = ct.aggregate(records)
    kinds = ct.negative_kinds(records)
    n_of = {k: sum(e["kind"] == k for r in results for e in r.events) for k in cs.KINDS}
    n_pos = sum(n_of[k] for k in cs.POSITIVE_KINDS)
    seeds = ", ".join(str(r.seed) for r in results)
    lines = [
        f"synthetic corner cases, seeds {seeds}: {len(r0.clips)} clips per seed "
        f"({sum(c['group'] == 'real' for c in r0.clips)} real, "
        f"{sum(c['group'] == 'synthetic' for c in r0.clips)} synthetic), "
        f"{sum(r.n_frames for r in results)} frames; {n_pos} positive events ("
        + ", ".join(f"{k} {n_of[k]}" for k in cs.POSITIVE_KINDS) + "), negatives "
        + ", ".join(f"{k} {n_of[k]}" for k in cs.NEGATIVE_KINDS) + f" ({r0.sprite})",
        (f"predictor {r0.predictor}, segmenter {r0.segmenter} at seg size "
        f"{r0.seg_size[0]}x{r0.seg_size[1]}, keyframes every {r0.seg_every}; "
        f"AUC mean±sd over {len(results)} seed(s)"), ""]
    best = ct.best_setting(agg, kinds)
    for mode in ct.NORMALIZE_MODES:
        if not any(k[0] == mode for k in agg):
            continue
        also = f", and smoothed {best[2]:g} s" if best[2] else ""
        lines += [f"AUC against each negative kind, normalize {mode} (unsmoothed{also}):",
                  ct.kind_table(agg, records, mode, sorted({0.0, best[2]}), markdown), ""]
    lines += ["pooled AUC / worst-kind AUC per normalisation and smoothing window:",
              ct.mode_table(agg, records, markdown=markdown), "",
              ct.event_table(records, markdown), ""]
    names = ct.names_of(records)

    def verdict(label: str, setting: tuple) -> str:
        w, wk = ct.worst_kind(agg, *setting, kinds)
        return (f"{label}: {ct.score_label(names[setting[1]], setting[2])}, normalize {setting[0]}: "
                f"mean over kinds {ct.kinds_mean(agg, *setting, kinds):.3f}, worst {w:.3f} ({wk}); "
                "minus D_MSE (unsmoothed, same normalisation): " + ", ".join(ct.margin_lines(agg, records, *setting)))

    lines.append(verdict("best mean over negative kinds", best))
    lines.append(verdict("the paper's method", ("corpus", ct.PAPER_COLUMN, 0.0)))
    try:
        from cornermine.corpus.modes import DEFAULT_SMOOTH, DEFAULT_SOURCE
        from cornermine.corpus.registry import DEFAULT_NORMALIZE
        default = (DEFAULT_NORMALIZE, DEFAULT_SOURCE, float(DEFAULT_SMOOTH))
        if default in {(m, c, s) for (m, c, s, _) in agg}:
            lines.append(verdict("cornermine's defaults", default))
    except ImportError:  # pragma: no cover - an older cornermine
        pass
    checks = [c for r in results for c in r.object_check]
    if checks:
        lines.append("segmenter on the inserted objects (mean fraction called relevant): " + ", ".join(
            f"{k} {100 * np.mean([c['relevant_frac'] for c in checks if c['kind'] == k]):.0f} %"
            for k in CHECKED_KINDS if any(c["kind"] == k for c in checks)))
    sec = {k: sum(r.seconds[k] for r in results) for k in r0.seconds}
    lines += ["", f"time: {sec['total']:.0f} s (clips {sec['make_clips']:.0f}, scan {sec['scan']:.0f}, "
                  f"tables {sec['evaluate']:.0f}, object check {sec['object_check']:.0f}); load average "
                  + ", ".join(f"{r.load[0]:.1f}-{r.load[1]:.1f}" for r in results) + " per seed",
              machine_line(), "files: " + ", ".join(r.work for r in results)]
    return "\n".join(lines)


def parse_cutout(spec: str) -> tuple[str, int, tuple[int, int, int, int], tuple[str, ...]]:
    """``VIDEO:FRAME:X0,Y0,X1,Y1`` -> (video file name, frame, box, the rider classes)."""
    name, frame, box = spec.rsplit(":", 2)
    x0, y0, x1, y1 = (int(v) for v in box.split(","))
    return name, int(frame), (x0, y0, x1, y1), RIDER_CLASSES


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS, help="folder or file(s) of real driving video")
    ap.add_argument("--work", type=Path, default=None, help="output folder (default: a new temp folder)")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds, one scan each")
    ap.add_argument("--segmenter", default="auto", help="auto | espnetv2 | none | torchscript:PATH ...")
    ap.add_argument("--predictor", default="flow", help="last | flow | ae:PATH")
    ap.add_argument("--clips-per-video", type=int, default=2, help="clips cut from each real video")
    ap.add_argument("--cameras", type=int, default=len(cs.CAMERAS), help="synthetic cameras (0-5)")
    ap.add_argument("--synth-size", default="640x360", help="frame size of the synthetic cameras WxH")
    ap.add_argument("--size", default="512x256", help="analysis size WxH")
    ap.add_argument("--seg-size", default="512x256", help="segmentation input size WxH")
    ap.add_argument("--runtime", default="auto", help="segmenter runtime (auto | torch | openvino ...)")
    ap.add_argument("--seg-every", type=int, default=1, metavar="K",
                    help="segment every K-th frame and carry the class maps by flow between (scan's --seg-every)")
    ap.add_argument("--drawn", action="store_true", help="insert the drawn car instead of the cut-out")
    ap.add_argument("--rider-cutout", default=None, metavar="VIDEO:FRAME:X0,Y0,X1,Y1",
                    help="segment the rider out of this box of a frame of one of --videos (default: drawn)")
    ap.add_argument("--windows", default=",".join(f"{w:g}" for w in ct.SMOOTH_WINDOWS),
                    help="smoothing windows in seconds, comma-separated (0 = unsmoothed)")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    ap.add_argument("--rescore", action="store_true",
                    help="recompute the tables from the seeds' scans kept in --work (no clips, no models)")
    args = ap.parse_args(argv)
    windows = tuple(float(w) for w in args.windows.split(","))
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    if args.rescore:
        if args.work is None:
            print("--rescore needs --work, the folder of an earlier run", file=sys.stderr)
            return 2
        missing = [s for s in seeds if not (args.work / f"seed{s}" / "result.json").is_file()]
        if missing:
            print(f"--rescore: no earlier run of seed(s) {missing} in {args.work}", file=sys.stderr)
            return 2
        text = format_results([rescore_benchmark(args.work / f"seed{s}", windows) for s in seeds], args.markdown)
        (args.work / "tables.txt").write_text(text + "\n")
        print(text)
        return 0
    videos = sorted(args.videos.glob("*")) if args.videos.is_dir() else [args.videos]
    videos = [v for v in videos if v.suffix.lower() in (".mp4", ".mov", ".avi", ".mkv")]
    if not videos and args.cameras == 0:
        print(f"no videos in {args.videos} and no synthetic cameras", file=sys.stderr)
        return 2
    work = args.work or Path(tempfile.mkdtemp(prefix="cornermine-synth-"))
    results = []
    for seed in seeds:
        results.append(run_benchmark(
            videos, work / f"seed{seed}", seed=seed, segmenter=args.segmenter, predictor=args.predictor,
            cameras=cs.CAMERAS[:args.cameras], real_clips_per_video=args.clips_per_video,
            synth_size=parse_size(args.synth_size), size=parse_size(args.size),
            seg_size=parse_size(args.seg_size), cutout=None if args.drawn else DEFAULT_CUTOUT,
            rider_cutout=parse_cutout(args.rider_cutout) if args.rider_cutout else DEFAULT_RIDER_CUTOUT,
            runtime=args.runtime, seg_every=args.seg_every, windows=windows))
        print(f"seed {seed}: {results[-1].seconds['total']:.0f} s", file=sys.stderr, flush=True)
    text = format_results(results, args.markdown)
    (work / "tables.txt").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
