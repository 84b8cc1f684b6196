"""Synthetic corner cases on mixed footage: does the scan find what it should, and
ignore the distractors that real dashcam video has?

Clips are cut from real driving videos (default ``examples/data``, the shipped clips) and
rendered from five procedural road cameras of different brightness, texture,
sensor noise and speed (``corner_scenes.CAMERAS``), so their baseline error
differs a lot, as in a mixed archive. One real clip and one synthetic camera
are seen past a hood with a wiper. Every clip has a car ahead for its whole
length and one inserted event of each kind, in random order:

* ``relevant`` (positive): a car cut out of a real frame appears suddenly low in
  the image, moves erratically and vanishes;
* negatives: ``constvel`` (a car entering and crossing at constant velocity),
  ``occlusion`` (a large vehicle passing close at constant speed), ``shake``
  (camera jitter over 3-5 frames), ``shadow`` (a vehicle-shaped shadow
  flickering on the road, no vehicle in view), ``exposure`` (brightness ramping over 2-4 frames,
  with the car ahead in view), ``wiper`` (hood clips: the wiper sweeps).

Per seed it writes the clips, ``labels.csv`` (relevant events) and
``inserted.csv`` (every event), scans them (``cornermine.api.scan``), and
computes the AUC of every stored ablation score, raw and causally smoothed,
under corpus, per-video and robust normalisation, against each negative kind
alone (``corner_tables``). Over several seeds it prints mean±sd and the machine.

    python bench/synthetic_corner_cases.py --seeds 0,1,2          # ESPNetv2 at 512x256
    python bench/synthetic_corner_cases.py --segmenter none --seeds 0 --synth-size 320x180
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

from cornermine.config import ScanConfig, parse_size
from cornermine.video.decode import iter_chunks, probe
from cornermine.video.discover import discover

REPO = Path(__file__).resolve().parent.parent
DEFAULT_VIDEOS = REPO / "examples" / "data"  # the two shipped real clips
# The dark sedan in frame 20 of the MIT clip vd_test_video.mp4 (1280x720), x0, y0, x1, y1.
# (ESPNetv2 at 512x256 calls 75-99 % of it "car" when pasted low in solidWhiteRight.)
DEFAULT_CUTOUT = ("vd_test_video.mp4", 20, (805, 402, 948, 500))
FPS = 25.0  # of the synthetic cameras
CHECKED_KINDS = ("relevant", "constvel", "occlusion", "shadow")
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


def fit_kinds(name: str, kinds: list[str], available: int, history: int, rng) -> tuple[list[Inserted], int]:
    """Plan every kind; while the clip would need more than ``available`` frames, drop a
    random negative kind (the positive stays)."""
    kinds = list(kinds)
    while True:
        events, need = plan_events(name, kinds, history, rng)
        if need <= available or len(kinds) == 1:
            return events, need
        kinds.pop(int(rng.integers(1, len(kinds))))


def plan_clips(videos: list[Path], seed: int, history: int, cameras=cs.CAMERAS,
               real_clips_per_video: int = 2) -> list[ClipSpec]:
    """The clips of one seed: ``real_clips_per_video`` stretches of each real video (the
    second of each seen past a hood) and one clip per camera."""
    rng = np.random.default_rng(seed)
    base = ["relevant", "constvel", "occlusion", "shake", "shadow", "exposure"]
    specs = []
    for v in videos:
        n_src = probe(discover([v])[0]).frame_count or 0
        k = max(1, min(real_clips_per_video, n_src // 70))
        for c in range(k):
            hood = c % 2 == 1
            lo, hi = c * n_src // k, (c + 1) * n_src // k
            name = f"{v.stem}_c{c}.mp4"
            events, need = fit_kinds(name, base + (["wiper"] if hood else []), hi - lo, history, rng)
            if need > hi - lo:
                continue  # too short even for the positive alone
            first = lo + int(rng.integers(0, hi - lo - need + 1))
            specs.append(ClipSpec(name, "real", v, None, first, need, hood, tuple(events)))
    for cam in cameras:
        name = f"{cam.name}.mp4"
        events, need = plan_events(name, base + (["wiper"] if cam.hood else []), history, rng)
        specs.append(ClipSpec(name, "synthetic", None, cam, 0, need, cam.hood, tuple(events)))
    return specs


def render_clip(spec: ClipSpec, dest: Path, sprite, alpha, synth_wh: tuple[int, int], seed: int,
                index: int) -> dict:
    """Write one clip as MP4 (mp4v). Returns {event index: (composite rgb, object mask)}
    for the middle frame of each checked event."""
    rng = np.random.default_rng([seed, index, 1])
    noise_rng = np.random.default_rng([seed, index, 2])
    if spec.video is not None:
        frames = cs.real_frames(spec.video, spec.first, spec.n_frames)
        fps = cv2.VideoCapture(str(spec.video)).get(cv2.CAP_PROP_FPS) or FPS
        info = probe(discover([spec.video])[0])
        wh, noise = (info.width, info.height), 0.0
    else:
        scene = cs.RoadScene(spec.camera, rng, *synth_wh)
        frames = (scene.frame(t, noise_rng) for t in range(spec.n_frames))
        fps, wh, noise = FPS, synth_wh, spec.camera.noise
    hood = cs.hood_overlay(*wh, rng) if spec.hood else None
    floor = (hood[2] / wh[1] - 0.02) if hood else 0.98
    plan = cs.plan_frames(list(spec.events), wh, sprite, alpha, floor, rng)
    ahead = cs.traffic(spec.n_frames, wh, sprite, alpha, rng)
    tmp = dest.with_name(f".{dest.stem}.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, wh)
    checks = {}
    for f, rgb in enumerate(frames):
        out = cs.compose(rgb, f, plan, ahead[f], hood, noise, noise_rng)
        if f in plan.checks and plan.checks[f][1] in CHECKED_KINDS:
            k = plan.checks[f][0]
            mask = np.zeros(out.shape[:2], bool)
            for kk, spr, alp, cx, cy in plan.pastes.get(f, []):
                if kk == k:
                    mask |= cs.paste(np.zeros_like(out), np.full_like(spr, 255), alp, cx, cy)[..., 0] > 127
            for kk, m, _ in plan.shadows.get(f, []):
                if kk == k:
                    mask |= m > 0.5
            checks[k] = (out, mask)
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


def frame_kinds(clips: np.ndarray, frames: np.ndarray, events: list[Inserted]) -> np.ndarray:
    """(N,) kind of each frame (clip file name, frame index): the event it belongs to
    (first visible frame .. first frame after it vanished), else ``background``."""
    kinds = np.full(len(frames), "background", dtype=object)
    for e in events:
        kinds[(clips == e.clip) & (frames >= e.start) & (frames <= e.end + 1)] = e.kind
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
                  windows=ct.SMOOTH_WINDOWS, modes=ct.NORMALIZE_MODES, runtime: str = "auto",
                  progress: bool = False) -> BenchResult:
    """One seed: make the clips and labels in ``work``, scan them, compute the AUC records."""
    from cornermine.api import scan

    work = Path(work)
    segmenter = pick_segmenter(segmenter)
    cfg = ScanConfig(predictor=predictor, segmenter=segmenter, size=size, seg_size=seg_size,
                     runtime=runtime)
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    sprite, alpha, sprite_name = load_sprite(cutout, videos)
    specs = plan_clips(videos, seed, cfg.history, cameras, real_clips_per_video)
    (work / "clips").mkdir(parents=True, exist_ok=True)
    checks = {s.name: render_clip(s, work / "clips" / s.name, sprite, alpha, synth_size, seed, i)
              for i, s in enumerate(specs)}
    events = [e for s in specs for e in s.events]
    write_labels(events, work)
    t1 = time.perf_counter()
    summary = scan([work / "clips"], work / "out", cfg, progress=progress)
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
        object_check=check, sprite=sprite_name, seg_size=seg_size,
        seconds={"make_clips": t1 - t0, "scan": t2 - t1, "evaluate": t3 - t2,
                 "object_check": t4 - t3, "total": t4 - t0},
        load=(load_start, os.getloadavg()[0]))
    (work / "result.json").write_text(json.dumps(asdict(result), indent=2, default=str))
    return result


def seed_records(work: Path, events: list[Inserted], group: dict[str, str], seed: int, modes,
                 windows) -> list[dict]:
    """The AUC records of one seed's scan in ``work/out``; group: clip name -> source group."""
    return ct.auc_records(work / "out", lambda c, f: frame_kinds(c, f, events), seed, modes, windows,
                          groups_of=lambda c: np.array([group[x] for x in c], dtype=object))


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
    n_pos = sum(e["kind"] == "relevant" for r in results for e in r.events)
    n_ev = {k: sum(e["kind"] == k for r in results for e in r.events) for k in cs.NEGATIVE_KINDS}
    seeds = ", ".join(str(r.seed) for r in results)
    lines = [
        f"synthetic corner cases, seeds {seeds}: {len(r0.clips)} clips per seed "
        f"({sum(c['group'] == 'real' for c in r0.clips)} real, "
        f"{sum(c['group'] == 'synthetic' for c in r0.clips)} synthetic), "
        f"{sum(r.n_frames for r in results)} frames; {n_pos} positive events, negatives "
        + ", ".join(f"{k} {v}" for k, v in n_ev.items()) + f" ({r0.sprite})",
        f"predictor {r0.predictor}, segmenter {r0.segmenter} at seg size "
        f"{r0.seg_size[0]}x{r0.seg_size[1]}; AUC mean±sd over {len(results)} seed(s)", ""]
    best = ct.best_setting(agg, kinds)
    for mode in ct.NORMALIZE_MODES:
        if not any(k[0] == mode for k in agg):
            continue
        also = f", and smoothed {best[2]:g} s" if best[2] else ""
        lines += [f"AUC against each negative kind, normalize {mode} (unsmoothed{also}):",
                  ct.kind_table(agg, records, mode, sorted({0.0, best[2]}), markdown), ""]
    lines += ["pooled AUC / worst-kind AUC per normalisation and smoothing window:",
              ct.mode_table(agg, records, markdown=markdown), ""]
    names = ct.names_of(records)

    def verdict(label: str, setting: tuple) -> str:
        w, wk = ct.worst_kind(agg, *setting, kinds)
        return (f"{label}: {ct.score_label(names[setting[1]], setting[2])}, normalize {setting[0]}: "
                f"mean over kinds {ct.kinds_mean(agg, *setting, kinds):.3f}, worst {w:.3f} ({wk}); "
                "minus D_MSE (unsmoothed, same normalisation): " + ", ".join(ct.margin_lines(agg, records, *setting)))

    lines.append(verdict("best mean over negative kinds", best))
    lines.append(verdict("the paper's method", ("corpus", ct.PAPER_COLUMN, 0.0)))
    try:
        from cornermine.corpus.modes import (
            DEFAULT_NORMALIZE,
            DEFAULT_SMOOTH,
            DEFAULT_SOURCE,
        )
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
    ap.add_argument("--drawn", action="store_true", help="insert the drawn car instead of the cut-out")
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
            runtime=args.runtime, windows=windows))
        print(f"seed {seed}: {results[-1].seconds['total']:.0f} s", file=sys.stderr, flush=True)
    text = format_results(results, args.markdown)
    (work / "tables.txt").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
