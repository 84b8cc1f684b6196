"""Review stills segment only the frames they draw: one segmentation per still, not per clip frame."""

from __future__ import annotations

import numpy as np

from cornermine.export.render import Geometry, RenderJob, render_video
from cornermine.video.discover import discover

from .test_export_cli import make_video


class CountingSegmenter:
    """Labels every pixel car (trainId 13) and counts the frames it was asked for."""

    name = fingerprint = "counting"

    def __init__(self) -> None:
        self.frames = 0

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
        self.frames += len(frames_rgb)
        return np.full((len(frames_rgb), *out_hw), 13, dtype=np.uint8)


def _render(tmp_path, jobs):
    src = make_video(tmp_path / "v.mp4", n=40)
    seg = CountingSegmenter()
    geo = Geometry((128, 64), 32, (2, 4), (160, 96))
    render_video(discover([src])[0], jobs, fps=10.0, image_fps=10.0, encoder="mp4v", geo=geo,
                 segmenter=seg, relevant_ids=(13,))
    return seg


def test_peak_stills_segment_one_frame_each(tmp_path):
    jobs = [RenderJob(f"e{p}", p, p, p, None, peak_still=tmp_path / f"e{p}.jpg") for p in (5, 6, 30)]
    seg = _render(tmp_path, jobs)
    assert seg.frames == 3
    assert all(j.error is None and j.peak_still.is_file() for j in jobs)


def test_clips_without_overlay_are_not_segmented_but_overlay_clips_are(tmp_path):
    plain = RenderJob("plain", 0, 19, 10, None, clip=tmp_path / "plain.mp4")
    over = RenderJob("over", 20, 29, 25, None, overlay=tmp_path / "over.mp4")
    seg = _render(tmp_path, [plain, over])
    assert seg.frames == 10  # frames 20..29 of the overlay clip only
    assert plain.clip.is_file() and over.overlay.is_file()
