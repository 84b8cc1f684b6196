"""A PyTorch Dataset over a cornermine export: the manifest as a training index.

Each item is one exported event: ``clip_len`` frames sampled evenly from its
clip, as a (T, 3, H, W) float32 tensor in [0, 1], plus its metadata. Corner
cases are oversampled through ``sample_weight`` with a WeightedRandomSampler::

    ds = ManifestClipDataset("/data/cm_top500", clip_len=8, size=(256, 128))
    loader = DataLoader(ds, batch_size=4, sampler=weighted_sampler(ds))

Run ``python examples/manifest_dataset.py DEST`` to iterate two batches.
Clip paths in the manifest are relative to its folder, so an export can be moved.
"""

from __future__ import annotations

import sys
from pathlib import Path

import av
import cv2
import numpy as np
import pandas as pd
import torch
from torch.utils.data import DataLoader, Dataset, WeightedRandomSampler


class ManifestClipDataset(Dataset):
    """Events of ``DEST/manifest.parquet``; ``size`` = (width, height) or None for source size."""

    def __init__(self, dest: str | Path, clip_len: int = 8, size: tuple[int, int] | None = None):
        self.dest = Path(dest)
        self.rows = pd.read_parquet(self.dest / "manifest.parquet")
        self.clip_len, self.size = clip_len, size

    def __len__(self) -> int:
        return len(self.rows)

    def _frames(self, clip: Path) -> np.ndarray:
        with av.open(str(clip)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        idx = np.linspace(0, len(frames) - 1, self.clip_len).round().astype(int)
        picked = [frames[i] for i in idx]
        if self.size is not None:
            picked = [cv2.resize(f, self.size, interpolation=cv2.INTER_AREA) for f in picked]
        return np.stack(picked)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict]:
        r = self.rows.iloc[i]
        video = torch.from_numpy(self._frames(self.dest / r["clip_path"]))
        video = video.permute(0, 3, 1, 2).float().div_(255.0)
        target = {
            "eps_peak": torch.tensor(r["eps_peak"], dtype=torch.float32),
            "box": torch.tensor([r["box_x0"], r["box_y0"], r["box_x1"], r["box_y1"]]),
            "sample_weight": torch.tensor(r["sample_weight"], dtype=torch.float32),
            "video_id": r["video_id"], "peak_frame": int(r["peak_frame"]),
        }
        return video, target


def weighted_sampler(ds: ManifestClipDataset, num_samples: int | None = None) -> WeightedRandomSampler:
    """Draw events with probability proportional to ``sample_weight`` (with replacement)."""
    w = torch.tensor(ds.rows["sample_weight"].to_numpy(dtype=np.float64))
    return WeightedRandomSampler(w, num_samples or len(ds), replacement=True)


def main(dest: str) -> None:
    ds = ManifestClipDataset(dest, clip_len=4, size=(128, 64))
    loader = DataLoader(ds, batch_size=2, sampler=weighted_sampler(ds))
    for k, (video, target) in enumerate(loader):
        print(f"batch {k}: video {tuple(video.shape)}, eps_peak {target['eps_peak'].tolist()}")
        if k == 1:
            break


if __name__ == "__main__":
    main(sys.argv[1])
