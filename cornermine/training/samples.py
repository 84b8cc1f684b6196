"""The training sample stream: (n previous frames, frame) pairs from videos, never held whole.

Samples come from the scan's own decoder and preprocessing (``video.iter_chunks``
-> ``video.to_analysis_grey`` -> ``predict.HistoryWindows``); the last
``val_fraction`` of each video's kept frames is the validation split. Training
interleaves up to MAX_OPEN_VIDEOS decoders and shuffles through a bounded
buffer, so memory stays flat in video length and count.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from cornermine.errors import InputError, UsageError
from cornermine.predict.base import HistoryWindows
from cornermine.video.decode import iter_chunks, keep_frame, probe, to_analysis_grey
from cornermine.video.discover import VideoRef

log = logging.getLogger(__name__)

MAX_OPEN_VIDEOS = 4  # decoders open at once while interleaving videos


def _kept_count(ref: VideoRef, cfg) -> int:
    info = probe(ref, cfg.image_fps)
    return sum(keep_frame(i, info.fps, cfg.fps) for i in range(info.frame_count))


def _video_samples(ref: VideoRef, cfg, split: str,
                   n_kept: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(window (n, H, W) uint8, target (H, W) uint8) for one split of one video."""
    boundary = n_kept - int(round(n_kept * cfg.val_fraction))
    hist = HistoryWindows(cfg.history)
    seen = 0
    for chunk in iter_chunks(ref, batch=cfg.chunk, fps=cfg.fps, image_fps=cfg.image_fps):
        grey = to_analysis_grey(chunk.rgb, cfg.size)
        windows, pos = hist.push(grey)
        for w, p in zip(windows, pos):
            in_val = seen + p >= boundary
            if in_val == (split == "val"):
                yield w, grey[p]
        seen += len(grey)
        if split == "train" and seen >= boundary:
            return


def _interleave(streams: list, rng: np.random.Generator) -> Iterator:
    """Draw from up to MAX_OPEN_VIDEOS streams at random, opening the next when one ends."""
    pending, active = list(streams), []
    while pending or active:
        while pending and len(active) < MAX_OPEN_VIDEOS:
            active.append(iter(pending.pop(0)))
        k = int(rng.integers(len(active)))
        try:
            yield next(active[k])
        except StopIteration:
            active.pop(k)


def shuffle_buffer(items: Iterator, size: int, rng: np.random.Generator) -> Iterator:
    """Yield ``items`` in a random order using at most ``size`` of them in memory."""
    buf: list = []
    for item in items:
        if len(buf) < size:
            buf.append(item)
            continue
        k = int(rng.integers(size))
        yield buf[k]
        buf[k] = item
    rng.shuffle(buf)
    yield from buf


def _batches(samples: Iterator, batch: int) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(windows (B, n, H, W), targets (B, H, W)) float32 tensors on the 0-255 scale."""
    xs, ys = [], []
    for w, t in samples:
        xs.append(w)
        ys.append(t)
        if len(xs) == batch:
            yield torch.from_numpy(np.stack(xs)).float(), torch.from_numpy(np.stack(ys)).float()
            xs, ys = [], []
    if xs:
        yield torch.from_numpy(np.stack(xs)).float(), torch.from_numpy(np.stack(ys)).float()


def sample_stream(refs: Sequence[VideoRef], counts: Sequence[int], cfg,
                  split: str, rng: np.random.Generator | None):
    """Batches of one split; shuffled across videos when ``rng`` is given."""
    streams = [_video_samples(r, cfg, split, c) for r, c in zip(refs, counts)]
    if rng is None:
        samples: Iterator = (s for st in streams for s in st)
    else:
        order = rng.permutation(len(streams))
        samples = shuffle_buffer(_interleave([streams[i] for i in order], rng),
                                 cfg.shuffle_buffer, rng)
    return _batches(samples, cfg.batch_size)



def readable_videos(refs: Sequence[VideoRef], cfg) -> tuple[list[VideoRef], list[int]]:
    """The videos that decode, with their kept-frame counts; unreadable ones are skipped."""
    if not refs:
        raise UsageError("no videos found in the given paths")
    ok, counts = [], []
    for ref in refs:
        try:
            counts.append(_kept_count(ref, cfg))
            ok.append(ref)
        except InputError as e:
            log.warning("skipping %s: %s", ref.rel_path, e)
    if not ok:
        raise InputError("none of the training videos can be read")
    return ok, counts
