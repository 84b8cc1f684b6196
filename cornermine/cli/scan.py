"""``cornermine scan``: videos in, per-frame corner-case scores out.

Every value option is taken as text and parsed by :mod:`cornermine.settings`,
so a flag, a ``CORNERMINE_*`` variable and a ``cornermine.toml`` key share
one parser and one-line error messages (precedence: flags > env > file > defaults).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cornermine import settings
from cornermine.api import (
    DEFAULT_GROUP_BY,
    DEFAULT_SMOOTH,
    GROUP_BY_HELP,
    predictor_specs,
    range_text,
    segmenter_specs,
)
from cornermine.cli.common import emit_summary, handle_errors, set_quiet, show_progress
from cornermine.cli.options import given, json_option, quiet_option
from cornermine.errors import EXIT_OK, EXIT_PARTIAL, UsageError

if TYPE_CHECKING:
    from cornermine.api import ScanSummary


def format_summary(s: ScanSummary) -> str:
    """The one-screen end-of-scan report."""
    c = s.corpus
    lines = [
        f"scanned {s.videos_scanned} video(s), skipped {s.videos_skipped} unchanged, "
        f"failed {s.videos_failed}: {s.frames_scanned} frames in {s.seconds:.1f} s "
        f"({s.fps:.1f} frames/s)",
        f"corpus: {c.n_videos} video(s), {c.n_frames} frames, "
        f"{c.n_scored_frames} scored; {range_text(c)}"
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
        col = s.top[0]["score"]
        lines.append(f"top events by {col}, as `cornermine export` selects them (peak frame):")
        lines.append(f"  {col:>10}  {'time_s':>8}  {'frame':>6}  path")
        for r in s.top:
            lines.append(f"  {r[col]:10.3f}  {r['time_s']:8.2f}  {int(r['frame']):6d}  {r['path']}")
    for f in s.too_short:
        lines.append(f"not scored: {f['path']} is {f['reason']}")
    for f in s.failures:
        lines.append(f"FAILED {f['path']} ({f['stage']}): {f['reason']}")
    if s.failures:
        lines.append(f"{len(s.failures)} video(s) failed; see {s.out / 'errors.parquet'}")
    return "\n".join(lines)


def summary_data(s: ScanSummary) -> dict:
    """The scan summary as one JSON-able object (``--json``, and the JSON log's summary)."""
    return {"out": str(s.out), "run_id": s.run_id, "videos_found": s.videos_found,
            "videos_scanned": s.videos_scanned, "videos_skipped": s.videos_skipped,
            "videos_failed": s.videos_failed, "videos_pending": s.videos_pending,
            "videos_pruned": s.videos_pruned, "videos_duplicate": s.videos_duplicate,
            "videos_moved": s.videos_moved, "videos_too_short": s.videos_too_short,
            "frames_scanned": s.frames_scanned,
            "seconds": round(s.seconds, 3), "fps": round(s.fps, 3), "corpus": s.corpus.to_dict(),
            "top": s.top, "failures": s.failures}


# Settings whose default None is typed as a word that the parser reads back as None.
_NONE_WORDS = {"fps": "native", "smooth": "keep"}


def shown_default(key: str) -> str | None:
    """The default of a scan setting as typed on the command line; None if it has none."""
    value = settings.KEYS[key].default
    return _NONE_WORDS.get(key) if value is None else settings.format_value(value)


def _opt(key: str, help: str, metavar: str, *names: str):
    """A value option whose default (shown in --help) is the scan setting's default."""
    default = shown_default(key)
    return typer.Option(default, *names, help=help, metavar=metavar,
                        show_default=default is not None)


def _flag(key: str, names: str, help: str):
    return typer.Option(settings.KEYS[key].default, names, help=help)


@handle_errors
def scan_cli(
    ctx: typer.Context,
    roots: list[Path] | None = typer.Argument(
        None, help="Video files or folders to scan (recursively); default: the roots in the "
                   "config file", show_default=False),
    out: str | None = _opt("out", "Output folder for the score tables.", "DIR", "--out", "-o"),
    config: Path | None = typer.Option(
        None, "--config", metavar="PATH", help="cornermine.toml to read; default: "
        "$CORNERMINE_CONFIG, else OUT/cornermine.toml if present", show_default=False),
    predictor: str = _opt("predictor", predictor_specs(), "SPEC"),
    segmenter: str = _opt("segmenter", segmenter_specs(), "SPEC"),
    relevant: str = _opt("relevant", "Comma-separated relevant Cityscapes classes", "CLASSES"),
    size: str = _opt("size", "Analysis size", "WxH"),
    fps: str = _opt("fps", "Resample to this many frames/s, or native", "FPS"),
    image_fps: str = _opt("image_fps", "Frame rate of image-sequence folders", "FPS"),
    batch: str = _opt("batch", "Frames per decoded chunk (segmented together)", "N"),
    history: str = _opt("history", "Previous frames the predictor sees (n)", "N"),
    blur: str = _opt("blur", "Gaussian blur kernel in pixels, 0 = off", "PX"),
    patch: str = _opt("patch", "Patch size P for localisation", "PX"),
    smooth: str = _opt("smooth", "Seconds of causal moving average for eps_smooth, 0 = off; "
                       f"keep: the corpus' setting, for a new OUT {DEFAULT_SMOOTH:g}", "SECONDS"),
    group_by: str | None = _opt("group_by", f"{GROUP_BY_HELP}; default: the corpus' setting, for "
                                   f"a new OUT {DEFAULT_GROUP_BY}", "SPEC"),
    seg_size: str = _opt("seg_size", "Segmentation input size", "WxH"),
    seg_scales: str = _opt("seg_scales", "Multi-scale inference, e.g. 0.75,1,1.25", "SCALES"),
    seg_weights: str | None = _opt("seg_weights",
                                      "Segmentation weights file (skips model lookup).", "PATH"),
    class_map: str | None = _opt("class_map",
                                    "JSON file mapping model outputs to Cityscapes trainIds.",
                                    "PATH"),
    device: str = _opt("device", "auto | cpu | cuda", "DEVICE"),
    runtime: str = _opt("runtime", "Segmenter runtime: auto | torch | openvino | onnxruntime "
                        "(auto: the fastest installed one that matches torch float32)", "NAME"),
    precision: str | None = _opt("precision", "Segmenter arithmetic: fp32 | bf16 | fp16; "
                                    "default: the runtime's, fp32 on CPU", "NAME"),
    seg_every: str = _opt("seg_every", "Segment every K-th frame, carry the class map to the "
                          "others by optical flow", "K"),
    detector: str | None = _opt(
        "detector", "Object detector whose tracked boxes every scanned frame stores: yolox-nano | "
        "none; default: the one OUT's tables record (none for tables made before the detector), "
        "for a new OUT yolox-nano", "NAME"),
    detect_size: str = _opt("detect_size", "Detector input, a square letterbox: 320 or 416",
                            "PX"),
    detect_every: str = _opt("detect_every", "Detect on every K-th frame of the video; the "
                             "tracker carries the boxes between", "K"),
    ignore_mask: str | None = _opt(
        "ignore_mask", "PNG, non-zero where pixels are never relevant (hood, dashboard, "
        "overlays of this camera); resized to --size", "PNG"),
    auto_mask: bool = _flag("auto_mask", "--auto-mask/--no-auto-mask",
                            "Also leave the pixels found static while the scene moves (hood, "
                            "wiper at rest, burned-in text) out of eps_prime_combined "
                            "(eps_prime_auto_ignore always leaves them out)"),
    preset: str | None = typer.Option(
        None, "--preset", metavar="NAME", show_default=False,
        help="; ".join(f"{name}: " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in flags.items())
                       for name, flags in settings.PRESETS.items()) + " (flags given still win)"),
    executor: str = _opt("executor", "local | ray", "NAME"),
    address: str | None = _opt(
        "address", "Ray cluster to join (auto, HOST:6379, ray://HOST:10001); default: start a "
        "local one", "ADDR"),
    workers: str = _opt("workers", "Ray workers, 0 = one per GPU, else one per CPU", "N"),
    checkpoint_frames: str = _opt(
        "checkpoint_frames", "Frames per committed part of a video: what a kill can lose", "N"),
    min_age: str = _opt(
        "min_age", "Leave videos modified less than this many seconds ago for the next run",
        "SECONDS"),
    wait: bool = _flag("wait", "--wait/--no-wait",
                       "If another run holds OUT, wait for it instead of exiting with code 4"),
    wait_timeout: str = _opt("wait_timeout", "Give up waiting after this many seconds",
                             "SECONDS"),
    prune: bool = _flag("prune", "--prune/--no-prune",
                        "Drop tables of videos whose file is gone (only below roots that are listed "
                        "and not empty)"),
    retry_failed: bool = _flag("retry_failed", "--retry-failed/--no-retry-failed",
                               "Retry unchanged videos that failed to open or decode before"),
    verify: str = _opt(
        "verify", "How a file is known to be unchanged: quick (unchanged size, mtime, ctime and "
        "inode; else its size and first and last MiB) or full (every file hashed in full on "
        "every run: sees any in-place edit, reads the whole archive)", "quick|full"),
    quiet: bool = quiet_option(),
    as_json: bool = json_option(),
) -> None:
    """Score every frame of every video below ROOTS; write OUT/scores/ and OUT/corpus.parquet.

    Exit codes: 0 all good, 3 finished but some videos failed (OUT/errors.parquet),
    4 OUT is locked by another run, 6 disk full, 2 bad usage, 5 model problem, 1 fatal.

    Example: cornermine scan /data/drives --out /data/cm --segmenter none

    Example: cornermine scan /nas/drives --out /data/cm --verify full   (archives edited in place)
    """
    # Every setting but the roots is an option of the same name (tests/test_cli_defaults.py).
    typed = {k: ctx.params[k] for k in settings.KEYS if k != "roots"}
    # Only typed flags override env and file; a default shown in --help is not "typed".
    flags = {k: (v if given(ctx, k) else None) for k, v in typed.items()}
    flags["roots"] = [str(r) for r in roots] if roots else None
    flags = settings.apply_preset(preset, flags)
    st = settings.resolve(flags, env=os.environ, config=config)
    if not st["roots"]:
        raise UsageError("no ROOTS given: pass video files or folders, or set roots in the "
                         "[scan] table of cornermine.toml")
    if not st["out"]:
        raise UsageError("no output folder: pass --out DIR (or set CORNERMINE_OUT or out in "
                         "cornermine.toml)")
    set_quiet(quiet)
    from cornermine.api import scan  # the models' modules: only once a scan runs

    summary = scan(st["roots"], st["out"], st.scan_config(),
                   st.scan_options(progress=show_progress(quiet)))
    emit_summary("scan_summary", format_summary(summary), summary_data(summary), quiet=quiet,
                 as_json=as_json)
    raise typer.Exit(EXIT_PARTIAL if summary.failures else EXIT_OK)
