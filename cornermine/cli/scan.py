"""``cornermine scan``: videos in, per-frame corner-case scores out.

Every value option is taken as text and parsed by :mod:`cornermine.settings`,
so a flag, a ``CORNERMINE_*`` variable and a ``cornermine.toml`` key share
one parser and one-line error messages (precedence: flags > env > file > defaults).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional

import typer

from .. import settings as settings_mod
from ..api import ScanSummary, scan, wait_seconds
from ..config import ScanConfig
from ..errors import EXIT_OK, EXIT_PARTIAL, UsageError
from .common import handle_errors


def config_from_flags(**flags) -> ScanConfig:
    """A ScanConfig from the flags the user gave (None = not given), no env or file."""
    return settings_mod.resolve(flags, env={}).scan_config()


def format_summary(s: ScanSummary) -> str:
    """The one-screen end-of-scan report."""
    c = s.corpus
    lines = [
        f"scanned {s.videos_scanned} video(s), skipped {s.videos_skipped} unchanged, "
        f"failed {s.videos_failed}: {s.frames_scanned} frames in {s.seconds:.1f} s "
        f"({s.fps:.1f} frames/s)",
        f"corpus: {c.get('n_videos', 0)} video(s), {c.get('n_frames', 0)} frames, "
        f"{c.get('n_scored_frames', 0)} scored; eps' range "
        f"[{_num(c.get('eps_prime_min'))}, {_num(c.get('eps_prime_max'))}]"
        f" -> {s.out / 'corpus.parquet'}",
    ]
    if s.videos_pending:
        lines.append(f"{s.videos_pending} video(s) modified less than --min-age ago, left for "
                     "the next run")
    if s.videos_duplicate:
        lines.append(f"{s.videos_duplicate} path(s) hold a copy of a video found at another path; "
                     "each video is scanned once")
    if s.videos_moved:
        lines.append(f"{s.videos_moved} video(s) moved: their tables now record the new paths")
    if s.videos_pruned:
        lines.append(f"pruned {s.videos_pruned} table(s) of videos that no longer exist")
    if s.top:
        lines.append("top frames by eps:")
        lines.append(f"  {'eps':>6}  {'time_s':>8}  {'frame':>6}  path")
        for r in s.top:
            lines.append(f"  {r['eps']:6.3f}  {r['time_s']:8.2f}  {r['frame']:6d}  {r['path']}")
    for f in s.failures:
        lines.append(f"FAILED {f['path']} ({f['stage']}): {f['reason']}")
    if s.failures:
        lines.append(f"{len(s.failures)} video(s) failed; see {s.out / 'errors.parquet'}")
    return "\n".join(lines)


def _num(x) -> str:
    return "nan" if x is None else f"{x:.4g}"


def _opt(help: str, metavar: str = "TEXT", *names: str):
    return typer.Option(None, *names, help=help, metavar=metavar, show_default=False)


@handle_errors
def scan_cli(
    roots: Optional[List[Path]] = typer.Argument(
        None, help="Video files or folders to scan (recursively)  [default: roots in the config]",
        show_default=False),
    out: Optional[str] = _opt("Output folder for the score tables.", "DIR", "--out", "-o"),
    config: Optional[Path] = typer.Option(
        None, "--config", help="cornermine.toml to read  [default: $CORNERMINE_CONFIG, "
                               "else OUT/cornermine.toml if present]", show_default=False),
    predictor: Optional[str] = _opt("last | flow | ae:PATH | prednet:PATH  [default: flow]", "SPEC"),
    segmenter: Optional[str] = _opt(
        "espnetv2 | none | torchscript:PATH | onnx:PATH  [default: espnetv2]", "SPEC"),
    relevant: Optional[str] = _opt(
        "Comma-separated relevant Cityscapes classes  "
        "[default: person,rider,car,truck,bus,train,motorcycle,bicycle]", "CLASSES"),
    size: Optional[str] = _opt("Analysis size WxH  [default: 512x256]", "WxH"),
    fps: Optional[str] = _opt("Resample to this many frames/s  [default: native]", "FPS"),
    image_fps: Optional[str] = _opt("Frame rate of image-sequence folders  [default: 10]", "FPS"),
    batch: Optional[str] = _opt("Frames per decoded chunk  [default: 16]", "N"),
    history: Optional[str] = _opt("Previous frames the predictor sees (n)  [default: 8]", "N"),
    blur: Optional[str] = _opt("Gaussian blur kernel in pixels, 0 = off  [default: 10]", "PX"),
    patch: Optional[str] = _opt("Patch size P for localisation  [default: 32]", "PX"),
    smooth: Optional[str] = _opt(
        "Causal moving average of eps' in seconds, 0 = off  [default: 0]", "SECONDS"),
    seg_size: Optional[str] = _opt("Segmentation input size WxH  [default: 1024x512]", "WxH"),
    seg_scales: Optional[str] = _opt("Multi-scale inference, e.g. 0.75,1,1.25  [default: 1]",
                                     "SCALES"),
    seg_weights: Optional[str] = _opt("Segmentation weights file (skips model lookup).", "PATH"),
    class_map: Optional[str] = _opt("JSON file mapping model outputs to Cityscapes trainIds.",
                                    "PATH"),
    device: Optional[str] = _opt("auto | cpu | cuda  [default: auto]", "DEVICE"),
    executor: Optional[str] = _opt("local | ray  [default: local]", "NAME"),
    address: Optional[str] = _opt(
        "Ray cluster to join (auto, HOST:6379, ray://HOST:10001)  [default: start a local one]",
        "ADDR"),
    workers: Optional[str] = _opt("Ray workers  [default: one per GPU, else one per CPU]", "N"),
    checkpoint_frames: Optional[str] = _opt(
        "Frames per committed part of a video: what a kill can lose  [default: 512]", "N"),
    min_age: Optional[str] = _opt(
        "Leave videos modified less than this many seconds ago for the next run  [default: 0]",
        "SECONDS"),
    wait: Optional[bool] = typer.Option(
        None, "--wait/--no-wait", help="If another run holds OUT, wait for it instead of "
                                       "exiting with code 4  [default: no-wait]",
        show_default=False),
    wait_timeout: Optional[str] = _opt("Give up waiting after this many seconds  [default: inf]",
                                       "SECONDS"),
    prune: Optional[bool] = typer.Option(
        None, "--prune/--no-prune", help="Drop tables of videos whose file is gone (only below roots "
                                         "that are listed and not empty)  [default: no-prune]", show_default=False),
    retry_failed: Optional[bool] = typer.Option(
        None, "--retry-failed/--no-retry-failed",
        help="Retry unchanged videos that failed to open or decode before  [default: no]",
        show_default=False),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Score every frame of every video below ROOTS; write OUT/scores/ and OUT/corpus.parquet.

    Exit codes: 0 all good, 3 finished but some videos failed (OUT/errors.parquet),
    4 OUT is locked by another run, 6 disk full, 2 bad usage, 5 model problem, 1 fatal.

    Example: cornermine scan /data/drives --out /data/cm --segmenter none
    """
    flags = dict(
        roots=[str(r) for r in roots] if roots else None, out=out, predictor=predictor,
        segmenter=segmenter, relevant=relevant, size=size, fps=fps, image_fps=image_fps,
        batch=batch, history=history, blur=blur, patch=patch, smooth=smooth, seg_size=seg_size,
        seg_scales=seg_scales, seg_weights=seg_weights, class_map=class_map, device=device,
        executor=executor, address=address, workers=workers,
        checkpoint_frames=checkpoint_frames, min_age=min_age, wait=wait,
        wait_timeout=wait_timeout, prune=prune, retry_failed=retry_failed,
    )
    st = settings_mod.resolve(flags, env=os.environ, config=config)
    if not st["roots"]:
        raise UsageError("no ROOTS given: pass video files or folders, or set roots in the "
                         "[scan] table of cornermine.toml")
    if not st["out"]:
        raise UsageError("no output folder: pass --out DIR (or set CORNERMINE_OUT or out in "
                         "cornermine.toml)")
    summary = scan(
        st["roots"], st["out"], st.scan_config(), progress=False if quiet else None,
        prune=st["prune"], wait=wait_seconds(st["wait"], st["wait_timeout"]),
        executor=st["executor"], address=st["address"], workers=st["workers"],
        checkpoint_frames=st["checkpoint_frames"], retry_failed=st["retry_failed"],
        min_age=st["min_age"],
    )
    typer.echo(format_summary(summary))
    raise typer.Exit(EXIT_PARTIAL if summary.failures else EXIT_OK)
